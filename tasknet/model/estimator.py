"""Algorithm 2: distributed filter with predicted control.

Two forms of the same step: vectorised over sensors (and Monte Carlo runs,
leading axes), used by the in-process engine, and for one sensor given its
neighbours' iterates, used by a sensor process.  tests/test_estimator.py
checks that they agree.  Shapes: xhat (..., N, n); per-sensor gains are
padded to M_max outputs with zero rows/columns (see stacked_padded_gains).

Interpretation (ours, see docs/interpretations.md): Algorithm 2 writes the
predicted control as 0 for t <= T_u and loops from t = 1, while (5) and Mbar
in (6) switch control on at t >= T_u; we use t >= T_u everywhere (and run the
update from t = 0), so sensor s(t)'s predicted control equals the true u(t),
as Section 3.2 says it does.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np


def predicted_control(xhat: np.ndarray, r: np.ndarray, u_r: np.ndarray, K: np.ndarray,
                      control_on: bool | np.ndarray) -> np.ndarray:
    """uhat_i(t) = K (xhat_i(t) - r(t)) + u_r(t), or 0 before T_u (Algorithm 2, Predicted Controller); r, u_r
    one for every sensor, or one per sensor (r.ndim == xhat.ndim: each on the tick it has, I30)."""
    if np.ndim(control_on) == 0 and not control_on:
        return np.zeros(xhat.shape[:-1] + (K.shape[0],))
    each = np.ndim(r) == np.ndim(xhat)
    uhat = (xhat - (r if each else r[..., None, :])) @ K.T + (u_r if each else u_r[..., None, :])
    return uhat if np.ndim(control_on) == 0 else np.where(np.asarray(control_on)[..., None, None], uhat, 0.0)


def estimation_update(xhat: np.ndarray, uhat: np.ndarray, y: np.ndarray, A: np.ndarray, B: np.ndarray,
                      G: np.ndarray, C: np.ndarray) -> np.ndarray:
    """xhat_i(t+1) = A xhat_i(t) + B uhat_i(t) + G_i (y_i(t) - C_i xhat_i(t)) (Algorithm 2, Estimation Update).

    G: (N, n, M_max), C: (N, M_max, n), y: (..., N, M_max), zero-padded.
    """
    innovation = y - np.einsum("imn,...in->...im", C, xhat)
    return xhat @ A.T + uhat @ B.T + np.einsum("inm,...im->...in", G, innovation)


def consensus_round(xbar: np.ndarray, mixing: np.ndarray) -> np.ndarray:
    """xbar_{i,l} = xbar_{i,l-1} - alpha sum_{j in N_i} (xbar_{i,l-1} - xbar_{j,l-1}) for all i.

    mixing = I_N - alpha L (model.graph.consensus_matrix).
    """
    return mixing @ xbar


def consensus_round_received(xbar: np.ndarray, received: np.ndarray, alpha: float) -> np.ndarray:
    """xbar_{i,l} = xbar_{i,l-1} - alpha sum_{j received} (xbar_{i,l-1} - xbar_{j,l-1}) for all i, per run
    (Algorithm 2 over the iterates that arrived): received[r, i, j] = 1 where i got j's iterate in run r."""
    return xbar - alpha * (received.sum(axis=-1)[..., None] * xbar - received @ xbar)


def consensus(xhat_next: np.ndarray, mixing: np.ndarray, rounds: int) -> np.ndarray:
    """xbar_{i,0} = xhat_i(t+1); L rounds; output xhat_i(t+1) = xbar_{i,L} (Algorithm 2)."""
    xbar = xhat_next
    for _ in range(rounds):
        xbar = consensus_round(xbar, mixing)
    return xbar


def filter_step(xhat: np.ndarray, y: np.ndarray, r: np.ndarray, u_r: np.ndarray, control_on: bool | np.ndarray,
                A: np.ndarray, B: np.ndarray, K: np.ndarray, G: np.ndarray, C: np.ndarray,
                mixing: np.ndarray, rounds: int) -> np.ndarray:
    """One tick of Algorithm 2 for every sensor: xhat(t) -> xhat(t+1)."""
    uhat = predicted_control(xhat, r, u_r, K, control_on)
    return consensus(estimation_update(xhat, uhat, y, A, B, G, C), mixing, rounds)


# ---------------------------------------------------------------- one sensor


def local_update(xhat_i: np.ndarray, y_i: np.ndarray, r: np.ndarray, u_r: np.ndarray, control_on: bool,
                 A: np.ndarray, B: np.ndarray, K: np.ndarray, G_i: np.ndarray, C_i: np.ndarray) -> np.ndarray:
    """Sensor i's predicted control and estimation update: xbar_{i,0}(t+1) (Algorithm 2)."""
    uhat_i = K @ (xhat_i - r) + u_r if control_on else np.zeros(B.shape[1])
    return A @ xhat_i + B @ uhat_i + G_i @ (y_i - C_i @ xhat_i)


def prediction(xhat_i: np.ndarray, r: np.ndarray, u_r: np.ndarray, control_on: bool,
               A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
    """xhat_i(t+1) = A xhat_i(t) + B uhat_i(t): Algorithm 2 with no y_i(t) and no neighbour's iterate."""
    uhat_i = K @ (xhat_i - r) + u_r if control_on else np.zeros(B.shape[1])
    return A @ xhat_i + B @ uhat_i


def local_update_matrix(A: np.ndarray, B: np.ndarray, K: np.ndarray, G_i: np.ndarray, C_i: np.ndarray,
                        control_on: bool) -> np.ndarray:
    """local_update's terms gathered into one matrix M, xbar_{i,0}(t+1) = M [xhat_i(t); y_i(t); r(t); u_r(t)]:
    M = [A + B K - G_i C_i, G_i, -B K, B], or [A - G_i C_i, G_i, 0, 0] before T_u (Algorithm 2)."""
    if control_on:
        return np.hstack([A + B @ K - G_i @ C_i, G_i, -B @ K, B])
    return np.hstack([A - G_i @ C_i, G_i, np.zeros((A.shape[0], A.shape[1] + B.shape[1]))])


def gathered_update(M: np.ndarray, xhat_i: np.ndarray, y_i: np.ndarray, r: np.ndarray, u_r: np.ndarray) -> np.ndarray:
    """xbar_{i,0}(t+1) = M [xhat_i(t); y_i(t); r(t); u_r(t)], M from local_update_matrix: local_update in two
    numpy calls instead of ten (a sensor process makes them every tick, on cold caches)."""
    return M @ np.concatenate((xhat_i, y_i, r, u_r))


def consensus_step(own: np.ndarray, received: Sequence[np.ndarray], alpha: float) -> np.ndarray:
    """xbar_{i,l} = xbar_{i,l-1} - alpha sum_j (xbar_{i,l-1} - xbar_{j,l-1}) over the iterates received
    (Algorithm 2), as the row of I - alpha L it is: (1 - k alpha) xbar_{i,l-1} + alpha sum_j xbar_{j,l-1}.

    received: one iterate xbar_{j,l-1} per neighbour j whose iterate arrived (a list, or rows of an array).
    """
    return mixing_row(len(received), alpha) @ np.array([own, *received])


@lru_cache(maxsize=256)
def mixing_row(k: int, alpha: float) -> np.ndarray:
    """[1 - k alpha, alpha, ..., alpha]: sensor i's row of I - alpha L over itself and k neighbours."""
    row = np.full(k + 1, alpha)
    row[0] = 1.0 - k * alpha
    row.flags.writeable = False
    return row


def stacked_padded_gains(gains: tuple[np.ndarray, ...], outputs: tuple[np.ndarray, ...]
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(G, C) as (N, n, M_max) and (N, M_max, n), zero-padded for sensors with fewer outputs."""
    n = outputs[0].shape[1]
    m_max = max(c.shape[0] for c in outputs)
    g_pad = np.zeros((len(gains), n, m_max))
    c_pad = np.zeros((len(outputs), m_max, n))
    for i, (g, c) in enumerate(zip(gains, outputs)):
        g_pad[i, :, : g.shape[1]] = g
        c_pad[i, : c.shape[0]] = c
    return g_pad, c_pad
