"""Algorithm 1: event-triggered task switching, as a small pure state machine.

State is kept in arrays with one entry per Monte Carlo run (a center process
uses shape (1,)).  Interpretations, named here and in docs/interpretations.md:
- I1 target ball: the event test is f(t) <= R_{eta+1} (the text of Section 3.1),
  not R_eta as the algorithm box prints; the dwell set is kept per target ball.
- I2 timeout: switch when t = T_{eta,eta+1} + t_eta - 1, checked whenever the
  event branch did not switch (the box's Elseif would otherwise let a run with
  dwell > 1 step past the end of its reference).
- I3 completion: after the last stage switches (eta = k*) the run is complete.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

NO_SWITCH, EVENT, TIMEOUT = 0, 1, 2
CAUSES = {EVENT: "event", TIMEOUT: "timeout"}


@dataclass(frozen=True)
class SwitchState:
    """eta, t_eta and the dwell set |T_{eta+1}| (as a run length and its last tick), per run."""

    eta: np.ndarray
    t_eta: np.ndarray
    dwell_count: np.ndarray
    dwell_last: np.ndarray

    @classmethod
    def initial(cls, runs: int, t_u: int) -> SwitchState:
        """eta = 0, t_0 = T_u, every dwell set empty (Algorithm 1, Initial setting)."""
        return cls(eta=np.zeros(runs, dtype=int), t_eta=np.full(runs, t_u, dtype=int),
                   dwell_count=np.zeros(runs, dtype=int), dwell_last=np.full(runs, -2, dtype=int))


def event_bound(chi_t: np.ndarray | float, phi_t: np.ndarray, xhat_s: np.ndarray, r: np.ndarray,
                target: np.ndarray) -> np.ndarray:
    """f(t) = min{chi(t) + ||xhat_s(t) - c_{eta+1}||, phi(t) + ||r(t) - c_{eta+1}||} (Algorithm 1)."""
    return np.minimum(chi_t + np.linalg.norm(xhat_s - target, axis=-1), phi_t + np.linalg.norm(r - target, axis=-1))


def switch_step(state: SwitchState, t: int, f: np.ndarray, target_radius: np.ndarray, dwell: np.ndarray,
                stage_length: np.ndarray, n_stages: int) -> tuple[SwitchState, np.ndarray]:
    """One tick t >= T_u of Algorithm 1's switching scheme; returns the new state and the cause per run.

    target_radius, dwell, stage_length: R_{eta+1}, desired dwell of ball eta+1 and
    T_{eta,eta+1} per run for its current eta.  A switch sets eta+1 and t_eta = t+1.
    """
    running = state.eta < n_stages
    inside = running & (f <= target_radius)                                    # I1
    consecutive = inside & (state.dwell_last == t - 1)
    count = np.where(inside, np.where(consecutive, state.dwell_count + 1, 1), state.dwell_count)
    last = np.where(inside, t, state.dwell_last)
    event = inside & (count >= dwell)
    timeout = running & ~event & (t == stage_length + state.t_eta - 1)        # I2
    switched = event | timeout
    cause = np.where(event, EVENT, np.where(timeout, TIMEOUT, NO_SWITCH))
    new = replace(
        state,
        eta=state.eta + switched,
        t_eta=np.where(switched, t + 1, state.t_eta),
        dwell_count=np.where(switched, 0, count),                             # a new target's set is empty
        dwell_last=np.where(switched, -2, last),
    )
    return new, cause


def is_complete(state: SwitchState, n_stages: int) -> np.ndarray:
    """I3: the run is complete once eta = k*."""
    return state.eta >= n_stages
