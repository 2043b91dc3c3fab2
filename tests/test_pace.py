"""The lock-step pace (bus/clock.py): every sensor reports once every PACE_TICKS ticks, spread over the ticks."""

from __future__ import annotations

import math
import threading

import pytest
import zenoh

from cluster_helpers import assert_matches_engine, run_beside, short_paper, start_up, wait_for_run_file
from tasknet.bus.clock import PACE_TICKS, beacon_at
from tasknet.bus.keys import Keys
from tasknet.bus.session import zenoh_config
from tasknet.model.system import load_scenario


def test_each_sensor_beacons_once_every_pace_ticks_and_each_tick_a_fifth_of_them(paper):
    ids = range(1, paper.n_sensors + 1)
    for t in range(100):
        assert sum(beacon_at(i, t) for i in ids) == paper.n_sensors // PACE_TICKS
    for i in ids:
        assert [t for t in range(100) if beacon_at(i, t)] == list(range(i % PACE_TICKS, 100, PACE_TICKS))


@pytest.mark.cluster
def test_the_center_hears_every_sensor_every_pace_ticks_and_never_all_at_once(tmp_path, paper):
    """Tapped on the bus (--insecure: an outsider's session): the finals of each tick come from s(t) and
    s_next(t) and the fifth of the sensors whose beacon falls on it; every sensor's beacon comes every
    PACE_TICKS ticks; and the run still equals the engine."""
    path = short_paper(tmp_path, (60, 60, 60))
    sc = load_scenario(path)
    out = tmp_path / "run"
    proc = start_up(path, out, "--no-rerun", "--insecure")
    info = wait_for_run_file(out)
    keys = Keys(info["run_id"])
    session = zenoh.open(zenoh_config("client", connect=[info["endpoint"]]))
    finals: dict[int, set[int]] = {}
    lock = threading.Lock()

    def on_final(sample: zenoh.Sample) -> None:
        key = keys.parse(str(sample.key_expr))
        if key.kind == "est" and key.t is not None:
            with lock:
                finals.setdefault(key.t, set()).add(key.i)

    subscriber = session.declare_subscriber(keys.finals(sc.L), on_final)

    def tap(stop: threading.Event, sent: list[int]) -> None:
        stop.wait()

    code, stderr, _ = run_beside(proc, tap, (session,))
    del subscriber
    assert code == 0, stderr
    assert_matches_engine(out, sc, run=0)
    heard = sorted(finals)
    first, last = heard[0] + PACE_TICKS, sc.horizon - 1
    assert first < 20 and heard[-1] == last, (heard[:5], heard[-5:])
    most = max(len(finals.get(t, ())) for t in range(first, last + 1))
    # s(t) and s_next(t) besides the beacons, and one to spare; before, all 30 came on every 5th tick
    assert most <= math.ceil(sc.n_sensors / PACE_TICKS) + 3, most
    for i in range(1, sc.n_sensors + 1):
        for t in range(first, last + 1):
            if beacon_at(i, t):
                assert i in finals.get(t, ()), (i, t)
