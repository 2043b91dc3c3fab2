"""Reference trajectories satisfying Assumption 2.2, eq. (4), for any (A, B)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class UnreachableError(ValueError):
    """c_{i+1} cannot be reached from c_i in T - 1 steps of r(k+1) = A r(k) + B u(k)."""


@dataclass(frozen=True)
class Reference:
    """One stage's offline data: r(1..T) and u(1..T) of eq. (4), stored 0-based.

    u[T-1] (the paper's u(T), which (4) leaves free) is the hold input: the
    least-squares solution of B u = (I - A) c_{i+1}, so that at the timeout tick
    (k = T) the feed-forward keeps the reference on c_{i+1}, where the next
    stage's r(1) starts.  Interpretation (ours): the paper does not define u(T).
    """

    r: np.ndarray  # (T, n)
    u: np.ndarray  # (T, p)

    @property
    def length(self) -> int:
        return len(self.r)


def hold_input(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Least-squares u with A c + B u = c."""
    return np.linalg.lstsq(b, c - a @ c, rcond=None)[0]


def reachability_matrix(a: np.ndarray, b: np.ndarray, steps: int) -> np.ndarray:
    """Gamma = [A^(steps-1) B, ..., A B, B]: the state reached is A^steps r(1) + Gamma u."""
    blocks, block = [], b
    for _ in range(steps):
        blocks.append(block)
        block = a @ block
    return np.hstack(blocks[::-1]) if blocks else np.zeros((len(a), 0))


def simulate_reference(a: np.ndarray, b: np.ndarray, start: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """r(1) = start, r(k+1) = A r(k) + B u(k), eq. (4)."""
    r = np.empty((len(inputs) + 1, len(start)))
    r[0] = start
    for k, u in enumerate(inputs):
        r[k + 1] = a @ r[k] + b @ u
    return r


def minimum_energy_reference(a: np.ndarray, b: np.ndarray, start: np.ndarray, goal: np.ndarray,
                             length: int, rtol: float = 1e-9) -> Reference:
    """The input sequence of least energy sum ||u(k)||^2 meeting (4) with r(1)=start, r(T)=goal.

    Solved as the least-norm solution of Gamma u = goal - A^(T-1) start (SVD,
    better conditioned than the Gramian), refined twice.  Rounding in the forward recursion
    grows like ||A^k||, so the end-point miss is then removed by correcting only
    the last min(T-1, n) inputs, where the recursion is short; r(T) is finally
    set to the goal, leaving a step residual of (4) at rounding level.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n, p = b.shape
    steps = length - 1
    scale = max(1.0, float(np.abs(start).max()), float(np.abs(goal).max()))
    if steps == 0:
        if np.linalg.norm(goal - start) > rtol * scale:
            raise UnreachableError("a stage of length 1 needs equal centres")
        inputs = np.zeros((0, p))
    else:
        gamma = reachability_matrix(a, b, steps)
        free_end = np.linalg.matrix_power(a, steps) @ start
        pinv = np.linalg.pinv(gamma, rcond=1e-13)
        inputs = (pinv @ (goal - free_end)).reshape(steps, p)
        for _ in range(2):  # iterative refinement keeps the least-energy solution
            inputs += (pinv @ (goal - simulate_reference(a, b, start, inputs)[-1])).reshape(steps, p)
        tail = min(steps, n)
        tail_pinv = np.linalg.pinv(reachability_matrix(a, b, tail), rcond=1e-13)
        for _ in range(3):
            miss = goal - simulate_reference(a, b, start, inputs)[-1]
            if np.linalg.norm(miss) <= 1e-13 * scale:   # already at rounding level: keep least energy
                break
            inputs[-tail:] += (tail_pinv @ miss).reshape(tail, p)
    r = simulate_reference(a, b, start, inputs)
    miss = float(np.linalg.norm(goal - r[-1]))
    if miss > 1e-6 * scale:
        raise UnreachableError(f"the best input sequence misses the centre by {miss:.3g}")
    r[-1] = goal
    u = np.vstack([inputs, hold_input(a, b, goal)[None, :]])
    r.setflags(write=False)
    u.setflags(write=False)
    return Reference(r=r, u=u)


def step_residual(ref: Reference, a: np.ndarray, b: np.ndarray) -> float:
    """max_k ||r(k+1) - A r(k) - B u(k)|| over k = 1..T-1: how exactly (4) holds."""
    if ref.length < 2:
        return 0.0
    pred = ref.r[:-1] @ a.T + ref.u[:-1] @ b.T
    return float(np.abs(ref.r[1:] - pred).max())


@dataclass(frozen=True)
class ReferenceTable:
    """All stages' r and u_r stacked for lookup by (eta, t - t_eta); row k* holds c_{k*} after completion."""

    r: np.ndarray        # (k*+1, T_max, n)
    u: np.ndarray        # (k*+1, T_max, p)
    lengths: np.ndarray  # (k*+1,)

    @classmethod
    def build(cls, refs: tuple[Reference, ...], a: np.ndarray, b: np.ndarray) -> ReferenceTable:
        final = refs[-1].r[-1]
        stages = list(refs) + [Reference(r=final[None, :], u=hold_input(a, b, final)[None, :])]
        t_max = max(ref.length for ref in stages)
        r = np.stack([np.vstack([ref.r, np.repeat(ref.r[-1:], t_max - ref.length, 0)]) for ref in stages])
        u = np.stack([np.vstack([ref.u, np.repeat(ref.u[-1:], t_max - ref.length, 0)]) for ref in stages])
        return cls(r=r, u=u, lengths=np.array([ref.length for ref in stages]))

    def lookup(self, eta: np.ndarray, t: int, t_eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r(t) = r_{eta,eta+1}(t - t_eta + 1), u_r(t) = u_{eta,eta+1}(t - t_eta + 1), eq. (5).

        Before T_u (t < t_0) this is r_01(1) = c_0; index k is clamped to the stage.
        """
        eta = np.minimum(eta, len(self.lengths) - 1)
        k = np.clip(t - t_eta, 0, self.lengths[eta] - 1)
        return self.r[eta, k], self.u[eta, k]

    def lookup_one(self, eta: int, t: int, t_eta: int) -> tuple[np.ndarray, np.ndarray]:
        """lookup() for one run, in plain ints: r(t), u_r(t) of eq. (5) (a sensor asks it every tick)."""
        eta = min(eta, len(self.lengths) - 1)
        k = min(max(t - t_eta, 0), int(self.lengths[eta]) - 1)
        return self.r[eta, k], self.u[eta, k]
