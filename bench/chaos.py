"""`tasknet chaos` over many seeds (issue 33): 10 seeds of the small scenario and 10 of the paper's, 5 of the
paper's on 3 emulated hosts; how many runs kept every invariant, and the faults survived and applied per kind.

    python bench/run.py --only chaos          (about 15 minutes here)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.cluster import ROOT

RATE = 2.0   # faults per 100 ticks
SMALL_SEEDS = range(1, 11)
PAPER_SEEDS = range(1, 11)
PAPER_HOSTS = {1, 3, 5, 7, 9}   # these paper seeds run on 3 emulated hosts (host partitions drawn too)


def _scenarios(tmp: Path) -> dict[str, Path]:
    small = (ROOT / "scenarios" / "small.toml").read_text()
    paper = (ROOT / "scenarios" / "paper.toml").read_text()
    out = {"small": Path(tmp) / "small-600.toml", "paper": Path(tmp) / "paper-1200.toml"}
    out["small"].write_text(small.replace("stage_lengths = [60, 80]", "stage_lengths = [400, 200]")
                            .replace("radius = 0.5 }", "radius = 0.001 }"))
    out["paper"].write_text(paper.replace("stage_lengths = [900, 200, 1000]", "stage_lengths = [500, 300, 400]"))
    return out


def one(scenario: Path, seed: int, out: Path, hosts: int | None = None, rate: float = RATE) -> dict:
    """One chaos run: its invariants, faults by kind, wall time."""
    started = time.perf_counter()
    argv = [sys.executable, "-m", "tasknet.deploy", "chaos", str(scenario), "--seed", str(seed),
            "--faults-per-100-ticks", str(rate), "--out", str(out), "--json"]
    argv += ["--hosts", str(hosts)] if hosts else []
    done = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    try:
        report = json.loads(done.stdout)
    except ValueError:
        return {"exit": done.returncode, "wall_s": round(time.perf_counter() - started, 1), "held": 0,
                "invariants": 0, "failed": ["no report: " + done.stderr.strip().splitlines()[-1][:200]
                                            if done.stderr.strip() else "no report"], "drawn": {}}
    failed = [f"{c['name']}: {c['detail']}" for c in report["invariants"] if not c["ok"]]
    return {"exit": done.returncode, "wall_s": round(time.perf_counter() - started, 1), "hosts": hosts or 0,
            "held": report["held"], "invariants": len(report["invariants"]), "failed": failed,
            "drawn": report["drawn"]}


def bench_chaos(rate: float = RATE) -> dict:
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        paths = _scenarios(Path(tmp))
        for name, seeds in (("small", SMALL_SEEDS), ("paper", PAPER_SEEDS)):
            for seed in seeds:
                hosts = 3 if name == "paper" and seed in PAPER_HOSTS else None
                runs[f"{name}/{seed}"] = one(paths[name], seed, Path(tmp) / f"{name}{seed}", hosts, rate)
                print(f"bench chaos: {name} seed {seed}{f' --hosts {hosts}' if hosts else ''}: "
                      f"{runs[f'{name}/{seed}']['held']}/{runs[f'{name}/{seed}']['invariants']} held",
                      file=sys.stderr, flush=True)
    kinds: dict[str, dict[str, int]] = {}
    for r in runs.values():
        for kind, count in r["drawn"].items():
            k = kinds.setdefault(kind, {"applied": 0, "survived": 0})
            k["applied"] += count
            k["survived"] += count if r["exit"] == 0 else 0
    return {"note": f"{rate:g} faults per 100 ticks; small: stages 400/200 (605 ticks), paper: 500/300/400 (1200), "
                    f"paper seeds {sorted(PAPER_HOSTS)} on 3 emulated hosts; a run's faults count as survived when "
                    "every invariant held",
            "runs_ok": sum(r["exit"] == 0 for r in runs.values()), "runs": len(runs),
            "faults_survived": sum(k["survived"] for k in kinds.values()),
            "faults_applied": sum(k["applied"] for k in kinds.values()), "by_kind": kinds, "per_run": runs}
