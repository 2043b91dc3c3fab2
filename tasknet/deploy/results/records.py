"""Records of a run: summary.json and trace.parquet, the same schema for every engine."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from tasknet.model.bounds import assumption_report, stage_reach
from tasknet.model.graph import is_connected, spectrum
from tasknet.model.simulate import SimResult
from tasknet.model.system import Scenario

BOUND_KEYS = ("kind", "lambda_max_P", "lambda_min_P", "lambda_max_Pstar", "lambda_min_Pstar", "lambda_c", "kappa",
              "rho", "tau", "gamma0", "gamma", "d0", "varpi", "L0", "L0_ceil", "chi_0", "chi_inf", "R_Tu", "lam",
              "beta", "phi_inf", "phi_inf_printed")


def json_safe(value: Any) -> Any:
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def graph_summary(sc: Scenario) -> dict:
    lambda2, lambda_max = spectrum(sc.laplacian)
    return {"nodes": sc.n_sensors, "edges": len(sc.edges), "lambda2": lambda2, "lambda_max": lambda_max,
            "alpha": sc.alpha, "connected": is_connected(sc.adjacency)}


def bounds_summary(res_bounds: Any) -> dict:
    d = res_bounds.as_dict()
    return {k: d[k] for k in BOUND_KEYS}


def last_active(values: np.ndarray) -> np.ndarray:
    """Each run's value at its own last recorded tick (runs complete at different ticks)."""
    finite = np.isfinite(values)
    last = values.shape[0] - 1 - np.argmax(finite[::-1], axis=0)
    return values[last, np.arange(values.shape[1])]


def switch_statistics(res: SimResult) -> list[dict]:
    out = []
    for k in range(res.scenario.n_stages):
        ticks = [runs[k].t for runs in res.switches if len(runs) > k]
        causes = [runs[k].cause for runs in res.switches if len(runs) > k]
        if ticks:
            out.append({"to_eta": k + 1, "min": int(np.min(ticks)), "median": float(np.median(ticks)),
                        "max": int(np.max(ticks)), "runs": len(ticks), "event": causes.count("event"),
                        "timeout": causes.count("timeout")})
    return out


def min_f_per_stage(res: SimResult) -> list[float | None]:
    """min over ticks and runs of f(t) while in stage k, to set against R_{k+1}."""
    return [float(np.nanmin(res.f[res.eta == k])) if (res.eta == k).any() else None
            for k in range(res.scenario.n_stages)]


def summary(res: SimResult, engine: str, extra: dict | None = None) -> dict:
    sc = res.scenario
    est, track = res.estimation_error, res.tracking_error
    out = {
        "scenario": sc.name, "scenario_file": sc.source, "engine": engine, "runs": res.runs,
        "first_run": res.first_run, "seed": res.seed, "ticks": res.ticks, "wall_s": res.wall_s,
        "graph": graph_summary(sc), "assumptions": assumption_report(sc, res.bounds),
        "bounds": {**bounds_summary(res.bounds), "kind": res.bound},
        "switches": [s.as_dict() for s in res.switches[0]],
        "switch_ticks": switch_statistics(res),
        "errors": {"estimation_final": float(np.mean(last_active(est))),
                   "tracking_final": float(np.mean(last_active(track))),
                   "estimation_max_after_100": float(np.nanmax(est[100:])) if res.ticks > 100 else None},
        "event_possible": {"chi_inf": res.bounds.chi_inf, "phi_inf": res.bounds.phi_inf,
                           "task_radii": sc.ball_radii[1:].tolist(), "stages": stage_reach(sc, res.bounds),
                           "min_f_per_stage": min_f_per_stage(res)},
    }
    if extra:
        out.update(extra)
    return json_safe(out)


def _percentile(values: np.ndarray, q: float) -> np.ndarray:
    out = np.full(values.shape[0], np.nan)
    ok = np.isfinite(values).any(axis=1)
    out[ok] = np.nanpercentile(values[ok], q, axis=1)
    return out


def _vectors(arr: np.ndarray) -> pa.Array:
    return pa.array(arr.tolist(), type=pa.list_(pa.float64()))


def trace_table(res: SimResult, extra_columns: dict[str, np.ndarray] | None = None) -> pa.Table:
    """One row per tick: run-averaged errors and the first run's signals (issue 2's column list)."""
    sc = res.scenario
    est, track = res.estimation_error, res.tracking_error
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # ticks a failed run never reached: all NaN
        est_mean, track_mean = np.nanmean(est, axis=1), np.nanmean(track, axis=1)
    eta0 = res.eta[:, 0]
    target = sc.ball_centers[np.clip(eta0 + 1, 1, sc.n_stages)]
    g = res.phi[:, 0] + np.linalg.norm(res.r[:, 0] - target, axis=-1)
    columns = {
        "t": pa.array(np.arange(res.ticks)),
        "eta": pa.array(eta0), "s": pa.array(np.where(res.s[:, 0] >= 0, res.s[:, 0] + 1, -1)),
        "n_active": pa.array(np.isfinite(est).sum(axis=1)),
        "est_err_mean": pa.array(est_mean), "est_err_p5": pa.array(_percentile(est, 5)),
        "est_err_p95": pa.array(_percentile(est, 95)),
        "track_err_mean": pa.array(track_mean), "track_err_p5": pa.array(_percentile(track, 5)),
        "track_err_p95": pa.array(_percentile(track, 95)),
        "f": pa.array(res.f[:, 0]), "chi": pa.array(res.chi[:, 0]), "phi": pa.array(res.phi[:, 0]), "g": pa.array(g),
        "target_radius": pa.array(sc.ball_radii[np.clip(eta0 + 1, 1, sc.n_stages)]),
        "x": _vectors(res.x[:, 0]), "xhat_s": _vectors(res.xhat_s[:, 0]), "r": _vectors(res.r[:, 0]),
        "u": _vectors(res.u[:, 0]),
        "xhat": pa.array(res.xhat_first.tolist(), type=pa.list_(pa.list_(pa.float64()))),
    }
    for name, values in (extra_columns or {}).items():
        columns[name] = pa.array(values)
    return pa.table(columns)


def write_run(res: SimResult, out: Path, engine: str, extra: dict | None = None,
              extra_columns: dict[str, np.ndarray] | None = None) -> dict:
    """Write summary.json, trace.parquet and the scenario file into `out`; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    src = Path(res.scenario.source)
    if src.is_file() and src.resolve() != (out / "scenario.toml").resolve():
        shutil.copyfile(src, out / "scenario.toml")
    pq.write_table(trace_table(res, extra_columns), out / "trace.parquet")
    data = summary(res, engine, extra)
    (out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    return data


RUN_FILES = ("summary.json", "trace.parquet", "scenario.toml")


def missing_run_file(run_dir: Path) -> str | None:
    """The first file a finished run directory lacks (None: it has them all)."""
    return next((name for name in RUN_FILES if not (run_dir / name).is_file()), None)


def read_run(run_dir: Path) -> tuple[dict, pa.Table]:
    return json.loads((run_dir / "summary.json").read_text()), pq.read_table(run_dir / "trace.parquet")
