"""The center's read of xhat_{s(t)}(t) as a pure rule (model/center_read.py, I22, I23, I31): every branch without
Zenoh, and the engine's vectorised form of it (model/engine_delivery.Delivery.center_reads) equal to it."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tasknet.model.center_read import MISSING, NORMAL, FinalRead
from tasknet.model.engine_delivery import Delivery
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.failover import backup_sensor
from tasknet.model.faults import Fault, FaultError
from tasknet.model.law import CenterLaw, open_loop

X_S, X_B = np.array([1.0, 2.0]), np.array([3.0, 4.0])


def _read(s_final, backup_final=MISSING, gone=False, resync=False, backup_live=True, s=4, b=7, fallback=None,
          t=10):
    """A read of tick t by s(t) = s with backup b; what it asked to wait for, and its choice."""
    read = FinalRead(t, s, b)
    asked: list = []
    wanted = read.of_s(s_final, lambda: gone, resync, lambda: backup_live)
    if wanted is not None:
        asked.append(wanted)
        read.of_backup(backup_final)
    return asked, read.choice(lambda: fallback)


def test_s_final_in_time_is_read_and_nothing_else_is_asked():
    asked, c = _read(X_S)
    assert asked == [] and c.xhat is X_S and c.sensor == 4 and c.reading == NORMAL
    assert c.reassign is None and c.event is None and not c.open_loop and not c.failed_over(4)


def test_a_lost_or_resynchronising_estimate_waits_for_the_backup_and_reads_it_for_this_tick_only():
    for final, resync, why in ((None, False, "lost"), (MISSING, True, "resynchronising")):
        asked, c = _read(final, X_B, resync=resync)
        assert asked == [(7, True)]
        assert c.xhat is X_B and c.sensor == 7 and c.failed_over(4) and c.reassign is None and c.event is None
        assert c.reading.text == f"sensor 5 {why}, read sensor 8" and c.reading.missed


def test_a_late_estimate_does_not_wait_for_the_backup_but_reads_its_final_if_it_is_there():
    asked, c = _read(MISSING, X_B)
    assert asked == [(7, False)] and c.xhat is X_B and c.reading.text == "sensor 5 late, read sensor 8"
    asked, c = _read(MISSING, MISSING)
    assert c.open_loop and c.sensor == 4 and c.reading.text == "sensor 5 late, open loop" and c.reading.missed
    assert c.reassign is None and c.event is None


def test_with_no_other_backup_a_missed_estimate_is_open_loop():
    asked, c = _read(None, s=4, b=4)
    assert asked == [] and c.open_loop and c.reading.text == "sensor 5 lost, open loop"


def test_a_gone_s_fails_over_to_its_backup_for_the_rest_of_the_stage():
    asked, c = _read(MISSING, X_B, gone=True)
    assert asked == [(7, True)] and c.xhat is X_B and c.sensor == 7 and c.reassign == (7, 10)
    assert c.reading.text == "failover from sensor 5 to 8" and not c.reading.missed
    assert c.event == "failover: sensor 5 is gone; reading sensor 8"


def test_a_gone_s_without_its_backups_final_is_open_loop_then_the_fallback_from_the_next_tick():
    asked, c = _read(MISSING, MISSING, gone=True, fallback=2)
    assert c.open_loop and c.reassign == (2, 11) and c.reading.text == "open loop, then sensor 3"
    assert c.event == "open loop: no estimate from sensor 5 (gone); predicting open loop, reading sensor 3 next"
    asked, c = _read(MISSING, gone=True, backup_live=False, fallback=None)
    assert asked == [] and c.open_loop and c.reassign is None and c.reading.text == "open loop, no live sensor"


def test_a_gone_s_whose_null_message_came_is_read_as_lost_not_gone():
    """(its null message says it computed the step: the final was lost, s(t) stays)"""
    asked, c = _read(None, X_B, gone=True)
    assert c.reassign is None and c.reading.text == "sensor 5 lost, read sensor 8"


def test_gone_and_backup_live_are_asked_only_where_the_rule_needs_them():
    read = FinalRead(3, 0, 1)
    assert read.of_s(X_S, lambda: 1 / 0, False, lambda: 1 / 0) is None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_the_engines_vectorised_read_is_the_pure_rule_run_by_run(small, data):
    """Delivery.center_reads (every run at once) against FinalRead, run by run: which finals came, s(t) and the
    backup drawn at random, scheduled sensors killed: the same xhat_s(t) and the same s(t) after (reassigned)."""
    runs, n_sensors, t = 6, small.n_sensors, 20
    killed = data.draw(st.sets(st.integers(1, n_sensors), max_size=3))
    try:
        faults = LinkFaults(small, [Fault(5, "kill", f"sensor/{j}") for j in sorted(killed)])
    except FaultError:
        assume(False)   # (kills the engine refuses, in one line: not this test's business)
    faults = faults.bind(small.seed, range(runs))
    law = CenterLaw(small, runs)
    delivery = Delivery(small, faults, law)
    dead = set(faults.dead(t - 1))
    came = np.array(data.draw(st.lists(st.lists(st.booleans(), min_size=n_sensors, max_size=n_sensors),
                                       min_size=runs, max_size=runs)))
    came[:, sorted(dead)] = False   # (the dead send nothing)
    backup = np.array(data.draw(st.lists(st.integers(0, n_sensors - 1), min_size=runs, max_size=runs)))
    delivery.sends_final, delivery.backup = came, backup
    delivery.xhat_s = np.arange(runs * small.n, dtype=float).reshape(runs, small.n)
    delivery.u_prev = np.ones((runs, small.p))
    before = delivery.xhat_s.copy()
    xhat = np.random.default_rng(0).normal(size=(runs, n_sensors, small.n))
    s = law.sensor().copy()
    eta = law.state.eta.copy()
    got = delivery.center_reads(t, xhat, s)
    after = law.sensor()
    live = set(range(n_sensors)) - dead
    for r in range(runs):
        si, b = int(s[r]), int(backup[r])
        _, c = _read(xhat[r, si] if came[r, si] else MISSING, xhat[r, b] if came[r, b] else MISSING, si in dead,
                     False, b in live, si, b, backup_sensor(small, int(eta[r]), si, live), t)
        want = open_loop(before[r], [np.ones(small.p)], small.A, small.B) if c.xhat is None else c.xhat
        np.testing.assert_array_equal(got[r], want)
        reassigned = c.reassign[0] if c.reassign is not None else si
        assert int(after[r]) == reassigned, (r, c)

