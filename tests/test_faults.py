"""Faults on real clusters: scripted and requested pause, resume, kill, restart, delay and heal, in
lock-step and realtime, and what the cluster does about them (issue 4)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cluster_helpers import (
    ROOT,
    cluster,
    long_small,
    pid_alive,
    run_up,
    short_paper,
    start_up,
    stop,
    summary,
    trace_arrays,
    wait_for_run_file,
    wait_for_tick,
)
from conftest import SMALL
from tasknet.bus.records import read_records
from tasknet.deploy.cli.remote import format_status
from tasknet.model.simulate import simulate
from tasknet.model.system import load_scenario
from waiting import until

pytestmark = pytest.mark.cluster
PAPER_FAULTS = ROOT / "scenarios" / "faults" / "paper-faults.toml"


def tasknet(*args: str, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=60)


def xhat_by_tick(out, sensor: int) -> dict[int, np.ndarray]:
    rows = read_records(out / "records" / f"sensor-{sensor}").to_pylist()
    return {r["t"]: np.array(r["xhat"]) for r in rows}


def applied(s: dict) -> dict[tuple[str, str], int]:
    return {(e["action"], e["target"]): e["t"] for e in s["events"] if e.get("action")}


# ---------------------------------------------------------------- the paper scenario, scripted faults

@pytest.fixture(scope="module")
def paper_1300(tmp_path_factory) -> Path:
    """The paper scenario with its last stage 200 ticks long (900/200/200): its faults all come by tick 1200."""
    return short_paper(tmp_path_factory.mktemp("paper-1300"), (900, 200, 200))


@pytest.fixture(scope="module")
def paper_faults(tmp_path_factory, paper_1300):
    """One run of the paper scenario with scripted faults (pause/resume sensor 9, kill sensor 12 at tick 300
    and restart it at 600, delay and heal sensor 20), and `tasknet status` while sensor 12 is dead."""
    out = tmp_path_factory.mktemp("paper-faults") / "run"
    proc = start_up(paper_1300, out, "--no-rerun", "--faults", str(PAPER_FAULTS), figures=True)
    try:
        wait_for_run_file(out)
        wait_for_tick(out, 350, timeout=300)   # sensor 12 died at 300 and restarts at 600
        status = tasknet("status", str(out), "--json")
        text = tasknet("status", str(out))
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            stop(proc)
    return out, (proc.returncode, stdout, stderr), status, text


def test_scripted_faults_on_the_paper_scenario_leave_the_run_complete(paper_faults, paper_1300):
    out, (code, stdout, stderr), _, _ = paper_faults
    assert code == 0, stderr
    assert "lost during the run: sensor/12" in stdout and "restarted: sensor/12" in stdout
    s = summary(out)
    assert s["complete"] and s["lost"] == ["sensor/12"] and s["restarted"] == ["sensor/12"]
    assert s["exit_codes"]["sensor/12"] == 0                  # the restarted incarnation ended normally
    assert [(w["t"], w["cause"]) for w in s["switches"]] == [(899, "timeout"), (1099, "timeout"), (1299, "timeout")]
    got = trace_arrays(out)
    est = np.linalg.norm(got["xhat_s"] - got["x"], axis=-1)
    clean = simulate(load_scenario(paper_1300), runs=1).estimation_error[:, 0]
    assert np.all(est[100:] <= np.maximum(10 * clean[100:], 0.05))
    # each scripted fault was applied once the center reached its tick (the launcher watches the ticks)
    when = applied(s)
    script = {("pause", "sensor/9"): 150, ("resume", "sensor/9"): 210, ("kill", "sensor/12"): 300,
              ("restart", "sensor/12"): 600, ("delay", "sensor/20"): 1000, ("heal", "sensor/20"): 1200}
    assert set(when) == set(script)
    assert all(script[k] <= when[k] <= script[k] + 10 for k in script), when
    assert (out / "figures" / "faults.png").stat().st_size > 10_000
    # the bound sound for the network the run had (a pause, a kill, a restart, a lossy delay) holds on every tick
    cert = s["certificate"]
    assert cert["faulted"] and cert["realised"]["method"] == "exact"
    assert cert["realised"]["chi_violations"] == cert["realised"]["phi_violations"] == 0
    assert cert["chi_violations"] == 0 and cert["unsafe_switches"] == 0   # (eq. (6) is huge; every switch timed out)
    # the dead sensor's neighbours left it out at once instead of waiting for the deadline
    for j in (6, 11, 24):
        m = s["messages"][f"sensor-{j}"]
        assert m["left_out_dead"] > 250 and m["missed"] == 0   # (late: the rejoiner's catching-up iterates)


def test_status_reads_live_degrees_and_the_network_from_the_nodes(paper_faults, paper):
    out, _, status, text = paper_faults
    assert status.returncode == 0, status.stderr
    st = json.loads(status.stdout)
    nodes = st["nodes"]
    assert st["running"] and 350 <= st["tick"] < 600 and st["time_mode"] == "lockstep" and st["s"] == 1
    assert nodes["sensor/12"]["state"] == "dead" and sum(n["state"] == "alive" for n in nodes.values()) == 31
    full = paper.adjacency.sum(axis=1)
    for j in (6, 11, 24):   # sensor 12's neighbours sum one iterate fewer now
        assert nodes[f"sensor/{j}"]["degree"] == full[j - 1] - 1 and nodes[f"sensor/{j}"]["tick"] >= 340
    assert nodes["sensor/1"]["degree"] == full[0]
    m = st["membership"]
    assert len(m["live"]) == 29 and 12 not in m["live"] and not m["connected"] and m["detectable"]
    assert st["faults_pending"][0] == "restart sensor/12 at tick 600"
    # the text form of that same answer (the CLI's own call comes a second later: the run may be past 600)
    shown = format_status(st)
    assert "29 sensors live, NOT connected, collectively detectable" in shown and "sensor/12  dead" in shown
    assert text.returncode == 0 and text.stdout.startswith(f"run {st['run_id']} ") and ": running, tick " in text.stdout

def test_membership_changes_are_reported_with_connectivity_and_detectability(paper_faults):
    out = paper_faults[0]
    events = summary(out)["events"]
    membership = [e for e in events if e["node"] == "launcher" and e["text"].startswith("membership:")]
    texts = [e["text"] for e in membership]
    assert texts[0].startswith("membership: 30/30 sensors live, graph connected, collectively detectable")
    # sensor 9's scripted pause and resume are an exact outage (I32): it idles, tokens kept, and its neighbours
    # leave it out by the schedule from step 150 -- no liveliness change to report
    assert not any("sensor/9 gone" in t for t in texts)
    # sensor 12 is a cut vertex of the paper's graph: the survivors are split, and the report says so
    gone12 = next(e for e in membership if "sensor/12 gone" in e["text"])
    # (reported after the 0.3 s settle: up to ~40 ticks at this cluster's speed)
    assert 300 <= gone12["t"] <= 345 and "graph split in 2 parts" in gone12["text"] and gone12["level"] == "WARN"
    assert any("sensor/12 back" in t and "30/30" in t for t in texts)
    # the reactions are events too, on the tick timeline, from the nodes that reacted
    assert any(e["node"] == "sensor/9" and e["text"].startswith("paused as scripted: stopped after step 149")
               for e in events)
    assert any(e["node"] == "sensor/9" and e["text"].startswith("rejoined (resumed, as scripted) at tick 210")
               for e in events)
    assert any(e["node"] == "sensor/20" and "outgoing messages delayed 20 ms" in e["text"] for e in events)


def test_a_restarted_sensor_rejoins_within_50_ticks(paper_faults, paper):
    out = paper_faults[0]
    rejoin = next(e for e in summary(out)["events"] if e["node"] == "sensor/12" and "rejoined (restarted)" in e["text"])
    tau = rejoin["t"]
    # a fresh interpreter needs 1-3 s to start (30-100 ticks of lock-step); from its first tick on it is close
    assert 600 <= tau <= 800
    seeds = json.loads(rejoin["text"].split("estimate seeded from sensors ")[1])
    assert seeds and set(seeds) <= {6, 11, 24}          # its neighbours' iterates of that tick
    mine = xhat_by_tick(out, 12)
    # a killed process loses at most its last unflushed batch (100 rows or 1 s)
    assert 200 <= max(t for t in mine if t < tau) < 310 and min(t for t in mine if t >= 310) == tau
    neighbours = {j: xhat_by_tick(out, j) for j in (6, 11, 24)}
    worst = [max(np.linalg.norm(mine[t] - nb[t]) for nb in neighbours.values()) for t in range(tau, tau + 50)]
    assert max(worst) < 1e-2
    assert all(t in mine for t in range(tau, 1300))    # and it stays in the run to the end


def test_neighbours_record_their_effective_degree(paper_faults, paper):
    out = paper_faults[0]
    rows = read_records(out / "records" / "sensor-24").to_pylist()
    degree = {r["t"]: r["degree"] for r in rows}
    full = int(paper.adjacency[23].sum())
    assert degree[200] == full and degree[500] == full - 1 and degree[1250] == full
    assert {r["rounds"] for r in rows if r["t"] > 0} == {1}


# ---------------------------------------------------------------- by hand, lock-step

def _node(out, name: str) -> dict:
    """`tasknet status --json`'s entry of one node."""
    return json.loads(tasknet("status", str(out), "--json").stdout)["nodes"][name]


def test_a_running_sensor_restarted_keeps_the_rows_its_old_process_had_not_written(tmp_path):
    """A restart of a sensor that runs ends its old process as a stop does (SIGTERM: it writes out its rows, then
    the fresh one rejoins): the audit finds every step it computed in its records and assumes none.  Found by
    chaos, small seed 1: SIGKILL lost up to a batch of rows, the audit assumed them as the last one recorded (a
    cut healed meanwhile) and the sound bound it rebuilt was violated 50 times (3.1x)."""
    faults = tmp_path / "f.toml"
    faults.write_text('[[faults]]\ntick = 250\naction = "restart"\nnode = "sensor/2"\n')
    out = tmp_path / "run"
    done = run_up(long_small(tmp_path, 300), out, "--no-rerun", "--faults", str(faults))
    assert done.returncode == 0, done.stderr
    s = summary(out)
    assert s["restarted"] == ["sensor/2"] and s["certificate"]["steps_assumed"] == 0
    ticks = sorted(int(t) for t in read_records(out / "records" / "sensor-2").column("t").to_pylist())
    assert set(range(1, 251)) <= set(ticks), sorted(set(range(1, 251)) - set(ticks))[:10]   # (the old process's)


def test_pause_for_two_seconds_then_resume_in_lockstep(tmp_path):
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path), out, "--no-rerun")
    try:
        wait_for_run_file(out)
        wait_for_tick(out, 100)
        paused = tasknet("pause", "sensor/3", "--run", str(out))
        assert paused.returncode == 0 and paused.stdout.startswith("paused sensor/3 (pid "), paused.stderr
        assert until(lambda: _node(out, "sensor/3")["state"] == "paused", 10, every=0.1)
        assert _node(out, "sensor/2")["state"] == "alive"
        time.sleep(1.7)   # (the pause lasts about 2 s)
        tick_paused = json.loads(tasknet("status", str(out), "--json").stdout)["tick"]
        resumed = tasknet("resume", "sensor/3", "--run", str(out))
        assert resumed.returncode == 0 and resumed.stdout.startswith("resumed sensor/3"), resumed.stderr
        refused = tasknet("restart", "center", "--run", str(out))
        assert refused.returncode == 2 and refused.stderr == (
            "tasknet: error: node: restart is for sensors only (the plant and the center hold the run's state), got "
            "'center'\n")
        delayed = tasknet("delay", "sensor/5", "5", "--jitter", "2", "--run", str(out))
        assert delayed.returncode == 0 and "delaying sensor/5's outgoing messages by 5 ms" in delayed.stdout
        assert until(lambda: _node(out, "sensor/5").get("delay_ms") == 5.0, 10, every=0.1)
        assert _node(out, "sensor/3")["state"] == "alive"
        assert tasknet("heal", "sensor/5", "--run", str(out)).returncode == 0
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            stop(proc)
    assert proc.returncode == 0, stderr
    s = summary(out)
    assert s["complete"] and s["lost"] == [] and s["ticks"] == 1585
    # lock-step: the cluster waited for sensor 3 until its lease ran out, then went on without it
    assert tick_paused > 100
    # it rejoins once (twice at most): an iterate its neighbours sent before Zenoh routed to it again does not
    # hold it up, as a later one from the same neighbour says it is not coming, so it catches up and is admitted
    assert 1 <= s["messages"]["sensor-3"]["rejoins"] <= 2
    assert any(e["node"] in ("sensor/2", "sensor/4") and "neighbour sensor 3 is back" in e["text"] for e in s["events"])
    rejoined = [e for e in s["events"] if e["node"] == "sensor/3" and e["text"].startswith("rejoined")][-1]
    mine, nb = xhat_by_tick(out, 3), xhat_by_tick(out, 2)
    assert max(np.linalg.norm(mine[t] - nb[t]) for t in range(rejoined["t"] + 50, 1585)) < 1e-2
    assert {("pause", "sensor/3"), ("resume", "sensor/3"), ("delay", "sensor/5"), ("heal", "sensor/5")} == \
        set(applied(s))


# ---------------------------------------------------------------- loss in lock-step

LOSSY = """
[[faults]]
tick = 10
action = "delay"
node = "sensor/2"     # s(t) of stage 0
ms = 0
loss = 0.2
[[faults]]
tick = 10
action = "delay"
node = "sensor/3"
ms = 0
loss = 0.2
[[faults]]
tick = 10
action = "delay"
node = "plant"
ms = 0
loss = 0.1
[[faults]]
tick = 10
action = "delay"
node = "center"
ms = 0
loss = 0.1
"""


def test_lockstep_loss_goes_on_at_once_and_loses_the_same_messages_each_run(tmp_path):
    faults = tmp_path / "lossy.toml"
    faults.write_text(LOSSY)
    outs = [tmp_path / f"run{k}" for k in (0, 1)]
    for out in outs:
        done = run_up(SMALL, out, "--no-rerun", "--faults", str(faults))
        assert done.returncode == 0, done.stderr
    s = summary(outs[0])
    assert s["complete"] and s["ticks"] == 139
    m = s["messages"]
    # every loss came as a null message: no wait ran into the watchdog, nothing was late
    assert all(m[f"sensor-{i}"]["missed"] == 0 and m[f"sensor-{i}"]["late"] == 0 for i in range(1, 7))
    assert m["sensor-2"]["impaired_lost"] > 0 and m["sensor-3"]["impaired_lost"] > 0
    assert all(m[f"sensor-{i}"]["lost"] > 0 for i in (1, 4))       # iterates of 2 and 3, their ys and ticks
    assert all(m[f"sensor-{i}"]["missing_inputs"] > 0 for i in range(1, 7))   # lost y(t) or tick(t)
    assert m["plant"]["held_inputs"] == m["plant"]["lost"] > 0       # a lost u(t) is held
    assert m["center"]["failovers"] > 0 and m["center"]["open_loop"] == 0    # s(t)'s lost estimates: backup's
    assert any(e["node"] == "center" and e["text"].startswith("sensor 2 lost, read sensor 5") for e in s["events"])
    est = np.linalg.norm(trace_arrays(outs[0])["xhat_s"] - trace_arrays(outs[0])["x"], axis=-1)
    assert est[-1] < 1e-3
    # the lost messages are chosen by identity and seed, not by timing: sensor 4 summed the same iterates
    # in both runs once the loss was on (when the delay reached each node differs by a tick or two)
    got = [{r["t"]: r["received"] for r in read_records(out / "records" / "sensor-4").to_pylist()} for out in outs]
    assert [got[0][t] for t in range(40, 139)] == [got[1][t] for t in range(40, 139)]
    assert any(len(got[0][t]) == 2 and got[0][t][0] < 3 for t in range(40, 139))   # a lost round (3 nbrs)


# ---------------------------------------------------------------- realtime

@pytest.mark.wallclock
def test_realtime_pause_and_delay_are_carried_through(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text("""
[[faults]]
tick = 20
action = "pause"
node = "sensor/3"
[[faults]]
tick = 60
action = "resume"
node = "sensor/3"
[[faults]]
tick = 70
action = "delay"
node = "sensor/6"
ms = 150
[[faults]]
tick = 110
action = "heal"
node = "sensor/6"
""")
    out = tmp_path / "run"
    done = cluster(SMALL, out, realtime=True, period_ms=50, faults=faults).start().wait(300)
    assert done.exit_code == 0, done.stderr
    s = done.summary
    assert s["complete"] and s["time_mode"] == "realtime" and s["period_ms"] == 50
    assert s["ticks"] == 139 and 16 <= s["ticks_per_s"] <= 21       # the wall clock sets the pace: 20 ticks/s
    # the paused sensor's neighbours carried on: a row for every tick of the pause (2 s at 50 ms)
    for j in (2, 4):
        rows = xhat_by_tick(out, j)
        assert all(t in rows for t in range(20, 61))
        assert s["messages"][f"sensor-{j}"]["left_out_dead"] > 0
    assert s["messages"]["sensor-3"]["rejoins"] == 1
    # delayed by 3 periods, sensor 6's iterates came after every deadline: late, counted, dropped
    for j in (1, 5):
        m = s["messages"][f"sensor-{j}"]
        assert m["late"] >= 2 * 35 and m["missed"] >= 2 * 35     # L = 2 rounds for each of ~40 ticks
    # s(t) = sensor 2 is a neighbour of the paused sensor: its estimate still came in time (one tick may
    # miss the center's deadline when the rest of the suite loads the machine: seen once in ~10 runs)
    assert s["messages"]["center"]["open_loop"] <= 1
    est = np.linalg.norm(trace_arrays(out)["xhat_s"] - trace_arrays(out)["x"], axis=-1)
    assert est[-1] < 1e-3


# ---------------------------------------------------------------- Ctrl-C with faults active

def test_ctrl_c_with_faults_active_leaves_no_process(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text('[[faults]]\ntick = 30\naction = "pause"\nnode = "sensor/2"\n'
                      '[[faults]]\ntick = 30\naction = "delay"\nnode = "sensor/4"\nms = 20\n')
    out = tmp_path / "run"
    with cluster(long_small(tmp_path), out, faults=faults) as net:
        pids = net.pids()
        net.until(100)
        st = net.status()
        assert st["nodes"]["sensor/2"]["state"] == "paused" and st["nodes"]["sensor/4"]["delay_ms"] == 20.0
        done = net.stop()   # (Ctrl-C)
    assert done.exit_code == 130 and "interrupted by SIGINT" in done.stderr and "Traceback" not in done.stderr
    assert not [name for name, pid in pids.items() if pid_alive(pid)]
    s = done.summary
    assert s["complete"] is False and s["ticks"] >= 100
    assert {("pause", "sensor/2"), ("delay", "sensor/4")} == set(applied(s))
