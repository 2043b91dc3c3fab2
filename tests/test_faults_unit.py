"""Fault specs, the membership report and impaired links: the parts of issue 4 that need no cluster."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import PAPER, ROOT, SMALL, raw
from tasknet.bus.codec import BadMessage, ctl_msg, est_msg, health_msg, lost_msg, pack, start, u_msg, y_msg
from tasknet.bus.impair import Impairment
from tasknet.bus.keys import Keys
from tasknet.bus.runtime import scenario_codec
from tasknet.model.failover import (
    backup_sensor,
    detectable_sensors,
    hop_matrix,
    hops_from,
    live_parts,
    part_detectable,
)
from tasknet.model.faults import Fault, parse_faults
from tasknet.model.kinds.slow import SlowRule
from tasknet.model.membership import components, membership_report
from tasknet.model.system import ScenarioError, scenario_from_dict
from waiting import until


def test_fault_entries_are_read_sorted_and_checked():
    got = parse_faults([{"tick": 50, "action": "kill", "node": "sensor/3"},
                        {"tick": 10, "action": "delay", "node": "center", "ms": 30, "jitter_ms": 5, "loss": 0.1}],
                       n_sensors=6, horizon=100)
    assert got == (Fault(10, "delay", "center", 30.0, 5.0, 0.1), Fault(50, "kill", "sensor/3"))
    assert got[0].describe() == "delay center 30 ms (jitter 5 ms, loss 0.1)"
    links = parse_faults([{"tick": 1, "action": "cut", "node": "sensor/1", "peer": "sensor/2"},
                          {"tick": 2, "action": "delay", "node": "sensor/3", "peer": "sensor/4", "ms": 9},
                          {"tick": 3, "action": "partition", "host": "h2"}], n_sensors=6, horizon=100)
    assert [f.describe() for f in links] == ["cut sensor/1 sensor/2",
                                             "delay sensor/3 --to sensor/4 9 ms (jitter 0 ms, loss 0)",
                                             "partition h2"]


@pytest.mark.parametrize("entry, message", [
    ({"tick": 5, "action": "explode", "node": "plant"},
     "faults[0].action: must be one of kill, pause, resume, restart, delay, heal, cut, partition, reconnect, freeze, slow, "
     "got 'explode'"),
    ({"tick": 5, "action": "cut", "node": "sensor/1"}, "faults[0].peer: missing: a link fault names its other end"),
    ({"name": {}, 2: False}, "faults[0].2: unknown field"),   # (keys of two types: the fuzz found a TypeError)
    ({"tick": 5, "action": "cut", "node": "sensor/1", "peer": "sensor/1"},
     "faults[0].peer: a link fault is between two different sensors, got sensor/1 and sensor/1"),
    ({"tick": 5, "action": "cut", "node": "plant", "peer": "sensor/1"},
     "faults[0].peer: a link fault is between two different sensors"),
    ({"tick": 5, "action": "kill", "node": "sensor/1", "peer": "sensor/2"},
     'faults[0].peer: only for action = "delay", "heal" or "cut"'),
    ({"tick": 5, "action": "partition", "node": "sensor/1"}, "faults[0].node: partition takes a host only"),
    ({"tick": 5, "action": "partition", "host": "H 3"}, "faults[0].host: unknown host 'H 3'"),
    ({"tick": 5, "action": "kill", "node": "plant", "host": "h1"},
     'faults[0].host: only for action = "partition" or "reconnect"'),
    ({"tick": 5, "action": "kill", "node": "sensor/7"},
     "faults[0].node: unknown node 'sensor/7': use plant, center or sensor/1..sensor/6"),
    ({"tick": 500, "action": "kill", "node": "plant"}, "faults[0].tick: must be an integer in 0..144, got 500"),
    ({"tick": 5, "action": "delay", "node": "plant"}, "faults[0].ms: missing field (delay needs ms)"),
    ({"tick": 5, "action": "kill", "node": "plant", "for_s": 2}, 'faults[0].for_s: only for action = "pause"'),
    ({"tick": 5, "action": "pause", "node": "plant", "for_s": -1},
     "faults[0].for_s: must be a number of seconds in [0, 600], got -1"),
    ({"tick": 5, "action": "delay", "node": "plant", "ms": 10, "loss": 2},
     "faults[0].loss: must be a probability in [0, 1], got 2"),
    ({"tick": 5, "action": "kill", "node": "plant", "ms": 10}, 'faults[0].ms: only for action = "delay"'),
    ({"tick": 5, "action": "kill", "node": "plant", "when": 1}, "faults[0].when: unknown field"),
])
def test_a_bad_fault_entry_is_one_line_naming_it(entry, message):
    data = raw(SMALL)
    data["faults"] = [entry]
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "s.toml")
    assert str(err.value).startswith(f"s.toml: {message}")
    assert "\n" not in str(err.value)


@pytest.mark.cluster
def test_up_rejects_a_bad_faults_file_in_one_line(tmp_path):
    bad = tmp_path / "f.toml"
    bad.write_text('[[faults]]\ntick = 3\naction = "pause"\nnode = "sensor/99"\n')
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", str(PAPER), "--faults", str(bad), "--out",
                           str(tmp_path / "r")], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2
    assert done.stderr == (f"tasknet: error: {bad}: faults[0].node: unknown node 'sensor/99': use plant, center "
                           "or sensor/1..sensor/30\n")
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", str(PAPER), "--period", "50"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2 and done.stderr == "tasknet: error: --period: only with --realtime\n"
    for period, why in [("fast", "tasknet up: argument --period: must be a number of ms or auto, got 'fast'"),
                        ("0", "--period: must be in (0, 60000] ms or auto, got 0")]:
        done = subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", str(PAPER), "--realtime", "--period",
                               period], capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert done.returncode == 2 and done.stderr == f"tasknet: error: {why}\n", done.stderr


@pytest.mark.parametrize("command", [["pause", "sensor/2"], ["resume", "plant"], ["restart", "sensor/1"],
                                     ["delay", "center", "30"], ["heal", "sensor/4"]])
@pytest.mark.cluster
def test_control_commands_without_a_running_cluster_say_so(tmp_path, command):
    done = subprocess.run([sys.executable, "-m", "tasknet.deploy", *command], capture_output=True, text=True, cwd=tmp_path,
                          timeout=60)
    assert done.returncode == 2
    assert done.stderr == "tasknet: error: no running cluster under runs/ (start one with `tasknet up`)\n"


def test_membership_report_on_the_paper_graph(paper):
    everyone = set(range(paper.n_sensors))
    full = membership_report(paper, everyone)
    assert full.connected and full.components == 1 and full.detectable and len(full.live) == 30
    # sensor 9's only neighbour is 15: without 15 the survivors split in two
    assert list(np.flatnonzero(paper.adjacency[8])) == [14]
    split = membership_report(paper, everyone - {14})
    assert not split.connected and split.components == 2 and split.detectable
    assert not membership_report(paper, set()).detectable


def test_collective_detectability_is_that_of_the_live_sensors(small):
    # small: sensors 1, 2 and 6 see x1; without them x1 is not observed and A - G'C' keeps A's eigenvalue 1
    survivors = {2, 3, 4}
    report = membership_report(small, survivors)
    assert not report.detectable and report.detectability_radius == pytest.approx(1.0, abs=1e-9)
    assert membership_report(small, {0, 2, 4}).detectable


def test_components_counts_islands():
    adj = np.zeros((5, 5))
    adj[0, 1] = adj[1, 0] = adj[3, 4] = adj[4, 3] = 1
    assert components(adj) == 3


@pytest.fixture
def links():
    """Impairment(...) for a test, closed afterwards even if the test fails (its worker is not a daemon)."""
    made: list[Impairment] = []

    def make(*args, **kwargs) -> Impairment:
        made.append(Impairment(*args, **kwargs))
        return made[-1]

    yield make
    for link in made:
        link.close()


def test_impairment_delays_in_order_and_loses_the_given_share(links):
    got: list[tuple[float, str]] = []
    lock = threading.Lock()

    def put(key: str, payload: bytes) -> None:
        with lock:
            got.append((time.monotonic(), key))

    link = links(put, seed=1)
    link.send("a", b"")                     # healthy: at once
    assert [k for _, k in got] == ["a"]
    link.set(60.0, 0.0, 0.0)
    sent_at = time.monotonic()
    for k in range(5):
        link.send(f"d{k}", b"")
    assert len(got) == 1                    # nothing yet: they are in flight
    assert until(lambda: len(got) == 6, 2.0)
    assert [k for _, k in got[1:]] == [f"d{k}" for k in range(5)]
    assert all(0.055 <= at - sent_at <= 0.25 for at, _ in got[1:])
    link.set(0.0, 0.0, 0.5)
    for t in range(2000):
        link.send("lossy", b"", ("est", t, 1, 0))
    assert 850 <= link.dropped <= 1150
    assert len(got) == 6 + 2000 - link.dropped      # realtime: a lost message is just not sent
    for _ in range(100):
        link.send("never lost", b"")                # no null message: observations and run control
    assert got[-1][1] == "never lost" and len(got) == 106 + 2000 - link.dropped
    link.heal()
    link.send("b", b"")
    assert got[-1][1] == "b" and not link.active
    assert link.close() == 0


def test_jitter_varies_the_delay_but_never_reorders_the_link(links):
    got: list[tuple[float, str]] = []
    link = links(lambda key, payload: got.append((time.monotonic(), key)), seed=3)
    link.set(20.0, 15.0, 0.0)              # delays drawn from 5..35 ms: drawn alone, later ones would overtake
    sent_at = time.monotonic()
    for k in range(50):
        link.send(f"m{k:02d}", b"")
        time.sleep(0.001)
    link.heal()                            # healed with messages in flight: the next ones queue behind them
    link.send("after heal", b"")
    assert len(got) < 51
    assert until(lambda: len(got) == 51, 2.0)
    assert [k for _, k in got] == [f"m{k:02d}" for k in range(50)] + ["after heal"]
    assert got[0][0] - sent_at >= 0.004 and len({round(at - sent_at, 3) for at, _ in got}) > 10
    link.send("healthy", b"")              # nothing in flight any more: at once
    assert got[-1][1] == "healthy" and link.close() == 0


@pytest.mark.wallclock
def test_impairment_close_joins_its_worker_with_messages_in_flight():
    link = Impairment(lambda k, p: None)
    link.set(5000.0, 0.0, 0.0)
    link.send("late", b"")
    started = time.monotonic()
    assert link.close() == 1 and time.monotonic() - started < 1.0


def test_control_and_health_messages_are_validated(small):
    keys = Keys("r")
    codec = scenario_codec(keys, small)
    assert codec.decode(keys.ctl("sensor/3"), ctl_msg("delay", 30, 5, 0.1)).body["ms"] == 30.0
    with pytest.raises(BadMessage, match="ctl loss"):
        codec.decode(keys.ctl("sensor/3"), ctl_msg("delay", 30, 5, 3.0))
    with pytest.raises(BadMessage, match="action"):
        codec.decode(keys.ctl("plant"), ctl_msg("explode"))
    assert codec.decode(keys.health("center"), health_msg("center", 7, {"late": 1})).body["t"] == 7
    with pytest.raises(BadMessage, match="role"):
        codec.decode(keys.health("center"), health_msg("plant", 7, {}))
    with pytest.raises(BadMessage, match="unknown key"):
        codec.decode(keys.ns + "/ctl/sensor/x", ctl_msg("heal"))
    assert codec.decode(keys.ctl("sensor/3"), ctl_msg("cut", peer="sensor/2")).body["peer"] == "sensor/2"
    with pytest.raises(BadMessage, match="ctl cut needs a peer"):
        codec.decode(keys.ctl("sensor/3"), ctl_msg("cut"))
    with pytest.raises(BadMessage, match="ctl peer must be a role name"):
        codec.decode(keys.ctl("sensor/3"), ctl_msg("link", 5, peer="../x"))


def test_lockstep_loss_sends_the_null_message_and_loses_the_same_messages_every_time():
    def lost_ticks(seed: int, null_messages: bool) -> tuple[list[int], list[bytes]]:
        got: list[bytes] = []
        link = Impairment(lambda key, payload: got.append(payload), seed=seed, null_messages=null_messages,
                          salt=seed)
        link.set(0.0, 0.0, 0.2)
        for t in range(500):
            link.send(f"k{t}", b"data", ("est", t, 3, 1))
        return [t for t in range(500) if lost_msg("est", t, 3, 1) in got], got

    lost, got = lost_ticks(7, True)
    assert len(got) == 500 and 70 <= len(lost) <= 130 and got.count(b"data") == 500 - len(lost)
    assert lost_ticks(7, True)[0] == lost                     # by message identity, not by timing
    assert lost_ticks(8, True)[0] != lost                     # another seed, another pattern


def test_null_messages_carry_ids_only_and_are_checked(small):
    keys = Keys("r")
    codec = scenario_codec(keys, small)
    msg = codec.decode(keys.est(3, 40, 1), lost_msg("est", 40, 3, 1))
    assert msg.lost and (msg.kind, msg.t, msg.i, msg.l, msg.body) == ("est", 40, 3, 1, {})
    assert codec.decode(keys.y(2, 7), lost_msg("y", 7, 2)).lost
    assert codec.decode(keys.u(7), lost_msg("u", 7)).lost
    assert not codec.decode(keys.est(3, 40, 1), est_msg(3, 40, 1, np.zeros(3))).lost
    for key, payload, why in [
            (keys.x(7), lost_msg("x", 7), "cannot be a null message"),              # observations are never lost
            (keys.status(7), lost_msg("status", 7), "cannot be a null message"),
            (keys.tick(8), lost_msg("tick", 8), "cannot be a null message"),          # the end of the run
            (keys.est(3, 40, 1), pack("est", lost=1, t=40, i=3, l=1), "cannot be a null message"),
            (keys.est(3, 40, 1), lost_msg("est", 40, 4, 1), "sender id"),
            (keys.est(3, 40, 1), lost_msg("est", 41, 3, 1), "tick in payload"),
            (keys.est(3, 40, 1), lost_msg("est", 40, 3, 0), "round"),
            (keys.y(2, 7), lost_msg("y", 7), "sender id")]:
        with pytest.raises(BadMessage, match=why):
            codec.decode(key, payload)


def test_failover_policy_next_on_the_schedule_else_nearest_by_hops(paper):   # in a detectable part first
    hops = hop_matrix(paper.adjacency)
    assert all(np.array_equal(hops[i], hops_from(paper.adjacency, i)) for i in range(paper.n_sensors))
    everyone = set(range(paper.n_sensors))
    # schedule 1, 15, 30 (0-based 0, 14, 29): in stage 0 sensor 1's backup is 15, then 30
    assert backup_sensor(paper, 0, 0, everyone) == 14 and backup_sensor(paper, 0, 0, everyone - {14}) == 29
    rng = np.random.default_rng(3)
    for _ in range(200):   # the kept hop matrix changes nothing
        live = {int(j) for j in np.flatnonzero(rng.random(paper.n_sensors) < 0.5)}
        eta, s = int(rng.integers(paper.n_stages)), int(rng.integers(paper.n_sensors))
        got = backup_sensor(paper, eta, s, live, hops)
        assert got == backup_sensor(paper, eta, s, live)
        pool = detectable_sensors(paper, live) - {s}
        pool = pool if any(np.isfinite(hops[s][j]) for j in pool) or any(
            j in pool for j in paper.schedule[eta + 1:]) else live - {s}
        if got is not None:
            assert got in pool
        if got is not None and got not in paper.schedule[eta + 1:]:   # the nearest of its pool by hops
            assert all(hops[s][got] <= hops[s][j] for j in pool)
    assert backup_sensor(paper, 2, 29, set(), hops) is None


def test_a_part_of_the_live_graph_that_is_not_detectable_is_not_read(paper):
    """I22: sensors 21-30 measure x2 only (C = [0 1]), and x1 is not detectable from x2 alone."""
    live = {i - 1 for i in [23, 24, 29, 30, *range(1, 11)]}
    parts = live_parts(paper.adjacency, live)
    assert sorted(sorted(j + 1 for j in p) for p in parts) == [[1, 2, 3, 4, 5, 7, 10], [6], [8], [9],
                                                              [23, 24, 29, 30]]
    assert not part_detectable(paper, {22, 23, 28, 29}) and part_detectable(paper, {5})
    assert detectable_sensors(paper, live) == set(range(10))
    # s(t) = 30 in the last stage, gone: not its live neighbours 24, 29, 23 (their part cannot estimate x1)
    # but the nearest sensor of a detectable part: 6, three hops away (30-24-12-6)
    assert backup_sensor(paper, 2, 29, live - {29}) == 5
    assert backup_sensor(paper, 2, 29, {22, 23, 28}) == 22   # no detectable part: the nearest live one (23)


def test_a_pause_may_last_a_wall_clock_time():
    got = parse_faults([{"tick": 7, "action": "pause", "node": "plant", "for_s": 2.5}], n_sensors=6, horizon=100)
    assert got == (Fault(7, "pause", "plant", for_s=2.5),) and got[0].describe() == "pause plant for 2.5 s"


def test_forking_the_roles_with_another_thread_alive_warns(caplog):
    """deploy/launch/forked.py: roles forked while another Python thread is alive ran ~50 % slower a tick."""
    import logging
    import threading

    from tasknet.deploy.launch.forked import forking

    with caplog.at_level(logging.WARNING, logger="tasknet.launcher"):
        done = threading.Event()
        idle = threading.Thread(target=done.wait, name="idle-watcher")
        idle.start()
        try:
            with forking():
                pass
        finally:
            done.set()
            idle.join()
    (warning,) = [r.getMessage() for r in caplog.records]   # (other tests' threads may be listed too)
    assert warning.startswith("forking the roles with other threads alive (") and "idle-watcher" in warning
    assert warning.endswith("): they will run slower")


def test_the_centers_decision_rides_on_u_and_y_and_is_checked(small):
    """tick(t) travels with y(t): the center puts its decision for t + 1 on u(t), the plant relays it."""
    keys = Keys("r")
    codec = scenario_codec(keys, small)
    assert codec.decode(keys.u(7), u_msg(7, np.zeros(1), False, (1, 6, 2, 3))).body["d"] == [1, 6, 2, 3]
    assert "d" not in codec.decode(keys.u(7), u_msg(7, np.zeros(1), True)).body
    got = codec.decode(keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2, 3], 12.5)).body["tick"]
    assert got == {"eta": 1, "t_eta": 6, "s": 2, "s_next": 3, "t0": 12.5, "held": False}
    # the plant held u(7): y(8) carries the last decision it had, marked held
    assert codec.decode(keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2, 3], held=True)).body["tick"]["held"]
    assert codec.decode(keys.y(2, 8), y_msg(2, 8, np.zeros(1))).body["tick"] is None
    assert codec.decode(keys.u("start"), start(0.0, (0, 0, 1, 2))).body["d"] == [0, 0, 1, 2]
    for key, payload, why in [
            (keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2]), "four ints"),
            (keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2, 3.0]), "four ints"),
            (keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2, 99]), "s_next names no sensor"),
            (keys.y(2, 8), y_msg(2, 8, np.zeros(1), [1, 6, 2, 3], -2.0), "t0"),
            (keys.y(2, 8), pack("y", i=2, t=8, y=np.zeros(1).tobytes(), d=[1, 6, 2, 3], h=1), "h must be a bool"),
            (keys.u(7), u_msg(7, np.zeros(1), False, (9, 6, 2, 3)), "eta out of range"),
            (keys.u("start"), start(0.0, (0, 10**6, 1, 2)), "t_eta out of range")]:
        with pytest.raises(BadMessage, match=why):
            codec.decode(key, payload)


def test_relayed_telemetry_rows_are_checked_and_only_the_senders_own(small):
    """A sensor's Rerun rows over the bus (bus/telemetry.RelayedTelemetry) for the launcher to log."""
    from tasknet.bus.codec import tel_msg
    from tasknet.bus.telemetry import RelayedTelemetry

    keys = Keys("r")
    codec = scenario_codec(keys, small)
    sent: list[bytes] = []
    tel = RelayedTelemetry(sent.append, "sensor/3", batch=2)
    tel.points("world/sensors/3", 7, np.array([1.0, 2.0, 3.0]))
    tel.text("events", 7, "rejoined", "WARN")
    tel.end_tick()
    assert sent == []
    tel.points("world/sensors/3", 8, np.array([4.0, 5.0, 6.0]))
    tel.end_tick()
    got = {m.body["entity"]: m.body for m in (codec.decode(keys.tel("sensor/3"), p) for p in sent)}
    assert got["world/sensors/3"]["t"].tolist() == [7, 8]
    assert got["world/sensors/3"]["vals"].tolist() == [[1.0, 2.0], [4.0, 5.0]]
    assert got["events"]["vals"] == [["rejoined", "WARN"]] and tel.rows_sent == 3
    for key, payload, why in [
            (keys.tel("sensor/4"), tel_msg("sensor/3", "points", "world/sensors/3", [1], [[0.0, 0.0]]), "role"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "points", "world/sensors/4", [1], [[0.0, 0.0]]),
             "not the sender's"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "points", "world/x", [1], [[0.0, 0.0]]), "not the sender's"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "scalar", "events", [1, 2], [0.0]), "vals must be"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "scalar", "events", [10**6], [0.0]), "tick out of range"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "text", "events", [1], [[1, "INFO"]]), "text rows"),
            (keys.tel("sensor/3"), tel_msg("sensor/3", "scalar", "events", [1] * 1001, [0.0] * 1001), "1..1000"),
            (keys.tel("sensor/3"), pack("tel", role="sensor/3", rows="strip", entity="events", t=b"", vals=[]),
             "tel kind")]:
        with pytest.raises(BadMessage, match=why):
            codec.decode(key, payload)


def test_a_relaying_sensor_is_told_so_instead_of_the_rerun_url(tmp_path):
    from tasknet.deploy.launch.plan import RunArgs, node_argv
    from tasknet.deploy.launch.topology import Placement

    place = Placement("client", connect=("tcp/127.0.0.1:7447",))
    run = RunArgs(tmp_path / "s.toml", "r", tmp_path, rerun_url="rerun+http://127.0.0.1:9/proxy", relay_telemetry=True)
    assert "--relay-telemetry" in node_argv(run, "sensor", place, 3)
    assert "--rerun-url" not in node_argv(run, "sensor", place, 3)
    assert "--rerun-url" in node_argv(run, "plant", place) and "--relay-telemetry" not in node_argv(run, "center", place)
    direct = RunArgs(tmp_path / "s.toml", "r", tmp_path, rerun_url="rerun+http://127.0.0.1:9/proxy")
    assert "--rerun-url" in node_argv(direct, "sensor", place, 3)


def test_open_loop_predicts_from_the_newest_estimate_even_one_that_came_late(small):   # I23
    from tasknet.bus.counters import Counters
    from tasknet.center.late import LateEstimate
    from tasknet.model.law import open_loop
    from tasknet.model.realised import CHAIN

    rng = np.random.default_rng(3)
    A, B = small.A, small.B
    us = {t: rng.normal(size=small.p) for t in range(40)}
    counters = Counters()
    est = LateEstimate()
    for t in range(6):
        est.sent(t, us[t])
    x2, x1, x4 = (rng.normal(size=small.n) for _ in range(3))
    assert np.array_equal(est.read(2, x2, 1), x2)       # in time: used as it is
    assert est.source == (1, 2)                         # (what the certificate's map is told: sensor 1, tick 2)
    est.offer(1, x1, 1)                                 # older than what the estimate rests on: no use
    prev = rng.normal(size=small.n)
    assert np.allclose(est.predict(counters, small, 3, prev, us[2]), A @ prev + B @ us[2])
    assert est.source == (CHAIN, 2)                     # open loop from the tick before
    est.offer(4, x4, 3)                                 # s(4)'s estimate, after tick 4 was done
    got = est.predict(counters, small, 6, prev, us[5])
    assert est.source == (3, 4)
    assert np.allclose(got, A @ (A @ x4 + B @ us[4]) + B @ us[5])
    assert np.allclose(got, open_loop(x4, [us[4], us[5]], A, B)) and counters.reseeded == 1
    # used once: the next tick without an estimate predicts from that prediction
    assert np.allclose(est.predict(counters, small, 7, got, us[6]), A @ got + B @ us[6]) and counters.reseeded == 1
    est.offer(5, x1, 3)                                 # older than the tick the prediction rests on (4 -> 6, 7)
    assert est.late is not None and est.newest == 4     # (newer than 4: kept, though the chain went on)
    for t in range(6, 40):
        est.sent(t, us[t])
    # too old to predict from (its u are forgotten): from the last prediction
    assert np.allclose(est.predict(counters, small, 39, prev, us[38]), A @ prev + B @ us[38])


def test_every_fault_kind_is_one_registry_entry_with_its_implementation():
    """model/faults.FAULT_KINDS: a kind's fields, help and colour in one place; the launcher applies each node kind
    by a method of its name (a link's on the link), each host kind through the emulation, each kind of model/kinds/
    with a part by its class (the nodes, from the plan); the CLI offers the live ones."""
    from tasknet.deploy.cli.cli_cluster import HOST_ACTIONS as HOST_COMMANDS
    from tasknet.deploy.cli.cli_cluster import NODE_ACTIONS as NODE_COMMANDS
    from tasknet.deploy.launch.controller import Controller
    from tasknet.deploy.results.figures import FAULT_COLORS
    from tasknet.model.faults import ACTIONS, FAULT_KINDS
    from tasknet.model.kinds import PLANNED

    assert tuple(FAULT_KINDS) == ACTIONS and set(PLANNED) <= set(ACTIONS)
    node_actions = Controller._node_actions(Controller.__new__(Controller))
    on_links = {name for name, kind in FAULT_KINDS.items() if kind.needs_peer}   # (always a link's: Controller._link)
    assert set(node_actions) == {name for name, kind in FAULT_KINDS.items() if kind.on == "node"} - set(PLANNED) \
        - on_links
    for name, kind in FAULT_KINDS.items():
        assert FAULT_COLORS[name] == kind.color and kind.does
        if kind.on == "node":
            assert name in node_actions or name in PLANNED or name in on_links, name
        assert (name in NODE_COMMANDS or name in HOST_COMMANDS) == kind.command, name
    assert len(set(FAULT_COLORS.values())) == len(FAULT_COLORS)   # (each kind its own mark in the figures)


def test_every_control_action_a_node_admits_has_its_handler():
    from tasknet.bus.control_actions import CTL_ACTIONS, ControlActions
    from tasknet.bus.hold import Hold

    actions = ControlActions(None, None, None, None, lambda *a: None, Hold())
    assert actions.handlers.keys() == CTL_ACTIONS.keys()


def test_a_role_counts_in_declared_fields_that_refuse_a_misspelt_counter():
    from tasknet.bus.counters import Counters

    counters = Counters()
    counters.late += 1
    counters.skipped += 7
    counters.iterate_from(3)
    counters.iterate_from(3)
    with pytest.raises(AttributeError):
        counters.lates += 1   # noqa: B018 (slots: no field, no counter)
    kept = counters.as_dict()   # (counters.json)
    assert kept["late"] == 1 and kept["skipped"] == 7 and kept["est_from"] == {3: 2} and "lates" not in kept


def test_every_control_action_is_one_registry_entry_with_its_method(small):
    """bus/control.CTL_ACTIONS: the codec refuses any other action and one without the peer it needs; RoleRuntime
    applies each by the method of its name (bus/control.ControlActions)."""
    from tasknet.bus.control_actions import CTL_ACTIONS, ControlActions

    keys = Keys("ctl")
    codec = scenario_codec(keys, small)

    def decode(action, peer: str, **more):
        more = {"part": "slow_clocks", "text": "3:2:5:"} if action == "plan" and not more else more
        return codec.decode(keys.ctl("sensor/3"), pack("ctl", action=action, ms=0.0, jitter_ms=0.0, loss=0.0,
                                                       peer=peer, tick=5, **more))   # (a hold's tick)

    for name, action in CTL_ACTIONS.items():
        assert callable(getattr(ControlActions, name, None)) and action.does, name
        assert decode(name, "sensor/2").body["action"] == name
        if action.needs_peer:
            with pytest.raises(BadMessage, match="needs a peer"):
                decode(name, "")
    for bad in ("explode", "", 3, None, "_mask"):
        with pytest.raises(BadMessage, match="ctl action must be one of"):
            decode(bad, "")
    # a live amendment of the plan: its part's rules read and checked as plan.json's (model/kinds/slow.py)
    assert decode("plan", "").body["rules"] == (SlowRule(2, 2, 5, None),)
    for (part, text), why in {("cuts", "1-2:3:"): "ctl plan part must be one of slow_clocks",
                              ("slow_clocks", 7): "ctl plan text must be a string",
                              ("slow_clocks", "x" * 61_000): "ctl plan text must be a string of at most 60000",
                              ("slow_clocks", "3:2"): "ctl plan slow_clocks: '3:2' is not SENSOR:BY:FROM:TO",
                              ("slow_clocks", "9:2:5:"): "ctl plan slow_clocks: sensor 9 is not one of the",
                              ("slow_clocks", "1:2:5:9999"): "ctl plan slow_clocks: tick 9999 is past the run's end",
                              }.items():
        with pytest.raises(BadMessage, match=re.escape(why)):
            decode("plan", "", part=part, text=text)


def test_a_going_that_may_be_a_freeze_is_parked_and_one_the_launcher_announced_is_not():
    from tasknet.bus.goings import FROZEN_S, READY_SETTLE_S, Goings

    keys = Keys("g")
    told: list[tuple[str, bool]] = []

    def on_change(key: str, alive: bool) -> None:
        told.append((keys.role_of_token(key), alive))

    goings = Goings(keys, "sensor/1", lease_ms=1000)
    goings.peer_grace_s = 15.0                                   # lock-step
    alive2, ready2 = keys.alive("sensor/2"), keys.ready("sensor/2")
    goings.changed(alive2, True, on_change, now=0.0)
    goings.changed(alive2, False, on_change, now=1.0)            # maybe frozen: parked for its grace
    assert told == [("sensor/2", True)] and goings.is_parked("sensor/2") and goings.first_due() == 16.0
    assert not goings.apply_due(10.0)
    goings.changed(alive2, True, on_change, now=12.0)            # back within it: nobody is told of the going
    assert told == [("sensor/2", True)] and not goings.parked
    goings.changed(ready2, False, on_change, now=13.0)           # ready alone, alive up: a resync, held briefly
    assert goings.first_due() == 13.0 + READY_SETTLE_S
    assert goings.apply_due(13.0 + READY_SETTLE_S) and told[-1] == ("sensor/2", False)
    goings.changed(alive2, False, on_change, now=20.0)
    goings.declare_gone("sensor/2")                              # the launcher saw it end: applied at once
    assert told[-1] == ("sensor/2", False) and len(told) == 3 and not goings.parked
    goings.changed(alive2, True, on_change, now=21.0)            # restarted: back, and waited out again
    goings.changed(alive2, False, on_change, now=22.0)
    assert goings.is_parked("sensor/2")

    realtime = Goings(keys, "sensor/1", lease_ms=1000)           # realtime: a peer's going counts at once ...
    realtime.changed(alive2, False, on_change, now=30.0)
    assert told[-1] == ("sensor/2", False) and not realtime.parked
    realtime.was_frozen(entered=31.0, now=31.5 + FROZEN_S + 2.0, timeout=0.5)   # ... but after its own freeze
    assert realtime.pop_frozen() == pytest.approx(FROZEN_S + 2.0) and realtime.pop_frozen() == 0.0
    realtime.changed(alive2, False, on_change, now=35.0)
    assert realtime.is_parked("sensor/2") and realtime.first_due() == pytest.approx(34.5 + realtime.grace_s)
