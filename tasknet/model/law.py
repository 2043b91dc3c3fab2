"""The control center's tick (Algorithm 1's loop body) and the plant's step, system (1).

`CenterLaw` keeps Algorithm 1's state for a batch of runs (the in-process
engine: many; the center process: one) and is the only place that evaluates
control law (5), f(t) and phi(t); both engines call it, so they cannot drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasknet.model.bounds import TheoremBounds, theorem_bounds
from tasknet.model.reference import ReferenceTable
from tasknet.model.switching import NO_SWITCH, SwitchState, event_bound, is_complete, switch_step
from tasknet.model.system import Scenario
from tasknet.model.tight import TightBound


def control_law(xhat_s: np.ndarray, r: np.ndarray, u_r: np.ndarray, K: np.ndarray, control_on: bool) -> np.ndarray:
    """u(t) = K (xhat_s(t) - r(t)) + u_r(t) for t >= T_u, else 0, eq. (5)."""
    return (xhat_s - r) @ K.T + u_r if control_on else np.zeros_like(u_r)


def plant_step(x: np.ndarray, u: np.ndarray, w: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """x(t+1) = A x(t) + B u(t) + w(t), system (1)."""
    return x @ A.T + u @ B.T + w


def open_loop(xhat: np.ndarray, inputs: list[np.ndarray], A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """xhat(t + k) through inputs u(t), ..., u(t+k-1): plant_step without w, system (1)."""
    for u in inputs:
        xhat = plant_step(xhat, u, 0.0, A, B)
    return xhat


def measure(x: np.ndarray, v: np.ndarray, C: np.ndarray) -> np.ndarray:
    """y_i(t) = C_i x(t) + v_i(t) for every sensor, system (1); C zero-padded (N, M_max, n)."""
    return np.einsum("imn,...n->...im", C, x) + v


def measure_sensor(C_i: np.ndarray, x: np.ndarray, v_i: np.ndarray) -> np.ndarray:
    """y_i(t) = C_i x(t) + v_i(t) for one sensor, system (1); v_i without padding."""
    return C_i @ x + v_i


@dataclass
class TickDecision:
    """What the center decides at tick t, per run."""

    t: int
    eta: np.ndarray      # eta valid at t
    s: np.ndarray        # s(t), 0-based
    r: np.ndarray
    u_r: np.ndarray
    u: np.ndarray
    chi: np.ndarray      # per run (the theorem's chi(t) is the same for every run)
    phi: np.ndarray
    f: np.ndarray
    cause: np.ndarray    # NO_SWITCH, EVENT or TIMEOUT (switching.py)


class CenterLaw:
    """Algorithm 1 for `runs` independent runs.

    bound "theorem": chi(t), phi(t) of eq. (6), phi kept incrementally (restarting at each switch);
    bound "nominal" (and "tight", which is nominal where no fault reached the estimates: the engine's runs):
    chi_tight, phi_tight of model/tight.py along each run's history of segments (a new segment at T_u, at
    every switch and at every failover).  tick(..., given=(chi, phi)): a bound the caller computed (the center
    process's sound one, center/certificate.py), or (inf, inf): no certificate, only a timeout switches.
    """

    def __init__(self, sc: Scenario, runs: int = 1, bounds: TheoremBounds | None = None,
                 bound: str = "theorem", tight: TightBound | None = None) -> None:
        self.sc = sc
        self.bounds = bounds or theorem_bounds(sc)
        self.table = ReferenceTable.build(sc.references, sc.A, sc.B)
        self.state = SwitchState.initial(runs, sc.T_u)
        self.tight = (tight or TightBound(sc, self.table)) if bound in ("tight", "nominal") else None
        s0 = int(sc.schedule[0])
        self.history = [((0, s0, 0, sc.T_u),) for _ in range(runs)]
        # phi(t) = sqrt(lmax/lmin * start^2 * decay + beta/lmin * noise_sum), eq. (6)
        self.phi_start = np.full(runs, self.bounds.R_Tu)
        self.phi_decay = np.ones(runs)
        self.phi_noise_sum = np.zeros(runs)
        k_star = sc.n_stages
        self._schedule = np.append(sc.schedule, sc.schedule[-1])
        self._targets = np.vstack([sc.ball_centers[1:], sc.ball_centers[-1:]])
        self._target_radius = np.append(sc.ball_radii[1:], np.inf)
        self._dwell = np.append(sc.dwell, 1)
        self._stage_length = np.append(sc.stage_lengths, 1)
        self._k_star = k_star
        self._reassigned: tuple[np.ndarray, np.ndarray] | None = None   # per run: (its stage or -1, the sensor)

    def sensor(self) -> np.ndarray:
        """s(t) per run, 0-based: the stage's scheduled sensor (Section 5), unless reassigned."""
        s = self._schedule[np.minimum(self.state.eta, self._k_star)]
        if self._reassigned is not None:
            eta, sensor = self._reassigned
            s = np.where(self.state.eta == eta, sensor, s)
        return s

    def reassign(self, sensor: int | np.ndarray, t: int | None = None, runs: np.ndarray | None = None) -> None:
        """Fail over: read `sensor` (0-based) instead of s(t) from tick t for the rest of the stage (every run, or
        the runs `runs` picks: a bool mask or indices; sensor one for all or one per run)."""
        n = len(self.state.eta)
        if self._reassigned is None:
            self._reassigned = (np.full(n, -1), np.zeros(n, dtype=int))
        picked = np.zeros(n, dtype=bool)
        picked[np.arange(n) if runs is None else runs] = True
        eta, to = self._reassigned
        self._reassigned = (np.where(picked, self.state.eta, eta), np.where(picked, sensor, to))
        if self.tight is not None and t is not None:
            for run in np.flatnonzero(picked):
                self._new_segment(int(run), t)

    def _new_segment(self, run: int, start: int) -> None:
        s = int(self.sensor()[run])
        entry = (start, s, int(self.state.eta[run]), int(self.state.t_eta[run]))
        hist = self.history[run]
        self.history[run] = hist[:-1] + (entry,) if hist[-1][0] == start else hist + (entry,)

    def _bounds_now(self, t: int) -> tuple[np.ndarray, np.ndarray | None]:
        """chi(t) per run, and phi_tight(t) per run (None with the theorem's bound, whose phi is incremental)."""
        if self.tight is None:
            return np.full(len(self.state.eta), float(self.bounds.chi(t))), None
        if t == self.sc.T_u and t > 0:   # control switches on: a new error map
            for run in range(len(self.history)):
                if self.history[run][-1][0] < t:
                    self._new_segment(run, t)
        # (a failover decided at t for t + 1 -- the backup's final did not come -- opens its segment at t + 1)
        values = np.array([self.tight.segment(h if h[-1][0] <= t else tuple(e for e in h if e[0] <= t)).bound(t)
                           for h in self.history])
        return values[:, 0], values[:, 1]

    def reference(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(r(t), u_r(t)) per run, eq. (5)."""
        return self.table.lookup(self.state.eta, t, self.state.t_eta)

    @property
    def complete(self) -> np.ndarray:
        return is_complete(self.state, self._k_star)

    def tick(self, t: int, xhat_s: np.ndarray, given: tuple[float, float] | None = None) -> TickDecision:
        """Algorithm 1 at tick t: control law, f(t), switching; advances the state to t+1.

        given: (chi(t), phi(t)) computed by the caller (one run), instead of the law's own bound."""
        sc, tb = self.sc, self.bounds
        eta = self.state.eta
        idx = np.minimum(eta, self._k_star)
        s_now = self.sensor()
        r, u_r = self.reference(t)
        control_on = t >= sc.T_u
        u = control_law(xhat_s, r, u_r, sc.K, control_on)
        chi_t, phi_tight = self._bounds_now(t) if given is None else (np.array([given[0]]), np.array([given[1]]))
        phi_t = tb.phi(self.phi_start, self.phi_decay, self.phi_noise_sum) if phi_tight is None else phi_tight
        f = event_bound(chi_t, phi_t, xhat_s, r, self._targets[idx])
        cause = np.full(len(eta), NO_SWITCH)
        if control_on:
            self.state, cause = switch_step(self.state, t, f, self._target_radius[idx], self._dwell[idx],
                                            self._stage_length[idx], self._k_star)
            switched = cause != NO_SWITCH
            self.phi_decay = np.where(switched, 1.0, self.phi_decay * tb.lam)
            self.phi_noise_sum = np.where(switched, 0.0, tb.lam * self.phi_noise_sum + tb.phi_increment(chi_t))
            self.phi_start = np.where(switched, sc.ball_radii[np.minimum(self.state.eta, self._k_star)],
                                      self.phi_start)
            if self.tight is not None:
                for run in np.flatnonzero(switched):
                    self._new_segment(int(run), t + 1)
        return TickDecision(t=t, eta=eta, s=s_now, r=r, u_r=u_r, u=u, chi=chi_t, phi=phi_t,
                            f=f, cause=cause)


@dataclass(frozen=True, slots=True)
class OneDecision:
    """TickDecision of a single run, in plain values: what the center process sends and records at tick t."""

    t: int
    eta: int             # valid at t
    s: int               # s(t), 0-based
    r: np.ndarray
    u_r: np.ndarray
    u: np.ndarray
    chi: float
    phi: float
    f: float
    cause: int


class OneRun:
    """Algorithm 1 for the one run of a center process: CenterLaw with a batch of one, read as plain values."""

    def __init__(self, law: CenterLaw) -> None:
        self.law = law
        self.table = law.table

    @property
    def eta(self) -> int:
        return int(self.law.state.eta[0])

    @property
    def t_eta(self) -> int:
        return int(self.law.state.t_eta[0])

    @property
    def sensor(self) -> int:
        """s(t), 0-based (model/law.CenterLaw.sensor)."""
        return int(self.law.sensor()[0])

    @property
    def complete(self) -> bool:
        return bool(self.law.complete[0])

    def reassign(self, sensor: int, t: int | None = None) -> None:
        self.law.reassign(sensor, t)

    def tick(self, t: int, xhat_s: np.ndarray, given: tuple[float, float] | None = None) -> OneDecision:
        """CenterLaw.tick for this run: u(t) by (5), f(t), the switch; the state advanced to t + 1."""
        d = self.law.tick(t, xhat_s[None, :], given)
        return OneDecision(t, int(d.eta[0]), int(d.s[0]), d.r[0], d.u_r[0], d.u[0], float(d.chi[0]),
                           float(d.phi[0]), float(d.f[0]), int(d.cause[0]))
