"""Every run's certificate audit (model/certificate.py), with the bound sound for the network it had.

The realised network comes from the records: each sensor's rows say where a step was not Algorithm 2
on the whole graph (`dev`: the neighbours summed per round, y not used, a stale tick, a rejoin's seed),
the center's rows where its estimate came from (`src`), the plant's rows the u it applied.  A step a
sensor's records lack although a neighbour summed its iterate there (a killed process loses its last
unflushed rows) is taken from the reports the center received (`records/center/reports`, --bound tight: a
structure holds until the sensor's next report), else as the structure of the sensor's last row, and counted
(`steps_assumed`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from tasknet.bus.record_rows import RowLimits
from tasknet.bus.records import read_rows
from tasknet.model.certificate import audit, ratio
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.graph import neighbours
from tasknet.model.realised import (
    CHAIN,
    NOMINAL,
    CenterTick,
    ErrorModel,
    Realised,
    Step,
    WindowedBound,
    exact_bounds,
    nominal_realised,
    seeded_of,
    step_of,
)
from tasknet.model.simulate import SimResult
from tasknet.model.switching import NO_SWITCH
from tasknet.model.tight import TightBound, bounds_along

FLOPS_PER_S = 1e10        # this machine's numpy, roughly (a 2100-tick paper audit: 7e10 flops in ~4 s)
AUDIT_BUDGET_S = 30.0     # the exact audit above this: the windowed one; above it too: not computed


def history_of(res: SimResult, run: int = 0) -> tuple[tuple[int, int, int, int], ...]:
    """model/tight.py's segments of one run: a new one at T_u, at each switch and wherever s(t) changed."""
    sc = res.scenario
    hist = [(0, int(res.s[0, run]), 0, sc.T_u)]
    eta, t_eta = 0, sc.T_u
    switched = {s.t for s in res.switches[run]}
    for t in range(1, res.ticks):
        if t - 1 in switched:
            eta, t_eta = eta + 1, t
        s = int(res.s[t, run])
        if s < 0:
            break
        if t == sc.T_u or t - 1 in switched or s != hist[-1][1]:
            hist.append((t, s, eta, t_eta))
    return tuple(hist)


def nominal_sound(res: SimResult) -> np.ndarray:
    """The sound bound of a run on the whole graph (no fault): model/tight.py along its own history."""
    if res.bound in ("tight", "nominal"):
        return np.column_stack([res.chi[:, 0], res.phi[:, 0]])
    tb = TightBound(res.scenario)
    return bounds_along(tb, history_of(res), np.arange(res.ticks))


def audit_cost_s(sc, ticks: int, windowed: bool = False) -> float:
    """Seconds the exact (or windowed) audit of a run this size takes here, roughly."""
    d = (sc.n_sensors + 2) * sc.n
    steps = ticks * min(ticks, 600) / 2 if windowed else ticks * ticks / 2
    return steps * 2 * sc.n * d * d * 2 / FLOPS_PER_S


def sound_bound(sc, realised: Realised, ticks: int) -> tuple[np.ndarray | None, str]:
    """(chi, phi) sound for the realised network and how they were computed."""
    model = ErrorModel(sc)
    if audit_cost_s(sc, ticks) <= AUDIT_BUDGET_S:
        return exact_bounds(model, realised), "exact"
    if audit_cost_s(sc, ticks, windowed=True) <= AUDIT_BUDGET_S:
        online = WindowedBound(model, realised)
        return np.array([online.bound(t) for t in range(ticks)]), "windowed (H = 600, never below exact)"
    return None, f"not computed: {sc.n_sensors} sensors x {ticks} ticks is beyond the audit's time budget"


def engine_realised(res: SimResult, faults: LinkFaults) -> Realised:
    """Run 0 of an engine run with faults as a realised network: each step's summed neighbours per round (I26,
    I27), and under a node's own loss (I30) the y(t) not used, the stale decisions stepped on, where the center's
    estimate came from and the u the plant applied."""
    sc = res.scenario
    decisions, eta, t_eta = [], 0, sc.T_u
    switched = {s.t for s in res.switches[0]}
    for k in range(res.ticks):
        decisions.append((eta, t_eta, int(res.s[k, 0])))
        if k in switched:
            eta, t_eta = eta + 1, k + 1
    realised = nominal_realised(sc, decisions, res.u[:, 0])
    own = res.own_first
    if own is not None:
        for k, c in enumerate(realised.center):
            c.source, c.u_applied = (int(own["src"][k, 0]), int(own["src"][k, 1])), own["u_applied"][k]
    nbrs = [tuple(int(j) for j in row) for row in neighbours(sc.adjacency)]
    faults = faults.bind(res.seed, [res.first_run])
    for k in range(res.ticks):
        dead = faults.dead(k)
        for i in dead:
            seed = res.seeded_first.get((k, i))   # (a rejoin, I32: seeded in this step, not computed)
            realised.steps[(k, i)] = Step(running=False) if seed is None else Step(seed=seed)
        for i in range(sc.n_sensors):
            if i in dead:
                continue
            summed = faults.summed(k, i, nbrs[i], max(sc.L, 1))
            step = Step(summed=summed) if any(len(round_) != len(nbrs[i]) for round_ in summed) else NOMINAL
            if own is not None:
                tick = tuple(int(v) for v in own["tick"][k, i])
                step = replace(step, y=bool(own["y_used"][k, i]),
                               tick=None if tick == decisions[k][:2] else tick)
            if not step.nominal:
                realised.steps[(k, i)] = step
    return realised


def certify(res: SimResult, records: Path | None = None,
            realised: Realised | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """summary.json's `certificate` and the trace's certificate columns for a run.

    records: a cluster run's records (the realised network); realised: an engine run's network under its faults
    (engine_realised); neither: the engine's run, on the whole graph."""
    sc = res.scenario
    assumed = 0
    if records is None and realised is None:
        sound, method = nominal_sound(res), "nominal (the engine's network is the whole graph)"
        faulted = False
    else:
        if realised is None:
            realised, assumed = realised_from_records(sc, records, res)
        faulted = realised.faulted
        if not faulted:
            sound, method = nominal_sound(res), "nominal (no fault reached the estimates: the realised network " \
                                               "was the whole graph)"
        else:
            sound, method = sound_bound(sc, realised, res.ticks)
    cert = audit(res, sound, method)
    cert["faulted"] = faulted
    cert["steps_assumed"] = assumed
    est, track = res.estimation_error[:, 0], res.tracking_error[:, 0]
    cols = {"chi_ratio": ratio(est, res.chi[:, 0]), "phi_ratio": ratio(track, res.phi[:, 0])}
    if sound is not None:
        cols.update({"chi_sound": sound[:, 0], "phi_sound": sound[:, 1],
                     "chi_sound_ratio": ratio(est, sound[:, 0])})
    return cert, cols


def realised_from_records(sc, records: Path, res: SimResult) -> tuple[Realised, int]:
    """The run's realised network from its records, and how many steps had to be taken as nominal."""
    T, N, L = res.ticks, sc.n_sensors, sc.L
    limits = RowLimits.of(sc)
    center = {int(r["t"]): r for r in read_rows(records / "center", limits)}
    plant = {int(r["t"]): r for r in read_rows(records / "plant", limits)}
    ticks: list[CenterTick] = []
    t_eta = sc.T_u
    for t in range(T):
        row = center.get(t)
        if row is None:
            raise ValueError(f"the center's records lack tick {t}")
        if t > 0 and int(center[t - 1]["cause"]) != NO_SWITCH:
            t_eta = t
        src = row.get("src") or [int(row["s"]), t]
        source = (CHAIN if src[0] == 0 else int(src[0]) - 1, int(src[1]))
        u = np.array(row["u"], dtype=float)
        applied = np.array(plant[t]["u"], dtype=float) if t in plant else u
        ticks.append(CenterTick(int(row["eta"]), t_eta, source, u, applied))
    nbrs = [tuple(int(j) for j in row) for row in neighbours(sc.adjacency)]
    steps: dict[tuple[int, int], Step] = {}
    ran = np.zeros((T, N), dtype=bool)        # step k of sensor i is known (a row describes it)
    summed_by: dict[tuple[int, int], bool] = {}
    for i in range(N):
        path = records / f"sensor-{i + 1}"
        rows = read_rows(path, limits) if path.is_dir() else []
        for row in rows:
            t = int(row["t"])
            if t <= 0 or t > T:
                continue
            dev = row.get("dev") or {}
            seed = dev.get("seed")
            if seed is None:   # a normal step t - 1
                k = t - 1
                ran[k, i] = True
                step = step_of(dev)
                if not step.nominal:
                    steps[(k, i)] = step
                for p in step.summed or [nbrs[i]] * L:
                    for j in p:
                        summed_by[(k, j)] = True
            elif seed in ("own", "skip"):   # predicted from tick `from` on tk: steps from..t-1, no y, no one
                tick = tuple(dev["tk"])
                for k in range(int(dev["from"]), t):
                    if k < T:
                        ran[k, i] = True
                        steps[(k, i)] = Step(summed=((),) * L, y=False, tick=tick)
            else:   # seeded at step t - 1: the mean of these neighbours' round-0 iterates, or xhat(0)
                ran[t - 1, i] = True
                steps[(t - 1, i)] = seeded_of(dev)
    reported = _reports(records)
    assumed = 0
    for i in range(N):
        last = Step()   # the structure of its last recorded step: it holds until it changes
        for k in range(T - 1):
            if ran[k, i]:
                st = steps.get((k, i))
                if st is None or st.seed is None:
                    last = Step(summed=st.summed) if st is not None else Step()
                continue
            if not summed_by.get((k, i)):
                steps[(k, i)] = Step(running=False)
                continue
            assumed += 1   # (its row was lost -- a neighbour summed its iterate, so it ran): as reported, or mirrored
            st = _reported_step(reported.get(i + 1, []), k, L)
            st = st if st is not None else _mirrored(k, i, steps, ran, summed_by, nbrs, L, last)
            if not st.nominal:
                steps[(k, i)] = st
    return Realised(steps, ticks), assumed


def _mirrored(k: int, i: int, steps: dict[tuple[int, int], Step], ran: np.ndarray,
              summed_by: dict[tuple[int, int], bool], nbrs: list[tuple[int, ...]], rounds: int, last: Step) -> Step:
    """Step k of sensor i, whose row was lost (a SIGKILL takes the rows not written out yet), as its neighbours'
    rows mirror it: in round l it summed neighbour j if j's row says j summed it -- a cut, an outage or a rejoin
    leaves both ends out alike (a one-way loss is what it guesses wrong) -- and a neighbour whose row is lost too
    as in its own last recorded step.  Before, the last recorded step alone: a neighbour's restart or a cut's heal
    inside the lost rows made the rebuilt bound unsound (chaos, small seed 1: 2.8x)."""
    if rounds == 0:
        return last

    def summed_it(j: int, l: int) -> bool:
        if ran[k, j]:
            sj = steps.get((k, j))
            return sj is None or (sj.seed is None and sj.running and (not sj.summed or i in sj.summed[l]))
        if summed_by.get((k, j)):   # (its row lost too)
            return not last.summed or j in last.summed[l]
        return False   # (it did not run step k)

    summed = tuple(tuple(j for j in nbrs[i] if summed_it(j, l)) for l in range(rounds))
    return Step() if all(len(p) == len(nbrs[i]) for p in summed) else Step(summed=summed)


def _reports(records: Path) -> dict[int, list[dict]]:
    """The reports the center received (--bound tight), per sensor (1-based), by step."""
    path = records / "center" / "reports"
    out: dict[int, list[dict]] = {}
    for row in read_rows(path) if path.is_dir() else []:
        out.setdefault(int(row["i"]), []).append(row)
    for rows in out.values():
        rows.sort(key=lambda r: r["s"])
    return out


def _reported_step(rows: list[dict], k: int, rounds: int) -> Step | None:
    """Step k's structure as the sensor's reports have it: its newest report at or before k (a seed only at its own
    step); None without one."""
    before = [r for r in rows if r["s"] <= k and (r.get("seed") is None or r["s"] == k)]
    if not before:
        return None
    return seeded_of(before[-1]) or step_of(before[-1], max(rounds, 1))


def result_from_trace(sc, trace, summary: dict) -> SimResult:
    """A run's first-run signals back from its trace.parquet and summary.json (for re-auditing a finished run)."""
    from tasknet.model.bounds import theorem_bounds
    from tasknet.model.simulate import Switch

    def col(name: str) -> np.ndarray:
        return np.array(trace.column(name).to_pylist(), dtype=float)

    x, xhat_s, r = col("x"), col("xhat_s"), col("r")
    T = len(x)
    switches = [Switch(t=int(s["t"]), to_eta=int(s["to_eta"]), cause=str(s["cause"]), f=float(s.get("f") or 0.0))
                for s in summary.get("switches") or []]
    return SimResult(scenario=sc, bounds=theorem_bounds(sc),
                     first_run=0, seed=0, ticks=T, eta=col("eta").astype(int)[:, None],
                     s=(col("s").astype(int) - 1)[:, None], x=x[:, None], xhat_s=xhat_s[:, None], r=r[:, None],
                     u=col("u")[:, None], f=col("f")[:, None], phi=col("phi")[:, None], chi=col("chi")[:, None],
                     xhat_first=np.zeros((T, 0, sc.n)), switches=[switches],
                     bound=str((summary.get("certificate") or {}).get("bound") or summary.get("bound") or "theorem"))


def recertify(sc, trace, summary: dict) -> dict:
    """The certificate of a finished run from what its trace says now (x at every tick and switch, the bounds)."""
    res = result_from_trace(sc, trace, summary)
    names = trace.column_names
    sound = None
    if "chi_sound" in names and "phi_sound" in names:
        sound = np.column_stack([np.array(trace.column(n).to_pylist(), dtype=float)
                                 for n in ("chi_sound", "phi_sound")])
    before = summary.get("certificate") or {}
    method = (before.get("realised") or {}).get("method") or "as recorded in the trace"
    cert = audit(res, sound, method)
    for key in ("faulted", "steps_assumed"):
        if key in before:
            cert[key] = before[key]
    return cert
