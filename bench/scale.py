"""Scale (N = 100, 300) and realtime periods: `tasknet up` measured from outside."""

from __future__ import annotations

import tempfile
from pathlib import Path

from bench.cluster import PAPER, ROOT, run_cluster, variant


def bench_scale() -> dict:
    out: dict = {"note": "scenarios/paper-n100.toml and paper-n300.toml with stages 40/40/40 (120 ticks), "
                         "lock-step, no recording; PSS = proportional set size (shared pages split)"}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (100, 300):
            path = Path(tmp) / f"n{n}.toml"
            path.write_text(variant((ROOT / "scenarios" / f"paper-n{n}.toml").read_text(), stages=[40, 40, 40]))
            out[f"N{n}"] = run_cluster(path, "--no-rerun")
    return out


def bench_realtime() -> dict:
    out: dict = {"note": "the paper scenario with stages 200/200/200 (600 ticks), --realtime, no recording; "
                         "error_vs_lockstep: the final estimation error over that of a lock-step run of the same "
                         "scenario and noise (the target: within 2x)"}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper-600.toml"
        path.write_text(variant(PAPER.read_text(), stages=[200, 200, 200]))
        out["lockstep"] = lockstep = run_cluster(path, "--no-rerun")
        reference = (lockstep.get("errors") or {}).get("estimation_final")
        for period in (20, 15, 10, 2):
            row = run_cluster(path, "--no-rerun", "--realtime", "--period", str(period), ok_codes=(0, 4))
            final = (row.get("errors") or {}).get("estimation_final")
            row["error_vs_lockstep"] = final / reference if final is not None and reference else None
            out[f"period_{period}ms"] = row
    return out
