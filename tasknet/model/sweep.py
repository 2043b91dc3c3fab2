"""A robustness sweep: a grid over fault parameters, each point a faults list, each run's numbers and their spread.

The parameters (`tasknet sweep --vary NAME=V1,V2,...`), each a faults list the engine applies (I26, I27):

    loss     p: every link loses its consensus iterates with probability p, both ways, from tick `at` on
    s_loss   p: the same on the links (both ways) of every sensor the schedule names, s(t) of any stage
    cuts     k: k links drawn at random (one permutation of the edges per seed, so k + 1 cuts the same k and
             one more) are cut at tick `at`, for good
    s_down   d: the links of s(at), the sensor the schedule names for the stage tick `at` falls in (stages of
             their full lengths), are cut at `at` and healed d ticks later (0: no fault)
    kills    k: k sensors the schedule does not name, drawn at random (one permutation per seed, skipping any
             that would split the graph: k + 1 kills the same k and one more), killed for good at `at` (I29)
    s_out    p: every sensor the schedule names loses what it sends (its iterates and its finals to the center)
             with probability p, from tick `at` on (a node's own loss, I30)
    y_loss   p: the plant loses each y_i(t) (and the tick(t) on it) with probability p, from `at` on (I30)
    u_loss   p: the center loses each u(t) with probability p, from `at` on: the plant holds the last (I30)
    s_kill   1: s(at), the sensor the schedule names for the stage tick `at` falls in, killed for good at `at`;
             the center fails over (I31); 0: no fault
    down     d: the first sensor of the kills' permutation paused at `at` and resumed d ticks later, rejoining
             then (I32; 0: no fault)
    s_slow   k: the clock of every sensor the schedule names runs k ticks slow from `at` on (a `slow` fault, I35;
             0: no fault)

Interpretation I28 (docs/interpretations.md) fixes what the names mean.  A point's runs are the Monte Carlo
runs 0..R-1 of the seed: each its own noise and, under a loss, its own lost
messages; under cuts every run loses the same links.  Pure numpy, no I/O.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from tasknet.model.certificate import exceeds, switch_check
from tasknet.model.faults import Fault
from tasknet.model.graph import is_connected, neighbours
from tasknet.model.kinds.slow import MAX_BY
from tasknet.model.simulate import SimResult
from tasknet.model.system import Scenario


@dataclass(frozen=True)
class Parameter:
    name: str
    kind: type
    what: str
    at_default: str   # "start" (tick 0) or "last stage" (the last stage's start, its full lengths before it)


PARAMETERS = {p.name: p for p in (
    Parameter("loss", float, "loss on every link, both ways", "start"),
    Parameter("s_loss", float, "loss on the links of every scheduled sensor s(t), both ways", "start"),
    Parameter("cuts", int, "links cut at random, for good", "last stage"),
    Parameter("s_down", int, "ticks the links of s(t) are down", "last stage"),
    Parameter("kills", int, "sensors killed at random, for good (never s(t))", "last stage"),
    Parameter("s_out", float, "loss of what every scheduled sensor s(t) sends (iterates and finals)", "start"),
    Parameter("y_loss", float, "loss of the plant's y(t) to each sensor", "start"),
    Parameter("u_loss", float, "loss of the center's u(t) to the plant", "start"),
    Parameter("s_kill", int, "s(t) killed for good (1) or not (0): the center's failover", "last stage"),
    Parameter("down", int, "ticks a sensor is down, paused and resumed (never s(t))", "last stage"),
    Parameter("s_slow", int, "ticks the clock of every scheduled sensor s(t) runs slow", "start"),
)}


class SweepError(ValueError):
    """A --vary or --at that cannot be swept (the message names it)."""


def parse_vary(text: str, sc: Scenario) -> tuple[str, list[float | int]]:
    """`NAME=V1,V2,...` -> (NAME, values), each value checked for its parameter."""
    name, sep, values = text.partition("=")
    if not sep or name not in PARAMETERS:
        raise SweepError(f"--vary {text}: must be NAME=V1,V2,... with NAME one of {', '.join(PARAMETERS)}")
    p = PARAMETERS[name]
    out: list[float | int] = []
    for raw in values.split(","):
        try:
            value = p.kind(raw)
        except ValueError:
            raise SweepError(f"--vary {name}: {raw!r} is not {'an integer' if p.kind is int else 'a number'}") \
                from None
        if p.kind is float and not 0 <= value <= 1:
            raise SweepError(f"--vary {name}: a loss is a probability in [0, 1], got {raw}")
        if p.kind is int and value < 0:
            raise SweepError(f"--vary {name}: must be >= 0, got {raw}")
        if name == "cuts" and value > len(sc.edges):
            raise SweepError(f"--vary cuts: the graph has {len(sc.edges)} links, got {raw}")
        if name == "kills" and value > sc.n_sensors - len({int(s) for s in sc.schedule}):
            raise SweepError(f"--vary kills: {sc.n_sensors - len({int(s) for s in sc.schedule})} sensors are not "
                             f"scheduled, got {raw}")
        if name == "s_kill" and value > 1:
            raise SweepError(f"--vary s_kill: 0 or 1, got {raw}")
        if name == "down" and not killable(sc, sc.seed, 1):
            raise SweepError("--vary down: every sensor is scheduled or would split the graph")
        if name == "s_slow" and value > MAX_BY:
            raise SweepError(f"--vary s_slow: at most {MAX_BY} ticks, got {raw}")
        if name in ("s_down", "down") and value > sc.horizon:
            raise SweepError(f"--vary {name}: the run is at most {sc.horizon} ticks, got {raw}")
        out.append(value)
    if len(set(out)) != len(out):
        raise SweepError(f"--vary {name}: a value is given twice")
    return name, out


MAX_POINTS = 100_000   # a grid larger than this is a mistake, not an experiment (points x runs: cli/cli_sweep.py)


def grid(varies: list[tuple[str, list]]) -> list[dict[str, float | int]]:
    """Every combination of the varied values, the first --vary slowest."""
    names = [n for n, _ in varies]
    if len(set(names)) != len(names):
        raise SweepError("--vary: a parameter is varied twice")
    count = int(np.prod([len(v) for _, v in varies], dtype=float))
    if count > MAX_POINTS:
        raise SweepError(f"--vary: {count:.3g} points; a sweep has at most {MAX_POINTS}")
    return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in varies))]


def stage_start(sc: Scenario, stage: int) -> int:
    """The tick stage `stage` starts at when every stage before it runs to its timeout."""
    return int(sc.T_u + sc.stage_lengths[:stage].sum())


def scheduled_at(sc: Scenario, t: int) -> int:
    """s(t) (0-based) for the stage tick t falls in, the stages at their full lengths."""
    ends = sc.T_u + np.cumsum(sc.stage_lengths)
    return int(sc.schedule[min(int(np.searchsorted(ends, t, side="right")), len(ends) - 1)])


def default_at(sc: Scenario, names: list[str]) -> int:
    """When the faults start unless --at says: tick 0 for losses, the last stage's start for cuts and down time."""
    lasts = [PARAMETERS[n].at_default == "last stage" for n in names]
    return stage_start(sc, sc.n_stages - 1) if any(lasts) else 0


def killable(sc: Scenario, seed: int, k: int) -> list[int]:
    """k sensors (0-based) to kill: the schedule's never, in one seeded order, each only if the graph of the rest
    stays connected."""
    scheduled = {int(s) for s in sc.schedule}
    chosen: list[int] = []
    for i in np.random.default_rng([seed, 0x4B11]).permutation(sc.n_sensors):
        if len(chosen) == k:
            break
        alive = [j for j in range(sc.n_sensors) if j not in chosen and j != i]
        if int(i) not in scheduled and is_connected(sc.adjacency[np.ix_(alive, alive)]):
            chosen.append(int(i))
    return chosen


def _link_losses(sc: Scenario, sensors: set[int] | None, p: float, at: int) -> list[Fault]:
    nbrs = neighbours(sc.adjacency)
    return [Fault(at, "delay", f"sensor/{j + 1}", loss=p, peer=f"sensor/{i + 1}")
            for i in range(sc.n_sensors) for j in nbrs[i]
            if sensors is None or i in sensors or int(j) in sensors]


def point_faults(sc: Scenario, point: dict[str, float | int], at: int, seed: int) -> list[Fault]:
    """The faults list of one grid point."""
    faults: list[Fault] = []
    for name, value in point.items():
        if name == "loss" and value > 0:
            faults += _link_losses(sc, None, float(value), at)
        elif name == "s_loss" and value > 0:
            faults += _link_losses(sc, {int(s) for s in sc.schedule}, float(value), at)
        elif name == "cuts" and value > 0:
            order = np.random.default_rng([seed, 0x5C07]).permutation(len(sc.edges))
            faults += [Fault(at, "cut", f"sensor/{int(a) + 1}", peer=f"sensor/{int(b) + 1}")
                       for a, b in sc.edges[order[: int(value)]]]
        elif name == "kills" and value > 0:
            chosen = killable(sc, seed, int(value))
            if len(chosen) < value:
                raise SweepError(f"--vary kills: only {len(chosen)} sensors can be killed without splitting the graph "
                                 f"(seed {seed}), got {value}")
            faults += [Fault(at, "kill", f"sensor/{i + 1}") for i in chosen]
        elif name == "s_out" and value > 0:
            faults += [Fault(at, "delay", f"sensor/{s + 1}", loss=float(value)) for s in sorted({int(j) for j in
                                                                                              sc.schedule})]
        elif name in ("y_loss", "u_loss") and value > 0:
            faults.append(Fault(at, "delay", "plant" if name == "y_loss" else "center", loss=float(value)))
        elif name == "s_kill" and value > 0:
            faults.append(Fault(at, "kill", f"sensor/{scheduled_at(sc, at) + 1}"))
        elif name == "down" and value > 0:   # (the next of the kills' permutation: never a sensor killed too)
            k = int(point.get("kills", 0))
            chosen = killable(sc, seed, k + 1)
            if len(chosen) <= k:
                raise SweepError(f"--vary kills={k:g}, down={value:g}: no sensor is left to pause once {k} are killed "
                                 f"without splitting the graph (seed {seed})")
            node = f"sensor/{chosen[k] + 1}"
            faults += [Fault(at, "pause", node), Fault(at + int(value), "resume", node)] \
                if at + int(value) < sc.horizon else [Fault(at, "kill", node)]   # (down to the end: for good)
        elif name == "s_slow" and value > 0:
            faults += [Fault(at, "slow", f"sensor/{s + 1}", by=int(value)) for s in sorted({int(j) for j in
                                                                                         sc.schedule})]
        elif name == "s_down" and value > 0:
            s = scheduled_at(sc, at)
            faults += [Fault(at, "cut", f"sensor/{s + 1}", peer=f"sensor/{int(j) + 1}")
                       for j in neighbours(sc.adjacency)[s]]
            if at + int(value) < sc.horizon:
                faults.append(Fault(at + int(value), "heal", f"sensor/{s + 1}"))
    return faults


# ------------------------------------------------------------------ the numbers of each run, and their spread


def run_metrics(res: SimResult, peak_from: int) -> dict[str, np.ndarray]:
    """Per run: the final and the peak (from tick peak_from on) estimation error, the tick and cause of each
    switch (NaN / "" where it did not switch), ticks the bound behind f(t) was false, unsafe switches."""
    sc, R = res.scenario, res.runs
    est = res.estimation_error
    last = np.array([np.flatnonzero(np.isfinite(est[:, r]))[-1] for r in range(R)])
    out: dict[str, np.ndarray] = {
        "est_final": est[last, np.arange(R)],
        "est_peak": np.nanmax(est[min(peak_from, res.ticks - 1):], axis=0),
        "track_final": res.tracking_error[last, np.arange(R)],
        "bound_violations": exceeds(est, res.chi).sum(axis=0),
    }
    unsafe = np.zeros(R, dtype=int)
    for k in range(1, sc.n_stages + 1):
        ticks, causes = np.full(R, np.nan), np.full(R, "", dtype=object)
        for r in range(R):
            for s in res.switches[r]:
                if s.to_eta == k:
                    ticks[r], causes[r] = s.t, s.cause
                    if s.cause == "event" and not switch_check(sc, s.t, k, s.cause, res.x[s.t, r])["inside"]:
                        unsafe[r] += 1
        out[f"switch_{k}_t"], out[f"switch_{k}_cause"] = ticks, causes
    out["unsafe_switches"] = unsafe
    return out


def band(values: np.ndarray) -> dict[str, float | None]:
    """Median and the 5-95 % band of the finite values (None where none is)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"median": None, "p5": None, "p95": None}
    p5, median, p95 = np.percentile(v, [5, 50, 95])
    return {"median": float(median), "p5": float(p5), "p95": float(p95)}


def point_summary(sc: Scenario, metrics: dict[str, np.ndarray]) -> dict:
    """One point's numbers over its runs: bands, and the share of runs by switch cause, violation, unsafety."""
    R = len(metrics["est_final"])
    out: dict = {"runs": R}
    for name in ("est_final", "est_peak", "track_final", "bound_violations"):
        out[name] = band(metrics[name])
    out["runs_bound_violated"] = int((metrics["bound_violations"] > 0).sum())
    out["unsafe_switches"] = int(metrics["unsafe_switches"].sum())
    out["runs_unsafe"] = int((metrics["unsafe_switches"] > 0).sum())
    out["switches"] = []
    for k in range(1, sc.n_stages + 1):
        causes = metrics[f"switch_{k}_cause"]
        out["switches"].append({"to_eta": k, **{f"t_{q}": v for q, v in band(metrics[f"switch_{k}_t"]).items()},
                                "event": int((causes == "event").sum()), "timeout": int((causes == "timeout").sum()),
                                "none": int((causes == "").sum())})
    return out
