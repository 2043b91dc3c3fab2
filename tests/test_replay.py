"""`tasknet replay RUN` (deploy/results/replay_run.py): a cluster run again in the engine from what its records say each
sensor summed and used, equal to rounding whatever the faults and the time mode, and different when it is not
the run's own noise."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from cluster_helpers import ROOT, cluster, long_small, run_up
from conftest import SMALL
from tasknet.deploy.results.replay_run import replay_run
from tasknet.model.system import load_scenario


def _replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", "replay", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def _report(run) -> dict:
    done = _replay(str(run), "--json")
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout)


@pytest.mark.cluster
def test_a_lockstep_run_paused_by_wall_time_lossy_killed_and_restarted_replays_to_rounding(tmp_path):
    """A pause of 2 s by the wall clock, a lossy sensor, a kill and a restart with its rejoin: which rounds lacked
    which iterate depended on timing; the records say, and the engine under them is the run."""
    out = tmp_path / "run"
    with cluster(long_small(tmp_path, 1200), out) as net:
        net.until(100)
        net.sensor(3).pause()
        net.go()   # (a pause by the wall clock, the run going on meanwhile: not one at a hold)
        time.sleep(2)   # (the fault itself)
        net.sensor(3).resume()
        net.sensor(2).delay(0, loss=0.3)
        net.until(net.tick() + 100)
        net.sensor(2).heal()
        net.sensor(5).kill()
        net.until(net.tick() + 50)
        net.sensor(5).restart()
        done = net.wait(300)
    assert done.exit_code == 0 and done.outcome == "complete", done.stderr
    assert done.summary["messages"]["sensor-3"]["rejoins"] >= 1 and done.summary["restarted"] == ["sensor/5"]
    report = _report(out)
    assert report["held"] and report["largest"] <= 1e-9, report
    assert report["ticks"] == done.summary["ticks"]
    assert report["compared"]["xhat"] > 6 * 1000   # every sensor's estimate, where it was running

    # not the run's noise: the replay tells them apart
    wrong, _ = replay_run(load_scenario(out / "scenario.toml"), out, 0, done.summary["seed"] + 1)
    assert not wrong.held() and wrong.largest > 1e-3


@pytest.mark.wallclock
@pytest.mark.cluster
def test_an_overloaded_realtime_run_replays_to_rounding(tmp_path):
    """2 ms a tick: most messages late, ticks open loop or predicted from a late estimate, u held, sensors
    skipping to the present -- all of it in the records."""
    out = tmp_path / "run"
    done = run_up(SMALL, out, "--no-rerun", "--realtime", "--period", "2")
    s = json.loads((out / "summary.json").read_text())
    assert s["time_mode"] == "realtime" and not s["keep_up"]["kept_up"], done.stdout
    assert s["messages"]["center"]["open_loop"] > 0 and s["messages"]["plant"]["held_inputs"] > 0
    report = _report(out)
    assert report["held"] and report["largest"] <= 1e-9, report
    text = _replay(str(out)).stdout
    assert "replay: equal to 1e-09" in text and "xhat_i (every sensor)" in text


@pytest.mark.cluster
def test_replay_refuses_what_it_cannot_replay_in_one_line(tmp_path):
    engine = tmp_path / "engine"
    assert subprocess.run([sys.executable, "-m", "tasknet.deploy", "simulate", str(SMALL), "--out", str(engine),
                           "--no-figures"], capture_output=True, cwd=ROOT, timeout=120).returncode == 0
    done = _replay(str(engine))
    assert done.returncode == 2 and "has no records to replay" in done.stderr and len(done.stderr.splitlines()) == 1
    done = _replay(str(tmp_path / "nope"))
    assert done.returncode == 2 and "no such run folder" in done.stderr
    done = _replay(str(engine), "--tolerance", "-1")
    assert done.returncode == 2 and "--tolerance: must be a number >= 0" in done.stderr
    done = _replay(str(engine), "--run", str(tmp_path / "other"))
    assert done.returncode == 2 and "named twice" in done.stderr
