"""Faults of the whole system (issue 10): the plant or the center paused past its lease, on real clusters."""

from __future__ import annotations

import time

import pytest
from test_faults import applied, tasknet

from cluster_helpers import (
    assert_matches_engine,
    cluster,
    long_small,
    pid_alive,
    start_up,
    summary,
    trace_arrays,
    wait_for_run_file,
    wait_for_tick,
)
from tasknet.model.system import load_scenario

pytestmark = pytest.mark.cluster


@pytest.mark.parametrize("role, how", [("plant", "pause"), ("plant", "SIGSTOP"), ("center", "SIGSTOP"),
                                       ("sensor/3", "SIGSTOP")])
def test_plant_or_center_frozen_5_s_in_lockstep_only_costs_time(tmp_path, role, how):
    """Frozen 5 s -- paused by the launcher (the API's pause, as `tasknet pause`), or from outside by SIGSTOP and
    SIGCONT, what a GC pause or a stalled VM does (deploy/launch/freezes.py: within the grace) -- its 1 s lease lapses and its session comes back: what it missed,
    if anything, is asked again from its senders, so the run is the engine's to 1e-9 and nobody was left out (a
    frozen sensor too: its neighbours and the center wait its going out, bus/session.Node)."""
    path = long_small(tmp_path, 250)
    out = tmp_path / "run"
    with cluster(path, out) as net:
        net.until(100)
        node = net.node(role)
        if how == "pause":
            node.pause()
            time.sleep(5)   # (the fault itself: a 5 s pause)
            node.resume()
        else:
            node.freeze(5)   # SIGSTOP, 5 s, SIGCONT
        done = net.wait(300)
    assert done.exit_code == 0, done.stderr
    s = done.summary
    assert s["complete"] and s["lost"] == [] and s["outcome"] == "complete"
    if how == "pause":
        assert {("pause", role), ("resume", role)} <= set(applied(s))
    else:   # the launcher saw the process stopped, and continue
        texts = [e["text"] for e in s["events"] if e["node"] == "launcher"]
        assert any(t.startswith(f"{role} frozen: its process is stopped") for t in texts), texts
        assert any(t.startswith(f"{role} continued after") and "frozen" in t for t in texts), texts
    # (whether anything had to be asked again depends on where the pause hit: u(t) sent before the lease
    # lapsed still reaches the plant, and then nothing is missed; the engine's run to 1e-9 below is the proof
    # that nothing was lost, and tests/test_session.py shows the asking itself)
    assert sum(m.get("open_loop", 0) + m.get("left_out_dead", 0) + m.get("held_inputs", 0)
               for m in s["messages"].values()) == 0
    assert_matches_engine(out, load_scenario(path), 0)


def test_a_killed_launcher_leaves_no_process_and_report_merges_its_records(tmp_path):
    """SIGKILL of `tasknet up`: every node, the router and Rerun end with it (PR_SET_PDEATHSIG), keeping
    their records; `tasknet report` on the run directory then writes the summary and the trace."""
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path, 3000), out)
    info = wait_for_run_file(out)
    wait_for_tick(out, 300)
    proc.kill()
    proc.wait(timeout=10)
    pids = list(info["pids"].values())
    deadline = time.monotonic() + 5
    while any(pid_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [name for name, p in info["pids"].items() if pid_alive(p)] == []
    assert not (out / "summary.json").exists()
    done = tasknet("report", str(out))
    assert done.returncode == 0, done.stderr
    assert "has no summary (its launcher died)" in done.stdout and "outcome: failed" in done.stdout
    s = summary(out)
    assert s["outcome"] == "failed" and "launcher died" in s["reason"] and not s["complete"]
    assert 300 <= s["ticks"] < 3080 and (out / "trace.parquet").exists()
    # every node stopped on the launcher's death, cleanly: its counters were written
    assert all(s["messages"][f"sensor-{i}"] is not None for i in range(1, 7))
    assert s["messages"]["plant"] is not None and s["messages"]["center"] is not None
    # nothing recorded was lost: each node's rows run up to where the center stopped
    rows = trace_arrays(out)
    assert len(rows["x"]) == s["ticks"]
