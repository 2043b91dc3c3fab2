"""The launcher's failure rules and the realtime keep-up verdict, as pure functions (deploy/launch/verdict.py,
deploy/launch/keepup.py); the same rules on real clusters are in tests/test_outcomes.py."""

from __future__ import annotations

from dataclasses import replace

from tasknet.deploy.launch.keepup import keep_up
from tasknet.deploy.launch.verdict import Watch, failure, plant_still, stall_limit

RUNNING = Watch(router_exit=None, gone_for={}, running={"plant", "center", "sensor/1"}, paused=set(), started=True,
                complete=False, plant_tick=50, plant_still_s=0.1, live_sensors=6, sensors_gone_s=0.0,
                deadline_s=10.0, period_s=None, grace_s=15.0)
GRACE = RUNNING.grace_s


def test_a_healthy_run_goes_on():
    assert failure(RUNNING) is None


def test_the_router_dying_fails_the_run_even_before_tick_0():
    reason = failure(replace(RUNNING, router_exit=-9, started=False))
    assert reason is not None and "router died" in reason and "-9" in reason


def test_plant_or_center_cut_off_after_the_grace():
    assert failure(replace(RUNNING, gone_for={"plant": GRACE - 0.5})) is None   # (a lapsed lease may come back)
    assert "plant cut off" in failure(replace(RUNNING, gone_for={"plant": GRACE + 0.1}))
    assert "center cut off" in failure(replace(RUNNING, gone_for={"center": GRACE + 0.1}))
    # paused on purpose, or already exited (its own exit code decides): not a cut
    assert failure(replace(RUNNING, gone_for={"plant": 9.0}, paused={"plant"})) is None
    assert failure(replace(RUNNING, gone_for={"plant": 9.0}, running={"center"})) is None


def test_a_frozen_plant_or_center_is_waited_for_up_to_the_grace():
    frozen = replace(RUNNING, gone_for={"plant": GRACE - 1}, frozen={"plant": GRACE - 1})
    assert failure(frozen) is None
    reason = failure(replace(frozen, frozen={"plant": GRACE + 0.5}, gone_for={"plant": GRACE + 0.5}))
    assert "plant frozen past the grace" in reason and "15 s" in reason
    assert "center frozen past the grace" in failure(replace(RUNNING, frozen={"center": GRACE + 1}))
    # a frozen plant is not a stalled one (its freeze has its own rule)
    assert failure(replace(RUNNING, plant_still_s=GRACE + 6, frozen={"plant": 2.0})) is None


def test_a_stalled_plant_fails_the_run_after_the_watchdog_and_a_margin():
    limit = stall_limit(10.0, None, GRACE)
    assert limit == 20.0 and stall_limit(10.0, 0.01) == float("inf")   # realtime: the clock drives the plant
    assert stall_limit(10.0, None) == 15.0 and stall_limit(10.0, None, 20.0) == 25.0   # (a frozen role's grace)
    assert failure(replace(RUNNING, plant_still_s=limit - 1)) is None
    reason = failure(replace(RUNNING, plant_still_s=limit + 1))
    assert "plant stopped advancing" in reason and "tick 50" in reason
    assert failure(replace(RUNNING, plant_still_s=limit + 1, paused={"plant"})) is None


def test_no_live_sensor_fails_the_run_but_not_at_its_end():
    assert "every sensor is lost" in failure(replace(RUNNING, live_sensors=0, sensors_gone_s=GRACE + 1))
    assert failure(replace(RUNNING, live_sensors=0, sensors_gone_s=1.0)) is None
    assert failure(replace(RUNNING, live_sensors=0, sensors_gone_s=30.0, complete=True)) is None


def test_keep_up_counts_every_node_and_needs_no_open_loop_no_hold_no_skip():
    ok = {"plant": {"received": 100, "late": 0}, "center": {"received": 100, "open_loop": 0},
          "sensor/1": {"received": 800, "late": 5, "missed": 3}}
    k = keep_up(ok, 10.0)
    assert k.kept_up and abs(k.late_fraction - 0.005) < 1e-12 and "kept up" in k.line()
    assert not keep_up({**ok, "sensor/2": {"received": 100, "late": 20}}, 10.0).kept_up      # 2.5 % late
    assert not keep_up({**ok, "center": {"received": 100, "open_loop": 1}}, 10.0).kept_up
    assert not keep_up({**ok, "sensor/2": {"skipped": 3}}, 10.0).kept_up
    assert not keep_up(ok, 10.0, lost_nodes=1).kept_up
    assert "did NOT keep up" in keep_up({**ok, "plant": {"held_inputs": 2}}, 2.0).line()
    assert keep_up({"sensor/1": None}, 5.0).late_fraction == 0.0   # a node that wrote no counters


def test_the_plant_stands_still_only_from_the_release_of_tick_0():
    # N = 300: 11 s of start-up, then status(0) has come and x(0) not yet: 0.5 s still, not 11.5
    assert plant_still(now=111.5, moved_at=100.0, released_at=111.0, backlog=0, backlog_limit=200) == 0.5
    # before the release nothing stands still; after x(5) at 130, it counts from there
    assert plant_still(now=105.0, moved_at=100.0, released_at=None, backlog=0, backlog_limit=200) == 0.0
    assert plant_still(now=146.0, moved_at=130.0, released_at=111.0, backlog=0, backlog_limit=200) == 16.0
    assert plant_still(now=146.0, moved_at=130.0, released_at=111.0, backlog=500, backlog_limit=200) == 0.0
