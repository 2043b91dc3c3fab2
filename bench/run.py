"""`make bench`: measure tasknet on this machine and write bench.json.

Sections (each can be run alone with --only NAME):
  inprocess  the 100-run Monte Carlo of the paper scenario in the vectorised
             engine (median of 5, figures excluded) against a plain per-sensor
             Python loop over one run (what a MATLAB-style script does).
  tight      the tight bound (model/tight.py): the paper's 100-run Monte Carlo with
             bound = tight, and one history's cost (what the center pays once per run)
  faults     the control plane and the reactions on a live cluster (bench/faults.py)
  floor      the bare tick (../shared/tools/tick_skeleton.py) beside `tasknet up` on the same scenarios
             (paper L = 1 with and without the recording, L = 5, N = 100): ratios to the best skeleton
  scale      N = 100 and N = 300 (scenarios/paper-n*.toml, short stages): tick 0, ticks/s, PSS, threads
  realtime   --period 20, 15, 10 and 2 ms on the paper scenario: late fraction, open loop, keep-up verdict
  security   logins + access control (router, router --tls) and mutual TLS (graph) against --insecure
  hosts      the cluster over 1 and 3 emulated hosts (namespaces, a router each) against one router
  validate   `tasknet check` and `tasknet bounds` at N = 30, 300 and 1000
  hotpath    each role's Python per tick with the bus replayed (bench/hotpath.py): CPU us per tick
  pieces     the pieces of a sensor's tick alone, warm and on emptied caches (bench/pieces.py)
  chaos      `tasknet chaos` on 10 seeds of the small scenario and 10 of the paper's: runs whose invariants all
             held, faults survived
  chaos_realtime  10 seeds of the small scenario in realtime at 100 ms with --bound tight (freezes of the plant and
             the center just before switches drawn too)
  certificate  the sound bound online per tick at N = 30, 100, 300, the offline audit's time, and the paper with
             s(t)'s links cut under --bound tight and nominal (bench/certificate.py)
  engine_faults  the paper's 100 runs with 10 % loss on every link, with s(t)'s links cut and with every node's
             own loss, against fault-free, and a 10 x 20 sweep over the loss (bench/engine_faults.py)
  cluster    `tasknet up` of the paper scenario (L = 1 and 5, router and peer,
             N = 10, 30, 60): steady ticks/s, time to tick 0, CPU per tick, RSS
             per sensor; a Zenoh round trip and the (L + 3)-hop latency floor.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasknet import native  # noqa: E402

native.install()   # measured as the roles run it: the compiled hot path, while fresh

import numpy as np  # noqa: E402

from tasknet.model.simulate import simulate, simulate_per_sensor  # noqa: E402
from tasknet.model.system import load_scenario  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.toml"


def bench_inprocess(repeats: int = 5) -> dict:
    sc = load_scenario(PAPER)
    simulate(sc, runs=2)  # warm caches and imports
    walls = []
    for _ in range(repeats):
        started = time.perf_counter()
        res = simulate(sc, runs=100)
        walls.append(time.perf_counter() - started)
    loop_walls = []
    for _ in range(3):
        started = time.perf_counter()
        simulate_per_sensor(sc, run=0)
        loop_walls.append(time.perf_counter() - started)
    mc = statistics.median(walls)
    loop = statistics.median(loop_walls)
    return {
        "scenario": "paper", "sensors": sc.n_sensors, "ticks": res.ticks, "runs": 100, "L": sc.L,
        "monte_carlo_wall_s_median": mc, "monte_carlo_wall_s_all": walls, "goal_s": 2.0,
        "per_run_vectorised_s": mc / 100,
        "per_sensor_loop_one_run_s_median": loop,
        "speedup_per_run": loop / (mc / 100),
        "vectorised_sensor_ticks_per_s": 100 * res.ticks * sc.n_sensors / mc,
    }


def bench_cluster() -> dict:
    from bench.cluster import bench_cluster as run

    return run()


def bench_tight() -> dict:
    from tasknet.model.tight import TightBound, bounds_along, timeout_history

    sc = load_scenario(PAPER)
    started = time.perf_counter()
    tb = TightBound(sc)
    bounds_along(tb, timeout_history(sc), np.arange(sc.horizon))
    one_history = time.perf_counter() - started
    started = time.perf_counter()
    res = simulate(sc, runs=100, bound="tight")
    mc = time.perf_counter() - started
    histories = {tuple((w.t, w.cause) for w in sw) for sw in res.switches}
    return {"scenario": "paper", "runs": 100, "monte_carlo_tight_wall_s": mc,
            "distinct_switch_histories": len(histories), "switches": sorted(histories)[0],
            "one_history_wall_s": one_history, "per_tick_ms": 1000 * one_history / sc.horizon}


def bench_floor() -> dict:
    from bench.floor import bench_floor as run

    return run()


def bench_scale() -> dict:
    from bench.scale import bench_scale as run

    return run()


def bench_realtime() -> dict:
    from bench.scale import bench_realtime as run

    return run()


def bench_security() -> dict:
    from bench.floor import bench_security as run

    return run()


def bench_hosts() -> dict:
    from bench.hosts import bench_hosts as run

    return run()


def bench_validate() -> dict:
    from bench.validate import bench_validate as run

    return run()


def bench_chaos_realtime() -> dict:
    from bench.chaos import bench_chaos_realtime as run

    return run()


def bench_chaos() -> dict:
    from bench.chaos import bench_chaos as run

    return run()


def bench_hotpath(repeats: int = 3) -> dict:
    """bench/hotpath.py in a child (it fakes the Zenoh session): each role's CPU per tick, best of `repeats`."""
    import subprocess


    best: dict[str, dict[str, float]] = {"compiled": {}, "interpreted": {}}
    for _ in range(repeats):
        for mode, pure in (("compiled", "0"), ("interpreted", "1")):   # alternating: the VM drifts
            done = subprocess.run([sys.executable, str(ROOT / "bench" / "hotpath.py"), "--ticks", "3000"],
                                  capture_output=True, text=True, timeout=600, cwd=ROOT,
                                  env={**os.environ, "TASKNET_PURE": pure})
            for line in done.stdout.splitlines():
                row = json.loads(line)
                best[mode][row["role"]] = min(best[mode].get(row["role"], float("inf")), row["us_per_tick"])
    return {"note": "one role's main loop against a replayed bus (bench/hotpath.py), 3000 ticks of the paper "
                    f"scenario, CPU microseconds per tick, best of {repeats}; compiled: the hot path as built by "
                    "tasknet/native.py, interpreted: TASKNET_PURE=1", "hot_path": native.status(),
            "us_per_tick": best["compiled"], "us_per_tick_interpreted": best["interpreted"],
            "ratio_compiled_to_interpreted": {r: round(best["compiled"][r] / best["interpreted"][r], 3)
                                              for r in best["compiled"] if r in best["interpreted"]}}


def bench_pieces() -> dict:
    """bench/pieces.py in a child (compiled, as the cluster runs it): microseconds per piece, warm and cold."""
    import subprocess

    done = subprocess.run([sys.executable, str(ROOT / "bench" / "pieces.py")], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, check=True)
    return {"note": "each piece of a sensor's tick alone, a loop of calls (warm) and after a sweep of sweep_kb "
                    "before each call (cold: the cluster's caches); the general decoder and local_update beside "
                    "the fixed layouts (bus/wire.py) and gathered_update the sensor uses",
            **json.loads(done.stdout.splitlines()[-1])}


def bench_faults() -> dict:
    from bench.faults import bench_faults as run

    return run()


def bench_certificate() -> dict:
    from bench.certificate import bench_certificate as run

    return run()


def bench_engine_faults() -> dict:
    from bench.engine_faults import bench_engine_faults as run

    return run()


SECTIONS = {"certificate": bench_certificate, "engine_faults": bench_engine_faults, "inprocess": bench_inprocess,
            "cluster": bench_cluster, "tight": bench_tight, "faults": bench_faults, "floor": bench_floor,
            "scale": bench_scale, "realtime": bench_realtime, "chaos": bench_chaos,
            "chaos_realtime": bench_chaos_realtime, "security": bench_security, "hosts": bench_hosts,
            "validate": bench_validate, "hotpath": bench_hotpath, "pieces": bench_pieces}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench.json")
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append")
    args = parser.parse_args()
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.exists() else {}

    data["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                       "date": time.strftime("%Y-%m-%d %H:%M:%S"), "hot_path": native.status()}
    for name in args.only or sorted(SECTIONS):
        print(f"bench: {name} ...", flush=True)
        data[name] = SECTIONS[name]()
        print(json.dumps(data[name], indent=2), flush=True)
    out.write_text(json.dumps(data, indent=2) + "\n")
    print(f"bench: wrote {out}")


if __name__ == "__main__":
    main()
