"""A lock-step hold (bus/hold.py): the run held at tick T until go, from the command line and in its parts.

The Python API's holds, with faults applied at them and the run equal to the engine, are in tests/test_api.py."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from cluster_helpers import ROOT, long_small, start_up, stop, summary
from tasknet.bus import codec
from tasknet.bus.hold import Hold
from tasknet.bus.keys import Keys
from tasknet.bus.runtime import scenario_codec
from tasknet.model.system import load_scenario
from waiting import until


def tasknet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=60)


# ---------------------------------------------------------------- the node's side, as a function

def test_a_hold_is_due_at_its_tick_and_after_it_and_gone_at_go():
    hold = Hold(30)
    assert hold.on and not hold.due(29) and hold.due(30) and hold.due(31)   # (a late hold holds where it can)
    hold.held = True
    hold.set(30)   # told again: nothing changes
    assert hold.held
    hold.set(80)   # moved on while held: tick 30 is no longer due
    assert not hold.due(30) and hold.due(80) and not hold.held
    hold.go()
    assert not hold.on and not hold.due(10 ** 6)


def test_realtime_is_never_held():
    hold = Hold(30, lockstep=False)
    assert not hold.on
    hold.set(40)
    assert not hold.on and not hold.due(40)


def test_a_hold_message_names_a_tick_of_the_run_or_is_dropped(small):
    check = scenario_codec(Keys("r"), small)
    key = Keys("r").ctl("plant")
    assert check.decode(key, codec.ctl_msg("hold", tick=40)).body["tick"] == 40
    assert check.decode(key, codec.ctl_msg("go")).body["tick"] == -1
    for bad in (codec.ctl_msg("hold"), codec.ctl_msg("hold", tick=small.horizon + 1),
                codec.pack("ctl", action="hold", ms=0.0, jitter_ms=0.0, loss=0.0, peer="", tick=4.5)):
        with pytest.raises(codec.BadMessage, match="ctl tick must be a tick of the run"):
            check.decode(key, bad)
    with pytest.raises(codec.BadMessage, match="ctl back needs a peer"):
        check.decode(key, codec.ctl_msg("back", tick=4))


# ---------------------------------------------------------------- the command line

def _hold(out) -> dict:
    return json.loads(tasknet("status", str(out), "--json").stdout).get("hold") or {}


@pytest.mark.cluster
def test_up_holds_at_its_tick_until_go_and_a_hold_moves_it_on(tmp_path):
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path, 200), out, "--no-rerun", "--hold-at", "30")
    try:
        assert until(lambda: (out / "run.json").exists() and _hold(out).get("held_at") == 30, 120, every=0.2)
        st = json.loads(tasknet("status", str(out), "--json").stdout)
        assert st["tick"] == 29 and st["nodes"]["plant"]["phase"] == "held"   # (the center did tick 29, no more)
        assert "HELD at tick 30" in tasknet("status", str(out)).stdout
        slow = tasknet("slow", "sensor/2", "4", "--run", str(out))   # (a kind's command with its own argument)
        assert slow.returncode == 0 and slow.stdout.startswith(
            "slow sensor/2 by 4 ticks from step 30 (the run's fault plan amended: sensor/2 told) at tick 30"), slow
        bad = tasknet("slow", "center", "4", "--run", str(out))
        assert bad.returncode == 2 and bad.stderr.startswith("tasknet: error: node: slow is for sensors only"), bad
        back = tasknet("hold", "20", "--run", str(out))
        assert back.returncode == 2 and back.stderr == (
            "tasknet: error: hold: the run is held at tick 30; a hold moves it on to a later tick, got 20\n")
        on = tasknet("hold", "90", "--run", str(out))
        assert on.returncode == 0 and on.stdout.startswith("holding the run at tick 90 (going on from tick 30)")
        assert until(lambda: _hold(out).get("held_at") == 90, 60, every=0.2)
        went = tasknet("go", "--run", str(out))
        assert went.returncode == 0 and went.stdout.startswith("going on from tick 90"), went.stderr
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            stop(proc)
    assert proc.returncode == 0, stderr
    s = summary(out)
    assert s["complete"] and s["ticks"] == 285
    held = [(e["t"], e["text"].split(":")[0]) for e in s["events"] if e["node"] == "plant"]
    assert (30, "held at tick 30") in held and (90, "held at tick 90") in held
    plan = json.loads((out / "plan.json").read_text())   # (amended: a sensor restarted later reads it so)
    assert plan["slow_clocks"] == "2:4:30:"
    assert tasknet("go", "--run", str(out)).returncode == 2   # (the run is over)


@pytest.mark.parametrize("args, words", [
    (("--hold-at", "5", "--realtime"), "--hold-at: lock-step only (in realtime the wall clock paces the run)"),
    (("--hold-at", "285"), "--hold-at: must be a tick of the run (0..284), got 285"),
    (("--hold-at", "-1"), "--hold-at: must be a tick of the run (0..284), got -1"),
])
def test_a_hold_up_cannot_keep_is_refused_in_one_line(tmp_path, args, words):
    done = tasknet("up", str(long_small(tmp_path, 200)), "--out", str(tmp_path / "run"), *args)
    assert done.returncode == 2 and done.stderr == f"tasknet: error: {words}\n"
    assert not (tmp_path / "run").exists()


def test_the_scenario_of_these_tests_runs_285_ticks(tmp_path):
    assert load_scenario(long_small(tmp_path, 200)).horizon == 285


def test_a_rejoiners_left_out_neighbours_say_until_when(small):
    """`tasknet node ... --rejoin-at T --left-out I,J@T`: I down by a live fault (until it is told I is back), J
    restarted at the same hold (no seed of its, waited for from T); anything else one line."""
    import argparse

    from tasknet.deploy.launch.node import _left_out

    class Bad(Exception):
        pass

    def read(text: str, rejoin_at: int | None = 40):
        return _left_out(argparse.Namespace(rejoin_at=rejoin_at, rejoin=True, left_out=text), small, Bad)

    assert read("2,4@40") == {2: None, 4: 40} and read("") == {} and read("", None) == {}
    for text, words in {"x": "sensor ids (each maybe @ the tick", "2@y": "sensor ids", "9": "sensors are 1..6",
                        "2@0": "ticks 1..", "3": "--left-out is for --rejoin-at only"}.items():
        with pytest.raises(Bad, match=re.escape(words)):
            read(text, None if text == "3" else 40)
