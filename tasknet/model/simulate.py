"""In-process engine: Algorithms 1 and 2 and system (1), vectorised over runs x sensors.

The reference every other engine is compared with.  Runs are independent
(run r draws its own noise, model/noise.py); a run stops at its completion
tick (I3), and its rows after that are NaN / -1.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tasknet.model import estimator
from tasknet.model.bounds import TheoremBounds, theorem_bounds
from tasknet.model.engine_delivery import Delivery
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.graph import consensus_matrix, neighbours
from tasknet.model.law import CenterLaw, measure, measure_sensor, plant_step
from tasknet.model.noise import RunNoise, draw_run
from tasknet.model.sensor_step import SensorModel, SensorStep
from tasknet.model.switching import CAUSES, NO_SWITCH
from tasknet.model.system import Scenario


@dataclass
class Switch:
    t: int          # the tick at which Algorithm 1's condition held; t_eta = t + 1
    to_eta: int
    cause: str      # "event" or "timeout"
    f: float

    def as_dict(self) -> dict:
        return {"t": self.t, "to_eta": self.to_eta, "cause": self.cause, "f": self.f}


@dataclass
class SimResult:
    """Per-tick arrays, shape (ticks, runs, ...); NaN (or -1) where a run had completed."""

    scenario: Scenario
    bounds: TheoremBounds
    first_run: int
    seed: int
    ticks: int
    eta: np.ndarray        # (T, R)
    s: np.ndarray          # (T, R), 0-based
    x: np.ndarray          # (T, R, n)
    xhat_s: np.ndarray     # (T, R, n)
    r: np.ndarray          # (T, R, n)
    u: np.ndarray          # (T, R, p)
    f: np.ndarray          # (T, R)
    phi: np.ndarray        # (T, R)
    chi: np.ndarray        # (T, R); with the theorem's bound every run has the same chi(t)
    xhat_first: np.ndarray  # (T, N, n): every sensor's estimate in the first run
    switches: list[list[Switch]] = field(default_factory=list)
    wall_s: float = 0.0
    bound: str = "theorem"  # which bound drove f(t): "theorem" (eq. 6) or "tight" (model/tight.py)
    # run 0 under a node's own loss (I30): per tick the center's source (sensor or CHAIN, tick), the u applied and
    # its tick, and per sensor whether y(t) was used and the (eta, t_eta) it stepped on (model/engine_delivery.py)
    own_first: dict[str, np.ndarray] | None = None
    seeded_first: dict[tuple[int, int], tuple[int, ...] | str] = field(default_factory=dict)   # run 0's rejoins

    @property
    def runs(self) -> int:
        return self.eta.shape[1]

    @property
    def estimation_error(self) -> np.ndarray:
        """||xhat_s(t) - x(t)|| per tick and run (Section 5's eta(t) before averaging)."""
        return np.linalg.norm(self.xhat_s - self.x, axis=-1)

    @property
    def tracking_error(self) -> np.ndarray:
        """||x(t) - r(t)|| per tick and run (Section 5's tau(t) before averaging)."""
        return np.linalg.norm(self.x - self.r, axis=-1)


def simulate(sc: Scenario, runs: int | None = None, first_run: int = 0, seed: int | None = None,
             progress: Callable[[int, int], None] | None = None, bound: str | None = None,
             noise: list[RunNoise] | None = None, bounds: TheoremBounds | None = None,
             faults: LinkFaults | None = None) -> SimResult:
    """Run Monte Carlo runs first_run .. first_run+runs-1 of a scenario, all at once.

    bound: "theorem" or "tight" (default: the scenario's bounds.kind); noise: given instead of drawn
    (e.g. model.tight.worst_case_noise), one RunNoise per run; bounds: eq. (6)'s constants to use
    instead of the scenario's own (a graph with sensors removed has none: `tasknet chaos`'s reference);
    faults: link faults applied at their ticks (model/engine_faults.py, I26), and sensors' losses drawn for
    each run (I27).
    """
    started = time.perf_counter()
    bound = bound or sc.bound_kind
    runs = (sc.runs if runs is None else runs) if noise is None else len(noise)
    seed = sc.seed if seed is None else seed
    horizon, n_sensors = sc.horizon, sc.n_sensors
    noise = noise or [draw_run(sc, first_run + j, seed) for j in range(runs)]
    if faults is not None:
        faults = faults.bind(seed, range(first_run, first_run + runs))
    w = np.stack([nz.w for nz in noise], axis=1)          # (T, R, n)
    v = np.stack([nz.v for nz in noise], axis=1)          # (T, R, N, M)
    bounds = bounds or theorem_bounds(sc)
    center = CenterLaw(sc, runs, bounds, bound=bound)
    gains, outputs = estimator.stacked_padded_gains(sc.G, sc.C)
    mixing = consensus_matrix(sc.laplacian, sc.alpha)

    rec = _Recorder(horizon, runs, sc)
    x = np.stack([nz.x0 for nz in noise])
    xhat = np.broadcast_to(sc.initial_estimate, (runs, n_sensors, sc.n)).copy()
    rows = np.arange(runs)
    active = np.ones(runs, dtype=bool)
    switches: list[list[Switch]] = [[] for _ in range(runs)]
    # what reaches each role, under a node's own loss (I30) or a kill of s(t) (I31)
    own = Delivery(sc, faults, center) if faults is not None and faults.delivery else None
    seeded: dict[tuple[int, int], tuple[int, ...] | str] = {}   # run 0's rejoins (I32)
    last = 0
    for t in range(horizon):
        s = center.sensor()
        xhat_s = xhat[rows, s] if own is None else own.center_reads(t, xhat, s)
        eta = center.state.eta
        d = center.tick(t, xhat_s)
        rec.record(t, active, eta, d.s if own is None else own.recorded_s(d.s), x, xhat_s, d.r, d.u, d.f, d.phi,
                   d.chi, xhat[0])
        for j in np.flatnonzero(d.cause != NO_SWITCH):
            switches[j].append(Switch(t=t, to_eta=int(eta[j] + 1), cause=CAUSES[int(d.cause[j])], f=float(d.f[j])))
        y = measure(x, v[t], outputs)
        rejoining: list[int] = []
        if faults is not None and (faults.per_run or own is not None):   # a matrix per run and round (I27)
            if own is None:
                uhat = estimator.predicted_control(xhat, d.r, d.u_r, sc.K, t >= sc.T_u)
            else:   # each sensor on the decision it has, predicting where its y(t) was lost (I30)
                y_used, r_i, u_r_i = own.sensor_inputs(t)
                if y_used is not None:
                    y = np.where(y_used[..., None], y, np.einsum("imn,...in->...im", outputs, xhat))
                uhat = estimator.predicted_control(xhat, r_i, u_r_i, sc.K, t >= sc.T_u)
            xhat = estimator.estimation_update(xhat, uhat, y, sc.A, sc.B, gains, outputs)
            rejoining = faults.rejoining(t)
            round_0 = xhat.copy() if rejoining else None   # (what a rejoining sensor seeds from, I32)
            for l in range(sc.L):
                xhat = estimator.consensus_round_received(xhat, faults.received(t, l), sc.alpha)
        else:
            xhat = estimator.filter_step(xhat, y, d.r, d.u_r, t >= sc.T_u, sc.A, sc.B, sc.K, gains, outputs,
                                         faults.mixing(t) if faults is not None else mixing, sc.L)
        if faults is not None and (faults.kills or faults.outages):
            xhat[:, faults.dead(t)] = 0.0   # (killed: no one's input any more, I29)
        for j in rejoining:
            xhat[:, j] = _seed(sc, faults.seeds(t, j), round_0, seeded, t, j)
        x = plant_step(x, d.u if own is None else own.applied(t, d.u), w[t], sc.A, sc.B)
        last = t
        active &= ~center.complete
        if progress is not None and (t % 50 == 0 or not active.any()):
            progress(t + 1, horizon)
        if not active.any():
            break
    res = rec.result(sc, bounds, first_run, seed, last + 1, switches, time.perf_counter() - started)
    res.bound = bound
    if own is not None:
        res.own_first = {name: np.array(rows_[: res.ticks]) for name, rows_ in own.first.items()}
    res.seeded_first = seeded
    _unrecorded_after_kills(res, faults)
    return res


def _seed(sc: Scenario, seeds: np.ndarray, round_0: np.ndarray, seeded: dict, t: int, j: int) -> np.ndarray:
    """xhat_j(t+1) of a sensor rejoining in step t, per run: the mean of the round-0 iterates xbar_{i,0}(t+1) it
    received (seeds (R, N)), or the initial estimate where none came (agents/rejoin.rejoin_as_scripted, I32)."""
    count = seeds.sum(axis=1)
    mean = (seeds[..., None] * round_0).sum(axis=1) / np.maximum(count, 1)[:, None]
    seeded[(t, j)] = tuple(int(i) for i in np.flatnonzero(seeds[0])) or "initial"
    return np.where(count[:, None] > 0, mean, np.asarray(sc.initial_estimate, dtype=float))


def _unrecorded_after_kills(res: SimResult, faults: LinkFaults | None) -> None:
    """A sensor killed for good at tick k has no estimate after xhat_j(k) (its records end there, I29); one killed
    and restarted at r none between: xhat_j(k+1) .. xhat_j(r-1) (I32)."""
    for j, k in (faults.kills.items() if faults is not None else ()):
        res.xhat_first[k + 1:, j] = np.nan
    for j, (k, r) in (faults.outages.items() if faults is not None else ()):
        res.xhat_first[k + 1: r, j] = np.nan


class _Recorder:
    def __init__(self, horizon: int, runs: int, sc: Scenario) -> None:
        nan = np.nan
        self.eta = np.full((horizon, runs), -1)
        self.s = np.full((horizon, runs), -1)
        self.x = np.full((horizon, runs, sc.n), nan)
        self.xhat_s = np.full((horizon, runs, sc.n), nan)
        self.r = np.full((horizon, runs, sc.n), nan)
        self.u = np.full((horizon, runs, sc.p), nan)
        self.f = np.full((horizon, runs), nan)
        self.phi = np.full((horizon, runs), nan)
        self.chi = np.full((horizon, runs), nan)
        self.xhat_first = np.full((horizon, sc.n_sensors, sc.n), nan)
        self.first_active_until = horizon

    def record(self, t: int, active: np.ndarray, eta: np.ndarray, s: np.ndarray, x: np.ndarray,
               xhat_s: np.ndarray, r: np.ndarray, u: np.ndarray, f: np.ndarray, phi: np.ndarray,
               chi: np.ndarray, xhat_first: np.ndarray) -> None:
        for name, value in (("eta", eta), ("s", s), ("x", x), ("xhat_s", xhat_s), ("r", r), ("u", u),
                            ("f", f), ("phi", phi), ("chi", chi)):
            getattr(self, name)[t, active] = value[active]
        if active[0]:
            self.xhat_first[t] = xhat_first

    def result(self, sc: Scenario, bounds: TheoremBounds, first_run: int, seed: int, ticks: int,
               switches: list[list[Switch]], wall_s: float) -> SimResult:
        cut = slice(0, ticks)
        return SimResult(scenario=sc, bounds=bounds, first_run=first_run, seed=seed, ticks=ticks,
                         eta=self.eta[cut], s=self.s[cut], x=self.x[cut], xhat_s=self.xhat_s[cut],
                         r=self.r[cut], u=self.u[cut], f=self.f[cut], phi=self.phi[cut], chi=self.chi[cut],
                         xhat_first=self.xhat_first[cut], switches=switches, wall_s=wall_s)


def simulate_per_sensor(sc: Scenario, run: int = 0, seed: int | None = None,
                        faults: LinkFaults | None = None) -> SimResult:
    """One run as a plain per-sensor Python loop (what a MATLAB-style script does).

    Each sensor steps through model/sensor_step.SensorStep with its neighbours' iterates, as a sensor process
    does; the benchmark's baseline and the check that both forms of Algorithm 2 agree (with link faults too: each
    sensor sums only the neighbours it still has a link to).
    """
    started = time.perf_counter()
    seed = sc.seed if seed is None else seed
    nz = draw_run(sc, run, seed)
    if faults is not None and (faults.delivery or faults.outages):
        raise ValueError("the per-sensor loop applies link faults and kills of unscheduled sensors only, not a node's "
                         "own loss, the center's failover or a rejoin")
    if faults is not None:
        faults = faults.bind(seed, [run])
    bounds = theorem_bounds(sc)
    center = CenterLaw(sc, 1, bounds)
    nbrs = neighbours(sc.adjacency)
    models = [SensorModel.of(sc, i, center.table) for i in range(sc.n_sensors)]
    dims = sc.output_dims
    rec = _Recorder(sc.horizon, 1, sc)
    x = nz.x0.copy()
    xhat = [np.array(sc.initial_estimate, dtype=float) for _ in range(sc.n_sensors)]
    one = np.ones(1, dtype=bool)
    switches: list[list[Switch]] = [[]]
    last = 0
    for t in range(sc.horizon):
        s = int(center.sensor()[0])
        eta = center.state.eta.copy()
        decision = (int(eta[0]), int(center.state.t_eta[0]))   # valid at t: what the sensors step on
        d = center.tick(t, xhat[s][None, :])
        rec.record(t, one, eta, d.s, x[None], xhat[s][None], d.r, d.u, d.f, d.phi, d.chi, np.array(xhat))
        if d.cause[0] != NO_SWITCH:
            switches[0].append(Switch(t=t, to_eta=int(eta[0] + 1), cause=CAUSES[int(d.cause[0])], f=float(d.f[0])))
        dead = set(faults.dead(t)) if faults is not None else set()
        steps = {i: SensorStep(models[i], t, xhat[i], measure_sensor(sc.C[i], x, nz.v[t, i, : dims[i]]), decision)
                 for i in range(sc.n_sensors) if i not in dead}   # (killed for good: no step, no one sums it, I29)
        summed = [[nbrs[i]] * sc.L for i in range(sc.n_sensors)] if faults is None else \
            [faults.summed(t, i, nbrs[i], sc.L) for i in range(sc.n_sensors)]
        for l in range(sc.L):   # (synchronous: round l sums the neighbours' iterates of round l - 1)
            iterates = {i: s.xbar for i, s in steps.items()}
            for i, s in steps.items():
                s.round([(int(j), iterates[int(j)]) for j in summed[i][l]])
        xhat = [steps[i].done()[0] if i in steps else xhat[i] for i in range(sc.n_sensors)]
        x = sc.A @ x + sc.B @ d.u[0] + nz.w[t]
        last = t
        if center.complete[0]:
            break
    res = rec.result(sc, bounds, run, seed, last + 1, switches, time.perf_counter() - started)
    _unrecorded_after_kills(res, faults)
    return res
