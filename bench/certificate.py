"""`make bench --only certificate`: what the certificate costs (issue 32).

    online   the center's sound bound (model/realised.WindowedBound) per tick at N = 30, 100 and 300, on a run
             whose s(t) loses a link at tick 100 (every tick after it goes through the realised map): the mean
             over the ticks of a window, and the anchors' betas apart
    audit    the offline audit of a 2100-tick paper run: the exact realised bound of every tick under that cut,
             and a fault-free run's (the nominal shortcut)
    cluster  the paper scenario with sensor 30's links cut at tick 1100 (scenarios/faults/cut-s30.toml), with
             --bound tight (reports, cones, the online bound) and --bound nominal, alternated: ticks/s, CPU
             per tick, the reports sent and the final estimation error
The cost fault-free against the code before is bench/ab.sh's (no messages are added there: see
docs/performance.md).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasknet import native  # noqa: E402

native.install()   # measured as the roles run it: the compiled hot path, while fresh

from tasknet.model.graph import neighbours  # noqa: E402
from tasknet.model.realised import (  # noqa: E402
    ANCHOR_TICKS,
    MIN_LAG,
    CenterTick,
    ErrorModel,
    Realised,
    Step,
    WindowedBound,
    exact_bounds,
    timeout_decisions,
)
from tasknet.model.system import load_scenario  # noqa: E402


def cut_run(sc, ticks: int, at: int) -> Realised:
    """s(0)'s link to its first neighbour cut from tick `at` on (both ends), every stage timing out."""
    s = int(sc.schedule[0])
    j = int(neighbours(sc.adjacency)[s][0])
    nbrs = [tuple(int(v) for v in row) for row in neighbours(sc.adjacency)]
    steps = {}
    for k in range(at, ticks):
        steps[(k, s)] = Step(summed=tuple(tuple(v for v in nbrs[s] if v != j) for _ in range(max(sc.L, 1))))
        steps[(k, j)] = Step(summed=tuple(tuple(v for v in nbrs[j] if v != s) for _ in range(max(sc.L, 1))))
    center = [CenterTick(eta, t_eta, (s_, k), np.zeros(sc.p), np.zeros(sc.p))
              for k, (eta, t_eta, s_) in enumerate(timeout_decisions(sc, ticks))]
    return Realised(steps, center)


def bench_online(sizes: tuple[str, ...] = ("paper", "paper-n100", "paper-n300")) -> dict:
    out = {}
    for name in sizes:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        ticks = 1000
        realised = cut_run(sc, ticks, 100)
        model = ErrorModel(sc)
        online = WindowedBound(model, realised)
        anchor = 3 * ANCHOR_TICKS
        started = time.perf_counter()
        online.beta(anchor)   # (and the anchors before it: each costs the same)
        beta_s = (time.perf_counter() - started) / 3
        online.bound(anchor + MIN_LAG - 1)   # (the ticks before, built once in a run: not a tick's cost)
        # ticks over a whole window: sweeps of MIN_LAG .. MIN_LAG + ANCHOR_TICKS - 1 ticks
        sample = range(anchor + MIN_LAG, anchor + MIN_LAG + ANCHOR_TICKS, 10 if sc.n_sensors <= 100 else 40)
        started = time.perf_counter()
        for t in sample:
            online.bound(t)
        per_tick = (time.perf_counter() - started) / len(sample)
        out[name] = {"sensors": sc.n_sensors, "state_dim": model.D, "per_tick_ms": 1000 * per_tick,
                     "per_tick_with_anchors_ms": 1000 * (per_tick + beta_s / ANCHOR_TICKS),
                     "window_ticks": ANCHOR_TICKS, "min_lag": MIN_LAG, "beta_per_anchor_s": beta_s,
                     "ticks_sampled": f"{len(sample)} ticks over {sample.start}..{sample.stop - 1} (sweeps of "
                                      f"{MIN_LAG}..{MIN_LAG + ANCHOR_TICKS - 1} ticks)"}
    return out


def bench_audit() -> dict:
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    realised = cut_run(sc, 2100, 1100)
    model = ErrorModel(sc)
    started = time.perf_counter()
    exact_bounds(model, realised)
    cut_s = time.perf_counter() - started
    from tasknet.deploy.results.certify import nominal_sound
    from tasknet.model.simulate import simulate

    res = simulate(sc, runs=1, bound="tight")
    started = time.perf_counter()
    nominal_sound(res)
    shortcut_s = time.perf_counter() - started
    return {"ticks": 2100, "exact_under_a_cut_s": cut_s, "fault_free_shortcut_s": shortcut_s}


def _as_expected(bound: str, code: int, cert: dict, outcome: str) -> bool:
    """nominal: unsafe (exit 5) with one unsafe switch, >= 100 ticks of a false bound and the realised one held;
    tight: complete, with no violation and no unsafe switch."""
    real = cert.get("realised") or {}
    held = real.get("chi_violations") == 0 and real.get("phi_violations") == 0
    if bound == "nominal":
        return code == 5 and outcome == "unsafe" and cert["unsafe_switches"] == 1 and cert["chi_violations"] >= 100 \
            and held
    return code == 0 and outcome == "complete" and cert["chi_violations"] == 0 and cert["unsafe_switches"] == 0 \
        and held


def bench_cluster(rounds: int = 2) -> dict:
    cut = ROOT / "scenarios" / "faults" / "cut-s30.toml"
    rows: dict[str, list[dict]] = {"tight": [], "nominal": []}
    for r in range(rounds):
        for bound in (("tight", "nominal") if r % 2 == 0 else ("nominal", "tight")):
            out = Path("/tmp") / f"tasknet-bench-cert-{bound}"
            proc = subprocess.run(["/usr/bin/time", "-f", "CPU %U %S", sys.executable, "-m", "tasknet.deploy", "up",
                                   "paper", "--bound", bound, "--faults", str(cut), "--no-rerun", "--out", str(out)],
                                  capture_output=True, text=True, cwd=ROOT)
            text = proc.stdout + proc.stderr
            m = re.search(r"(\d+) ticks in .*\((\d+) ticks/s steady", text)
            cpu = re.search(r"CPU ([\d.]+) ([\d.]+)", text)
            s = json.loads((out / "summary.json").read_text())
            reports = sum((c or {}).get("reports", 0) for c in s["messages"].values())
            rows[bound].append({"ticks_per_s": int(m.group(2)), "cpu_ms_per_tick": round(
                (float(cpu.group(1)) + float(cpu.group(2))) / int(m.group(1)) * 1000, 1), "outcome": s["outcome"],
                "reports": reports, "estimation_final": s["errors"]["estimation_final"],
                "uncertified_ticks": s["certificate"]["uncertified_ticks"],
                "unsafe_switches": s["certificate"]["unsafe_switches"],
                "realised_chi_violations": (s["certificate"].get("realised") or {}).get("chi_violations"),
                # what tests/test_certificate.py asserts of this case in the engine, here of the cluster
                "as_expected": _as_expected(bound, proc.returncode, s["certificate"], s["outcome"])})
    return {"scenario": "paper, scenarios/faults/cut-s30.toml", "rounds": rows}


def bench_certificate() -> dict:
    return {"online": bench_online(), "audit": bench_audit(), "cluster": bench_cluster()}


if __name__ == "__main__":
    print(json.dumps(bench_certificate(), indent=2))
