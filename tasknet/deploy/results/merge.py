"""Merge the per-process records of a cluster run into the in-process engine's result type.

The merged run goes through the same `deploy.results.records` writers as `tasknet
simulate`, so summary.json and trace.parquet have one schema for both engines.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa

from tasknet.bus.record_rows import RowLimits
from tasknet.bus.records import read_records, read_rows
from tasknet.deploy.results.files import FileError
from tasknet.deploy.results.run_folder import read_counters
from tasknet.model.bounds import theorem_bounds
from tasknet.model.simulate import SimResult, Switch
from tasknet.model.switching import CAUSES, NO_SWITCH
from tasknet.model.system import Scenario


def _matrix(table: pa.Table, column: str) -> np.ndarray:
    return np.array(table.column(column).to_pylist(), dtype=float)


def process_dirs(records: Path) -> dict[str, Path]:
    return {p.name: p for p in sorted(Path(records).iterdir()) if p.is_dir()}


def counters(records: Path) -> dict[str, dict]:
    out = {}
    for name, path in process_dirs(records).items():
        if name == "launcher":
            continue
        try:
            out[name] = read_counters(path / "counters.json")
        except FileError as exc:   # (a disk or a person broke it: as if the node had died, said once)
            print(f"tasknet: warning: {exc}; counted as a node that died", file=sys.stderr)
            out[name] = None
    return out


def merge_cluster(sc: Scenario, records: Path, first_run: int, seed: int) -> tuple[SimResult, dict]:
    """Rebuild a one-run SimResult from center, plant and sensor records; extra per-tick columns aside."""
    limits = RowLimits.of(sc)   # (every row checked before anything is allocated from it: bus/record_rows.py)
    center = read_records(records / "center", limits)
    plant = read_records(records / "plant", limits)
    if center is None or plant is None:
        raise FileNotFoundError("the center or the plant wrote no records")
    t_center = np.array(center.column("t").to_pylist())
    ticks = int(t_center.max()) + 1 if len(t_center) else 0
    n, N = sc.n, sc.n_sensors

    def by_tick(table: pa.Table, column: str, width: int) -> np.ndarray:
        out = np.full((ticks, width), np.nan)
        t = np.array(table.column("t").to_pylist())
        keep = t < ticks
        out[t[keep]] = _matrix(table, column)[keep].reshape(-1, width)
        return out

    x = by_tick(plant, "x", n)
    u = by_tick(center, "u", sc.p)
    xhat_s = by_tick(center, "xhat_s", n)
    r = by_tick(center, "r", n)
    scalar = {name: by_tick(center, name, 1)[:, 0] for name in ("f", "chi", "phi", "eta", "s", "cause")}
    xhat_all = np.full((ticks, N, n), np.nan)
    received = np.zeros(ticks, dtype=int)
    missing = np.zeros(ticks, dtype=int)
    for i in range(N):
        table = read_records(records / f"sensor-{i + 1}", limits)
        if table is None:
            continue
        t = np.array(table.column("t").to_pylist())
        keep = t < ticks
        xhat_all[t[keep], i] = _matrix(table, "xhat")[keep]
        got = [sum(v) for v in table.column("received").to_pylist()]
        np.add.at(received, t[keep], np.array(got, dtype=int)[keep])
        np.add.at(missing, t[keep], np.array(table.column("missing").to_pylist(), dtype=int)[keep])
    switches = [Switch(t=int(t), to_eta=int(scalar["eta"][t]) + 1, cause=CAUSES[int(scalar["cause"][t])],
                       f=float(scalar["f"][t]))
                for t in range(ticks) if int(scalar["cause"][t]) != NO_SWITCH]
    res = SimResult(
        scenario=sc, bounds=theorem_bounds(sc), first_run=first_run, seed=seed, ticks=ticks,
        eta=scalar["eta"].astype(int)[:, None], s=(scalar["s"].astype(int) - 1)[:, None],
        x=x[:, None], xhat_s=xhat_s[:, None], r=r[:, None], u=u[:, None], f=scalar["f"][:, None],
        phi=scalar["phi"][:, None], chi=scalar["chi"][:, None], xhat_first=xhat_all, switches=[switches],
    )
    walls = np.array(center.column("wall").to_pylist()) if "wall" in center.column_names else None
    extra_columns = {"consensus_received": received, "consensus_missing": missing}
    return res, {"columns": extra_columns, "walls": walls}


def read_events(records: Path) -> list[dict]:
    """Every process's fault and reaction events (records/<process>/events), in tick then wall-clock order."""
    rows: list[dict] = []
    for path in process_dirs(records).values():
        if (path / "events").is_dir():
            rows += read_rows(path / "events")
    return sorted(rows, key=lambda e: (e["t"], e["wall"]))


def steady_ticks_per_s(walls: np.ndarray | None) -> float | None:
    """Ticks per second over the middle 80 % of the run (start-up and wind-down left out)."""
    if walls is None or len(walls) < 20:
        return None
    lo, hi = int(len(walls) * 0.1), int(len(walls) * 0.9)
    span = walls[hi] - walls[lo]
    return float((hi - lo) / span) if span > 0 else None
