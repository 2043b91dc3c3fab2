"""A sensor that dies is left out by its neighbours (liveliness), and the run goes on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cluster_helpers import (
    cluster,
    pid_alive,
    short_paper,
    start_up,
    summary,
    trace_arrays,
    wait_for_run_file,
    wait_for_tick,
)

pytestmark = pytest.mark.cluster


# Killing a sensor that is not s(t) at tick 300: tests/test_faults.py (the scripted paper run).


def test_killing_s_fails_over_within_a_tick(tmp_path, paper):
    import pyarrow.parquet as pq

    out = tmp_path / "run"
    with cluster(short_paper(tmp_path), out) as net:     # stages of 500, 100 and 100 ticks
        net.until(300)
        assert net.sensor(1).kill().startswith("killed sensor/1 (pid ")   # s(t) of stage 0
        result = net.wait(600)
    assert result.exit_code == 0 and result.outcome == "complete", result.stderr
    s = result.summary
    assert s["complete"] and s["lost"] == ["sensor/1"]
    assert s["messages"]["center"]["failovers"] == 1
    assert s["messages"]["center"]["open_loop"] == 0          # the backup's estimate was already there
    trace = pq.read_table(out / "trace.parquet")
    sensor = np.array(trace.column("s").to_pylist())
    stage = np.array(trace.column("eta").to_pylist())
    switched = int(np.argmax((sensor != 1) & (stage == 0)))
    assert 300 <= switched and np.all(sensor[switched:500] == 15)  # the next sensor on the schedule
    assert np.all(sensor[500:600] == 15) and np.all(sensor[600:] == 30)
    assert [(w["t"], w["cause"]) for w in s["switches"]] == [(499, "timeout"), (599, "timeout"), (699, "timeout")]
    got = trace_arrays(out)
    est = np.linalg.norm(got["xhat_s"] - got["x"], axis=-1)
    assert est[switched - 1: switched + 2].max() < 0.05           # no jump: sensor 15 had converged too
    assert est[-1] < 0.05
    assert "sensor 1 is gone; reading sensor 15" in (out / "logs" / "center.log").read_text()


@pytest.mark.wallclock
@pytest.mark.parametrize("victim", ["plant", "center"])
def test_losing_the_plant_or_the_center_ends_the_run_cleanly(tmp_path, victim):

    from conftest import SMALL

    long = tmp_path / "long.toml"
    long.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [3000, 3000]")
                    .replace("radius = 0.5 }", "radius = 0.001 }"))
    out = tmp_path / "run"
    proc = start_up(long, out, "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 150)
    killed_at = time.monotonic()
    os.kill(info["pids"][victim], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=60)
    assert time.monotonic() - killed_at < 5.0
    assert proc.returncode == 1
    assert f"tasknet: error: {victim} exited with code -9" in stderr and "Traceback" not in stderr
    s = summary(out)
    assert s["complete"] is False and s["ticks"] >= 150           # records up to the kill are kept
    assert not [n for n, pid in info["pids"].items() if pid_alive(pid)]


def test_kill_names_unknown_nodes_and_runs_in_one_line(tmp_path):
    def kill(*args):
        return subprocess.run([sys.executable, "-m", "tasknet.deploy", "kill", *args], capture_output=True, text=True,
                              cwd=tmp_path, timeout=60)

    done = kill("sensor/3")
    assert done.returncode == 2
    assert done.stderr == "tasknet: error: no running cluster under runs/ (start one with `tasknet up`)\n"
    done = kill("sensor/3", "--run", "nope")
    assert done.returncode == 2 and "no run 'nope'" in done.stderr
    run = tmp_path / "r"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"run_id": "x", "launcher_pid": os.getpid(),
                                              "pids": {"plant": 1, "sensor/1": 2}}))
    done = kill("sensor/9", "--run", str(run))
    assert done.returncode == 2
    assert done.stderr.strip() == "tasknet: error: unknown node 'sensor/9': use plant, center or sensor/1..sensor/1"


def test_a_live_s_cut_off_in_a_part_that_cannot_estimate_the_state_is_left(tmp_path):
    """I22: sensor 5 measures x3 only, and x1 (eigenvalue 1) is not detectable from it; killing sensors 4 and 6
    leaves it alone.  The center reads sensor 2 instead (the next on the schedule, in the part {1, 2, 3})."""
    from cluster_helpers import long_small, run_up

    scenario = long_small(tmp_path, ticks=400)
    scenario.write_text(scenario.read_text().replace("schedule = [2, 5]", "schedule = [5, 2]"))
    faults = tmp_path / "f.toml"
    faults.write_text("".join(f'[[faults]]\ntick = 150\naction = "kill"\nnode = "sensor/{i}"\n' for i in (4, 6)))
    out = tmp_path / "run"
    done = run_up(scenario, out, "--no-rerun", "--faults", str(faults))
    assert done.returncode == 0, done.stderr
    s = summary(out)
    assert s["outcome"] == "complete" and sorted(s["lost"]) == ["sensor/4", "sensor/6"]
    texts = [(e["t"], e["text"]) for e in s["events"]]
    left = [t for t, text in texts if "sensor 5's part of the live graph is not collectively detectable; "
                                      "reading sensor 2" in text]
    assert len(left) == 1 and 150 <= left[0] < 170, texts
    import pyarrow.parquet as pq

    sensor = np.array(pq.read_table(out / "trace.parquet").column("s").to_pylist())
    assert np.all(sensor[:150] == 5) and np.all(sensor[left[0] + 1: 400] == 2)
    got = trace_arrays(out)
    assert np.linalg.norm(got["xhat_s"][-1] - got["x"][-1]) < 0.05
