"""`tasknet chaos` (issue 10): the schedule is the seed's, and on real clusters every invariant holds."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT, SMALL
from tasknet.model.chaos import SETTLE, WARMUP, chaos_schedule
from tasknet.model.system import load_scenario


def _long_small(tmp_path):
    path = tmp_path / "chaos-small.toml"
    path.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [400, 200]")
                    .replace("radius = 0.5 }", "radius = 0.001 }"))
    return path


def test_the_same_seed_draws_the_same_schedule_and_keeps_its_rules(tmp_path, paper):
    sc = load_scenario(_long_small(tmp_path))
    first = chaos_schedule(sc, 7, 3.0)
    assert first == chaos_schedule(sc, 7, 3.0) and first != chaos_schedule(sc, 8, 3.0)
    assert all(WARMUP <= f.tick < sc.horizon - SETTLE for f in first)
    assert {f.action for f in first} <= {"kill", "pause", "resume", "restart", "delay", "heal"}
    # every role pause is timed (in lock-step no tick passes while the plant or the center is frozen)
    assert all(f.for_s > 0 for f in first if f.action == "pause" and f.node in ("plant", "center"))
    # never more than a third of the sensors down at once
    for seed in range(20):
        down: set[str] = set()
        for f in chaos_schedule(load_scenario(ROOT / "scenarios" / "paper.toml"), seed, 5.0):
            if f.action in ("kill", "pause") and f.node.startswith("sensor/"):
                down.add(f.node)
            elif f.action in ("resume", "restart"):
                down.discard(f.node)
            assert len(down) <= paper.n_sensors // 3
    assert chaos_schedule(sc, 1, 0.0) == ()


@pytest.mark.cluster
@pytest.mark.parametrize("seed", [2, 3])
def test_chaos_on_the_small_scenario_keeps_every_invariant(tmp_path, seed):
    """One fault per 100 ticks: the outcome is the table's, no process is left, every live node's rows are in
    the records and the recording, and s(t)'s error is back within 10x of the fault-free run's (on denser
    schedules one seed in ten still breaks the records one: `make bench` runs 10 seeds, README "Faults of
    the whole system")."""
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "chaos", str(_long_small(tmp_path)), "--seed", str(seed),
                           "--faults-per-100-ticks", "1", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    out = done.stdout
    assert "ok    outcome: complete" in out and "ok    processes: none left" in out, out[-3000:] + done.stderr[-2000:]
    for name in ("records", "recovery"):
        assert f"ok    {name}:" in out, out[-3000:]
    assert done.returncode == 0 and "5/5 invariants held" in out
    schedule = [line for line in out.splitlines() if line.startswith("  tick ")]
    assert len(schedule) >= 4 and "Traceback" not in done.stderr
