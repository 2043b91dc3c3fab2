"""`tasknet chaos` over many seeds: how many runs kept every invariant, how many faults they survived."""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.cluster import ROOT

SEEDS = range(1, 11)
RATE = 2.0   # faults per 100 ticks


def bench_chaos(seeds=SEEDS, rate: float = RATE) -> dict:
    small = (ROOT / "scenarios" / "small.toml").read_text()
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "small-600.toml"
        path.write_text(small.replace("stage_lengths = [60, 80]", "stage_lengths = [400, 200]")
                        .replace("radius = 0.5 }", "radius = 0.001 }"))
        for seed in seeds:
            started = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "chaos", str(path), "--seed", str(seed),
                                   "--faults-per-100-ticks", str(rate), "--out", str(Path(tmp) / f"run{seed}")],
                                  capture_output=True, text=True, cwd=ROOT, timeout=900)
            held = re.search(r"(\d+)/(\d+) invariants held, (\d+) faults applied", done.stdout)
            failed = [line.strip() for line in done.stdout.splitlines() if line.strip().startswith("FAIL")]
            runs[str(seed)] = {"exit": done.returncode, "wall_s": round(time.perf_counter() - started, 1),
                               "invariants_held": int(held[1]) if held else 0,
                               "invariants": int(held[2]) if held else 4,
                               "faults": int(held[3]) if held else 0, "failed": failed}
    survived = sum(r["faults"] for r in runs.values() if r["exit"] == 0)
    applied = sum(r["faults"] for r in runs.values())
    return {"note": f"small scenario, stages 400/200 (605 ticks), {rate:g} faults per 100 ticks, seeds "
                    f"{seeds[0]}..{seeds[-1]}; a run's faults count as survived when every invariant held",
            "runs_ok": sum(r["exit"] == 0 for r in runs.values()), "runs": len(runs),
            "faults_survived": survived, "faults_applied": applied, "per_seed": runs}
