"""Honest outcomes on real clusters: a run whose router, plant or pace is lost ends `failed` or
`overloaded` with the reason, within seconds, records kept and no process left (issue 9)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from cluster_helpers import (
    long_small,
    pid_alive,
    run_up,
    start_up,
    summary,
    wait_for_run_file,
    wait_for_tick,
)
from conftest import SMALL

pytestmark = [pytest.mark.cluster, pytest.mark.wallclock]


def _end_after(proc, act, timeout: float = 30) -> tuple[int, str, float]:
    """Run act(), then the seconds until `tasknet up` exits; (exit code, stderr, seconds)."""
    act()
    acted = time.monotonic()
    _, stderr = proc.communicate(timeout=timeout)
    return proc.returncode, stderr, time.monotonic() - acted


def _no_process_left(info: dict, within_s: float = 5.0) -> None:
    deadline = time.monotonic() + within_s
    while (left := [name for name, pid in info["pids"].items() if pid_alive(pid)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not left


# the router SIGKILLed; the plant frozen behind the launcher's back (not a `tasknet pause`) past a short grace
# (deploy/launch/freezes.py: a freeze within the grace only costs time, tests/test_whole_system.py)
@pytest.mark.parametrize("node, sig, reason, within_s", [("router", signal.SIGKILL, "router died", 5),
                                                         ("plant", signal.SIGSTOP, "plant frozen past the grace", 10)])
def test_losing_the_router_or_the_plant_fails_the_run_within_seconds(tmp_path, node, sig, reason, within_s):
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path), out, "--no-rerun", "--grace", "2")
    info = wait_for_run_file(out)
    wait_for_tick(out, 100)
    code, stderr, took = _end_after(proc, lambda: os.kill(info["pids"][node], sig))
    assert code == 1 and took < within_s, stderr
    assert reason in stderr and "Traceback" not in stderr
    s = summary(out)
    assert s["outcome"] == "failed" and not s["complete"] and reason in s["reason"]
    assert 100 <= s["ticks"] < 1500    # the records up to the loss are kept
    _no_process_left(info)


def test_realtime_overload_keeps_every_node_and_says_it_did_not_keep_up(tmp_path):
    out = tmp_path / "run"
    done = run_up(long_small(tmp_path, ticks=400), out, "--no-rerun", "--realtime", "--period", "2")
    assert done.returncode == 4, done.stderr
    assert "did NOT keep up" in done.stdout and "Traceback" not in done.stderr
    s = summary(out)
    assert s["outcome"] == "overloaded" and s["time_mode"] == "realtime"
    assert set(s["exit_codes"].values()) == {0}        # nobody gave up or was lost on the way
    assert s["lost"] == [] and s["ticks"] > 400
    k = s["keep_up"]
    assert not k["kept_up"] and k["late"] > 0 and k["period_ms"] == 2
    # behind, a sensor skips to the present; it rejoins only if it was off the CPU for AHEAD (16) ticks,
    # 32 ms here, which a loaded CI machine did once (a fresh clone, 2026-12-17): no loop of rejoins
    rejoins = sum(m.get("rejoins", 0) for m in s["messages"].values() if m)
    assert rejoins <= 2 and k["skipped"] > 10 * max(rejoins, 1), (rejoins, k["skipped"])
    # the center predicted open loop, some ticks from an estimate that came late (I23; unit-tested in
    # test_faults_unit); and no sensor sent its final in case it was s(t): the center ignores such
    center = s["messages"]["center"]
    assert center["open_loop"] > 0 and center["reseeded"] <= center["open_loop"]
    # (s(t) and s_next send their finals: at most 2 a tick come after their tick, where all N did before)
    assert center["ignored"] < 2 * s["ticks"], center


def test_a_realtime_run_says_honestly_whether_it_kept_up(tmp_path):
    """What holds at any speed of this machine (its speed goes to `make bench`): complete and exit 0 exactly when
    the counters say it kept up (no open-loop tick, no held u, no skipped tick, under 1 % late), otherwise
    overloaded and exit 4 naming what did not keep up; and every tick ran either way."""
    out = tmp_path / "run"
    done = run_up(SMALL, out, "--no-rerun", "--realtime", "--period", "40")
    s = summary(out)
    keep = s["keep_up"]
    assert keep["period_ms"] == 40 and s["time_mode"] == "realtime"
    behind = keep["open_loop"] or keep["held_inputs"] or keep["skipped"] or keep["late_fraction"] >= 0.01
    assert keep["kept_up"] == (not behind), keep
    if keep["kept_up"]:
        assert done.returncode == 0 and s["outcome"] == "complete", done.stderr + done.stdout
    else:
        assert done.returncode == 4 and s["outcome"] == "overloaded", done.stderr + done.stdout
        assert "did NOT keep up" in done.stdout and "overloaded" in done.stderr
    assert s["ticks"] == s["switches"][-1]["t"] + 1   # (to the last switch: every tick ran)


def test_period_auto_measures_the_lockstep_tick_and_runs_at_its_multiple(tmp_path):
    import re

    from tasknet.deploy.launch.autoperiod import AUTO_FACTOR

    out = tmp_path / "run"
    done = run_up(long_small(tmp_path, ticks=400), out, "--no-rerun", "--realtime", "--period", "auto")
    assert done.returncode in (0, 4), done.stderr + done.stdout
    said = re.search(r"period auto: lock-step took ([\d.]+) ms a tick \(median\); realtime at (\d+) ms", done.stdout)
    assert said, done.stdout
    tick_ms, period = float(said[1]), float(said[2])
    # (the tick is printed to 0.1 ms: 3.3 may be 3.35, whose 1.8x = 6.03 rounds up to 7)
    assert 0 < tick_ms < 200 and period >= AUTO_FACTOR * (tick_ms - 0.05)
    assert period - AUTO_FACTOR * (tick_ms + 0.05) < 1 + 1e-9
    s = summary(out)
    assert s["time_mode"] == "realtime" and s["keep_up"]["period_ms"] == period
    assert s["outcome"] == ("complete" if done.returncode == 0 else "overloaded") and s["ticks"] > 400


def _forked_roles(launcher: int) -> set[int]:
    """The roles the launcher has forked so far: children with its command line (a fork keeps it) once
    the router runs (they come after it; before it, such a child is a subprocess not yet exec'd)."""
    def cmdline(pid: int) -> bytes:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                return f.read()
        except OSError:
            return b""

    try:
        with open(f"/proc/{launcher}/task/{launcher}/children") as f:
            kids = {p: cmdline(p) for p in map(int, f.read().split())}
    except OSError:
        return set()
    if not any(b"tasknet.deploy.launch.router" in c for c in kids.values()):
        return set()
    own = cmdline(launcher)
    return {p for p, c in kids.items() if c == own}


def test_a_node_lost_before_tick_0_fails_the_run_at_once(tmp_path):
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path), out, "--no-rerun")
    # every role held (SIGSTOP) as soon as it is forked, so tick 0 cannot come before the kill: run.json
    # is written once the roles are started, and a small cluster can reach tick 0 within a poll of it
    held: set[int] = set()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        written = (out / "run.json").exists()
        for pid in _forked_roles(proc.pid) - held:
            os.kill(pid, signal.SIGSTOP)
            held.add(pid)
        if written:
            break
        time.sleep(0.001)
    info = wait_for_run_file(out)
    roles = {pid for name, pid in info["pids"].items() if name in ("plant", "center") or name.startswith("sensor/")}
    assert held == roles
    code, stderr, took = _end_after(proc, lambda: os.kill(info["pids"]["sensor/1"], signal.SIGKILL))
    assert code == 1 and took < 10, stderr
    assert "sensor/1 exited before tick 0 (code -9)" in stderr and "Traceback" not in stderr
    center_log = out / "logs" / "center.log"   # (none if the center was held before it opened it)
    assert not center_log.exists() or "tick 0 released" not in center_log.read_text()
    _no_process_left(info)   # the launcher resumes whom it stops (SIGTERM, then SIGCONT)


def test_losing_every_sensor_fails_the_run(tmp_path):
    out = tmp_path / "run"
    proc = start_up(long_small(tmp_path), out, "--no-rerun")
    info = wait_for_run_file(out)
    wait_for_tick(out, 100)
    sensors = [pid for name, pid in info["pids"].items() if name.startswith("sensor/")]
    code, stderr, took = _end_after(proc, lambda: [os.kill(pid, signal.SIGKILL) for pid in sensors])
    # (the center runs open loop to the horizon first: ~250 ticks, 10.5 s once on a loaded machine)
    assert code == 1 and took < 25, stderr
    assert "every sensor is lost" in stderr and "Traceback" not in stderr
    s = summary(out)
    assert s["outcome"] == "failed" and not s["complete"] and "every sensor is lost" in s["reason"]
    assert sorted(s["lost"]) == sorted(f"sensor/{i}" for i in range(1, 7))
    _no_process_left(info)
