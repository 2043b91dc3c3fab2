"""Faults in the engine (`python bench/run.py --only engine_faults`): the paper's 100-run Monte Carlo with 10 %
loss on every link, with sensor 30's links cut, and with every node's own loss (10 % of what the scheduled sensors
send, of y(t) and of u(t)), against the fault-free one (medians, interleaved in one sitting); a 10 x 20 sweep of
the paper scenario over the loss on every link (deploy/results/sweep.py, engine only)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from tasknet.deploy.results.sweep import SweepOptions, run_sweep
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.faults import Fault
from tasknet.model.graph import neighbours
from tasknet.model.simulate import simulate
from tasknet.model.sweep import grid, point_faults
from tasknet.model.system import load_scenario

ROOT = Path(__file__).resolve().parents[1]
GOAL_RATIO = 3.0   # issue 36: 10 % loss on every link within 3x of the fault-free Monte Carlo


def bench_engine_faults(repeats: int = 3) -> dict:
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    lossy = LinkFaults(sc, point_faults(sc, {"loss": 0.1}, 0, sc.seed))
    cut = LinkFaults(sc, [Fault(1100, "cut", "sensor/30", peer=f"sensor/{j + 1}")
                                              for j in neighbours(sc.adjacency)[29]])
    own = LinkFaults(sc, point_faults(sc, {"s_out": 0.1, "y_loss": 0.1, "u_loss": 0.1}, 0, sc.seed))
    simulate(sc, runs=2)   # warm caches and imports
    walls: dict[str, list[float]] = {"fault_free": [], "loss_10pc_every_link": [], "cut_s30": [],
                                     "own_loss_10pc_every_node": []}
    for _ in range(repeats):
        for name, faults in (("fault_free", None), ("loss_10pc_every_link", lossy), ("cut_s30", cut),
                             ("own_loss_10pc_every_node", own)):
            started = time.perf_counter()
            simulate(sc, runs=100, faults=faults)
            walls[name].append(time.perf_counter() - started)
    med = {name: statistics.median(w) for name, w in walls.items()}
    values = [round(0.1 * k, 1) for k in range(10)]
    opts = SweepOptions(varies=[("loss", values)], points=grid([("loss", values)]), runs=20, seed=sc.seed,
                        bound="nominal", at=0, peak_from=int(sc.stage_lengths[0] // 2))
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        sweep = run_sweep(sc, opts, Path(out))
        sweep_s = time.perf_counter() - started
    return {"scenario": "paper", "runs": 100, "ticks": sc.horizon, "links_lossy": len(lossy.losses),
            "wall_s_median": med, "wall_s_all": walls,
            "ratio_loss_to_fault_free": med["loss_10pc_every_link"] / med["fault_free"],
            "ratio_cut_to_fault_free": med["cut_s30"] / med["fault_free"],
            "ratio_own_loss_to_fault_free": med["own_loss_10pc_every_node"] / med["fault_free"],
            "goal_ratio": GOAL_RATIO,
            "sweep_10x20_loss_wall_s": sweep_s, "sweep_points": len(sweep["points"]),
            "sweep_runs_unsafe": [p["runs_unsafe"] for p in sweep["points"]],
            "sweep_est_final_median": [p["est_final"]["median"] for p in sweep["points"]]}
