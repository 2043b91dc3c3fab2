"""`tasknet chaos` over many seeds (issue 33): 10 seeds of the small scenario and 10 of the paper's, 5 of the
paper's on 3 emulated hosts, and 10 of the small scenario in realtime at 100 ms with `--bound tight` (I34: freezes
of the plant and the center just before switches drawn too); how many runs kept every invariant, and the faults
survived and applied per kind.

    python bench/run.py --only chaos            (about 15 minutes here)
    python bench/run.py --only chaos_realtime   (about 10 minutes)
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
REALTIME_SEEDS = range(1, 11)   # small-400 in realtime, --bound tight
REALTIME_PERIOD_MS = 100


def _scenarios(tmp: Path) -> dict[str, Path]:
    small = (ROOT / "scenarios" / "small.toml").read_text()
    paper = (ROOT / "scenarios" / "paper.toml").read_text()
    out = {"small": Path(tmp) / "small-600.toml", "paper": Path(tmp) / "paper-1200.toml",
           "realtime": Path(tmp) / "small-400.toml"}
    out["small"].write_text(small.replace("stage_lengths = [60, 80]", "stage_lengths = [400, 200]")
                            .replace("radius = 0.5 }", "radius = 0.001 }"))
    # (a switch at 204 before the last 150 fault-free ticks: a freeze just before it can be drawn)
    out["realtime"].write_text(small.replace("stage_lengths = [60, 80]", "stage_lengths = [200, 200]")
                               .replace("radius = 0.5 }", "radius = 0.001 }"))
    out["paper"].write_text(paper.replace("stage_lengths = [900, 200, 1000]", "stage_lengths = [500, 300, 400]"))
    return out


def one(scenario: Path, seed: int, out: Path, hosts: int | None = None, rate: float = RATE,
        period_ms: float | None = None) -> dict:
    """One chaos run: its invariants, faults by kind, wall time (realtime with --bound tight if period_ms)."""
    started = time.perf_counter()
    argv = [sys.executable, "-m", "tasknet.deploy", "chaos", str(scenario), "--seed", str(seed),
            "--faults-per-100-ticks", str(rate), "--out", str(out), "--json", "--no-figures"]
    argv += ["--hosts", str(hosts)] if hosts else []
    argv += ["--realtime", "--period", str(period_ms), "--bound", "tight"] if period_ms else []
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
    """The lock-step seeds: 10 of the small scenario, 10 of the paper's (5 on 3 emulated hosts)."""
    return _bench((("small", SMALL_SEEDS), ("paper", PAPER_SEEDS)), rate,
                  f"{rate:g} faults per 100 ticks; small: stages 400/200 (605 ticks), paper: 500/300/400 (1200), "
                  f"paper seeds {sorted(PAPER_HOSTS)} on 3 emulated hosts; a run's faults count as survived when "
                  "every invariant held")


def bench_chaos_realtime(rate: float = RATE) -> dict:
    """10 seeds of the small scenario in realtime at 100 ms with --bound tight (I34)."""
    return _bench((("realtime", REALTIME_SEEDS),), rate,
                  f"{rate:g} faults per 100 ticks; small with stages 200/200 (405 ticks) at {REALTIME_PERIOD_MS} ms, "
                  "--bound tight, freezes of the plant and the center just before switches drawn too; a run's faults "
                  "count as survived when every invariant held (the certificate's: no tick certified on a bound "
                  "below the truth)")


def _bench(groups, rate: float, note: str) -> dict:
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        paths = _scenarios(Path(tmp))
        for name, seeds in groups:
            for seed in seeds:
                hosts = 3 if name == "paper" and seed in PAPER_HOSTS else None
                period = REALTIME_PERIOD_MS if name == "realtime" else None
                runs[f"{name}/{seed}"] = one(paths[name], seed, Path(tmp) / f"{name}{seed}", hosts, rate, period)
                print(f"bench chaos: {name} seed {seed}{f' --hosts {hosts}' if hosts else ''}: "
                      f"{runs[f'{name}/{seed}']['held']}/{runs[f'{name}/{seed}']['invariants']} held",
                      file=sys.stderr, flush=True)
    kinds: dict[str, dict[str, int]] = {}
    for r in runs.values():
        for kind, count in r["drawn"].items():
            k = kinds.setdefault(kind, {"applied": 0, "survived": 0})
            k["applied"] += count
            k["survived"] += count if r["exit"] == 0 else 0
    return {"note": note, "runs_ok": sum(r["exit"] == 0 for r in runs.values()), "runs": len(runs),
            "faults_survived": sum(k["survived"] for k in kinds.values()),
            "faults_applied": sum(k["applied"] for k in kinds.values()), "by_kind": kinds, "per_run": runs}
