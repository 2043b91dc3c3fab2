"""`tasknet sweep SCENARIO --vary NAME=V1,V2,... --runs R [--cluster K]`: a robustness sweep in the engine.

Each point of the grid (model/sweep.py) is a faults list the engine applies to R Monte Carlo runs at once
(model/engine_faults.py); `--cluster K` runs K of the points again as real lock-step clusters (run 0 of the
seed, through the Python API) and checks each against the engine's run 0 of its point: x, every sensor's
estimate, xhat_s and u to 1e-9 (relative where they grow large), and the switches.  Written:

    sweep.json          the grid, each point's numbers (median and 5-95 % band over its runs) and cluster check
    sweep.parquet       one row per point, the same numbers as flat columns
    sweep-runs.parquet  one row per point and run
    sweep.png           each number against the varied parameter
    points/<k>/         a cluster point's faults file and its run folder
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from tasknet.model.engine_faults import LinkFaults
from tasknet.model.faults import Fault, faults_toml
from tasknet.model.simulate import SimResult, simulate
from tasknet.model.sweep import point_faults, point_summary, run_metrics
from tasknet.model.system import Scenario

TOLERANCE = 1e-9


@dataclass
class SweepOptions:
    varies: list[tuple[str, list]]
    points: list[dict]
    runs: int
    seed: int
    bound: str
    at: int
    peak_from: int
    base_faults: tuple[Fault, ...] = ()
    cluster: int = 0
    sound: int = 0          # runs a point audited with the bound sound for the network each had (I24)
    insecure: bool = False
    progress: Callable[[int, str, float], None] | None = None   # (point, what, fraction of the point done)


def cluster_points(n_points: int, k: int) -> list[int]:
    """Which points run as clusters: k of them spread over the grid, the last (the most faulted) first."""
    return sorted({int(round(v)) for v in np.linspace(n_points - 1, 0, k)}) if k else []


def run_sweep(sc: Scenario, opts: SweepOptions, out: Path) -> dict:
    """Every point in the engine, K of them as clusters too; writes the sweep's files into out."""
    started = time.perf_counter()
    checked = set(cluster_points(len(opts.points), opts.cluster))
    points, rows = [], []
    for k, params in enumerate(opts.points):
        faults = [*opts.base_faults, *point_faults(sc, params, opts.at, opts.seed)]
        engine = LinkFaults(sc, faults) if faults else None
        res = simulate(sc, runs=opts.runs, seed=opts.seed, bound=opts.bound, faults=engine,
                       progress=partial(_tell, opts, k) if opts.progress is not None else None)
        metrics = run_metrics(res, opts.peak_from)
        point = {"index": k, "params": params, "faults": len(faults), "wall_s": res.wall_s,
                 **point_summary(sc, metrics), "sound": sound_audit(sc, opts, engine) if opts.sound else None,
                 "cluster": None}
        if k in checked:
            _tell(opts, k, 0, 0)
            point["cluster"] = check_cluster(sc, opts, faults, res, out / "points" / str(k))
        points.append(point)
        for r in range(opts.runs):
            rows.append({"point": k, **params, "run": r, **{name: _plain(v[r]) for name, v in metrics.items()}})
    result = {"scenario": sc.name, "seed": opts.seed, "runs": opts.runs, "bound": opts.bound, "at": opts.at,
              "peak_from": opts.peak_from, "vary": {name: values for name, values in opts.varies},
              "base_faults": [f"{f.describe()} at tick {f.tick}" for f in opts.base_faults],
              "points": points, "cluster_points": sorted(checked),
              "agrees": all(p["cluster"]["agrees"] for p in points if p["cluster"] is not None),
              "wall_s": time.perf_counter() - started}
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(result, indent=2) + "\n")
    pq.write_table(pa.Table.from_pylist([_flat(p) for p in points]), out / "sweep.parquet")
    pq.write_table(pa.Table.from_pylist(rows), out / "sweep-runs.parquet")
    return result


def sound_audit(sc: Scenario, opts: SweepOptions, engine: LinkFaults | None) -> dict:
    """The first opts.sound runs of a point audited with the bound sound for the network each had (I24): in how
    many it was false (none, if it is sound), and how many of their event switches it would have certified."""
    from tasknet.deploy.results.certify import certify, engine_realised

    false_in, certified, event = 0, 0, 0
    for r in range(opts.sound):
        res = simulate(sc, runs=1, first_run=r, seed=opts.seed, bound=opts.bound, faults=engine)
        cert, cols = certify(res, realised=engine_realised(res, engine) if engine is not None else None)
        false_in += bool((cert.get("realised") or {}).get("chi_violations"))
        for w in res.switches[0]:
            if w.cause != "event":
                continue
            event += 1
            c, radius = sc.ball_centers[w.to_eta], sc.ball_radii[w.to_eta]
            f = min(cols["chi_sound"][w.t] + np.linalg.norm(res.xhat_s[w.t, 0] - c),
                    cols["phi_sound"][w.t] + np.linalg.norm(res.r[w.t, 0] - c))
            certified += bool(f <= radius)
    return {"runs": opts.sound, "runs_false": false_in, "event_switches": event, "certified": certified}


def check_cluster(sc: Scenario, opts: SweepOptions, faults: list[Fault], res: SimResult, where: Path) -> dict:
    """Run 0 of a point as a lock-step cluster (the Python API), against the engine's run 0 of the point."""
    from tasknet.deploy.api import Cluster

    where.mkdir(parents=True, exist_ok=True)
    path = where / "faults.toml"
    path.write_text(faults_toml(faults))
    net = Cluster(sc.source, out=where / "cluster", faults=path if faults else None, bound=opts.bound, run=0,
                  seed=opts.seed, insecure=opts.insecure)
    done = net.start().wait()
    check = {"out": str(where / "cluster"), "outcome": done.outcome, "exit_code": done.exit_code}
    if done.outcome not in ("complete", "unsafe", "unsound"):
        return {**check, "agrees": False, "why": f"the cluster run ended {done.outcome}"}
    diff = engine_difference(done.trace, done.summary, res)
    return {**check, **diff}


def engine_difference(trace: pa.Table, summary: dict, res: SimResult) -> dict:
    """A cluster run's trace against run 0 of an engine result: the largest differences, relative to
    max(1, |value|), and whether the ticks and switches are the same."""
    ticks = min(trace.num_rows, res.ticks)
    ref = {"x": res.x[:ticks, 0], "u": res.u[:ticks, 0], "xhat": res.xhat_first[:ticks],
           "xhat_s": res.xhat_s[:ticks, 0]}
    worst = {}
    for name, want in ref.items():
        got = np.array(trace.column(name).to_pylist()[:ticks], dtype=float)
        worst[name] = float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))
    switches = [(w["t"], w["cause"]) for w in summary["switches"]] == [(w.t, w.cause) for w in res.switches[0]]
    same_ticks = trace.num_rows == res.ticks
    return {"largest": worst, "switches_equal": switches, "ticks_equal": same_ticks,
            "agrees": switches and same_ticks and max(worst.values()) <= TOLERANCE}


def _tell(opts: SweepOptions, k: int, done: int, total: int) -> None:
    """The progress line: which point, and its ticks (total 0: it runs as a cluster)."""
    if opts.progress is not None:
        what = f"tick {done}/{total}" if total else "as a cluster"
        opts.progress(k, f"point {k + 1}/{len(opts.points)} {label(opts.points[k])}: {what}", done / max(total, 1))


def label(params: dict) -> str:
    return ", ".join(f"{n}={v:g}" for n, v in params.items())


def _plain(value):
    return value.item() if hasattr(value, "item") else value


def _flat(point: dict) -> dict:
    row = {"point": point["index"], **point["params"], "faults": point["faults"], "runs": point["runs"]}
    for name in ("est_final", "est_peak", "track_final", "bound_violations"):
        for q, v in point[name].items():
            row[f"{name}_{q}"] = v
    row["runs_bound_violated"] = point["runs_bound_violated"]
    row["unsafe_switches"], row["runs_unsafe"] = point["unsafe_switches"], point["runs_unsafe"]
    for s in point["switches"]:
        for key in ("t_median", "t_p5", "t_p95", "event", "timeout", "none"):
            row[f"switch_{s['to_eta']}_{key}"] = s[key]
    sound = point["sound"] or {}
    for key in ("runs", "runs_false", "event_switches", "certified"):
        row[f"sound_{key}"] = sound.get(key)
    c = point["cluster"]
    row["cluster_agrees"] = None if c is None else c["agrees"]
    return row
