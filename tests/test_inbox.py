"""agents/inbox.Inbox's waiting rules, fed decoded messages directly (no session: the rules are pure logic)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from tasknet.agents import inbox
from tasknet.agents.inbox import Inbox
from tasknet.bus.clock import Clock
from tasknet.bus.codec import Message
from tasknet.bus.counters import Counters
from tasknet.bus.keys import Keys
from tasknet.bus.session import StopFlag
from waiting import until


def make_inbox(small) -> Inbox:
    counters = Counters()
    rt = SimpleNamespace(sc=small, counters=counters, count_iterate=counters.iterate_from,
                         clock=Clock(None, 10.0), event=lambda *a, **k: None,
                         role="sensor/3", stop=StopFlag(install=False), keys=Keys("t"))
    return Inbox(rt, [2, 4], {"sensor/2", "sensor/4"}, syncing=False)


def est(j: int, t: int, l: int) -> Message:
    return Message("est", t, j, l, False, {"x": np.zeros(3)})


def test_a_later_iterate_from_a_neighbour_means_an_earlier_missing_one_is_not_coming(small, monkeypatch):
    monkeypatch.setattr(inbox, "OVERTAKEN_GRACE_S", 0.0)   # (realtime's rule; lock-step's grace below)
    box = make_inbox(small)
    box.advance(4)
    for msg in (est(2, 5, 0), est(4, 5, 0)):
        box.on_message(msg)
    assert not box.overtaken(2, 5, 0) and not box.overtaken(2, 5, 1)
    box.on_message(est(2, 1000, 0))         # far beyond where a neighbour can be: dropped, proves nothing
    assert not box.overtaken(2, 5, 1) and box.rt.counters.late == 1
    box.on_message(est(2, 6, 0))            # sensor 2's (5, 1) never came: its (6, 0) is here
    assert box.overtaken(2, 5, 1) and not box.overtaken(2, 6, 0)
    assert not box.overtaken(4, 5, 1)       # sensor 4 is still waited for
    box.on_message(est(4, 5, small.L))      # its final (to the center) comes after all its rounds of tick 5
    assert box.overtaken(4, 5, small.L - 1)
    assert box.expected(2, 5) and box.expected(4, 5)   # membership is another matter: both are in the run


TICK = {"eta": 0, "t_eta": 0, "s": 1, "s_next": 2, "t0": 0.0, "held": False}


def y(t: int, tick: dict | None = TICK) -> Message:
    """y_3(t) as the plant sends it: with tick(t), the center's decision (None: none had come)."""
    return Message("y", t, 3, None, False, {"y": np.zeros(1), "tick": tick})


def test_inputs_are_there_or_known_not_to_come(small, monkeypatch):
    monkeypatch.setattr(inbox, "OVERTAKEN_GRACE_S", 0.0)
    box = make_inbox(small)
    box.advance(4)
    assert not box.inputs(4)                # nothing yet
    box.on_message(y(5))
    assert box.inputs(4)                    # y(4) is not coming: the plant's y(5) is here
    assert box.inputs(5) and box.ticks[5] == TICK   # y(5) brought tick(5)
    assert 4 not in box.y and 4 not in box.ticks


def test_a_y_without_the_centers_decision_is_a_missing_tick_not_one_to_wait_for(small):
    box = make_inbox(small)
    box.advance(4)
    box.on_message(y(4, tick=None))         # (a plant that never had a decision to relay)
    assert box.inputs(4) and box.ticks[4] is None and box.y[4] is not None
    box.on_message(y(4))
    assert box.rt.counters.duplicate == 1 and box.ticks[4] is None


def test_only_the_end_of_the_run_comes_as_a_tick_message(small):
    box = make_inbox(small)
    box.advance(4)
    box.on_message(Message("tick", 9, None, None, False, {**TICK, "done": True}))
    assert box.done_at == 9 and box.newest == 9 and not box.ticks
    box.advance(8)
    assert box.finished()


def test_the_realtime_release_tick_starts_the_clock_and_does_not_end_the_run(small):
    """tick(0), not done, is how the center announces t0 ahead of it (the sensors' warm-up, bus/clock.py)."""
    box = make_inbox(small)
    box.rt.clock = Clock(0.015, 10.0)
    t0 = time.time() + 0.5
    box.on_message(Message("tick", 0, None, None, False, {**TICK, "done": False, "t0": t0}))
    assert box.rt.clock.started and box.rt.clock.t0 == t0
    assert box.done_at is None and not box.finished() and 0 not in box.ticks   # (tick 0 comes with y(0))


def test_the_inputs_still_missing_are_named_by_key_for_recovery(small):
    box = make_inbox(small)
    assert box.inputs_keys(0) == ["tasknet/t/plant/3/y/0"]
    box.on_message(y(0))
    assert box.inputs_keys(0) == []


def test_in_lockstep_an_overtaken_message_is_waited_for_a_grace_as_it_is_asked_again(small, monkeypatch):
    monkeypatch.setattr(inbox, "OVERTAKEN_GRACE_S", 0.2)
    box = make_inbox(small)
    box.advance(4)
    box.on_message(y(5))
    assert not box.inputs(4) and box.inputs_keys(4) == ["tasknet/t/plant/3/y/4"]   # it may still come
    assert until(lambda: box.inputs(4), 2.0) and box.inputs_keys(4) == []          # it did not: given up


def test_a_neighbour_in_sync_that_is_behind_is_readmitted_and_waited_for(small):
    """Chaos seeds 1 and 4: a sensor that had left out a slower neighbour never took it back (its iterates
    were always for steps already done), ran its local filter alone and diverged."""
    box = make_inbox(small)
    box.advance(40)
    box.alive.discard("sensor/2")
    assert not box.expected(2, 41)            # gone: left out
    box.on_message(est(2, 38, 0))             # an iterate while it is gone readmits nothing
    assert box.admitted[2] is None
    box.alive.add("sensor/2")                 # back and in sync, three steps behind this one
    box.on_message(est(2, 38, 0))
    assert box.admitted[2] == 41 and box.expected(2, 41)   # waited for from the step under way
    box.alive.discard("sensor/4")
    assert not box.expected(4, 41)
    box.alive.add("sensor/4")
    box.on_message(est(4, 40 - inbox.AHEAD, 0))   # too far behind: it resynchronises first
    assert box.admitted[4] is None


def test_the_stop_flag_takes_no_lock_in_its_handler():
    """A second signal runs the handler again inside the first one; with a lock there (threading.Event) a
    router killed with its launcher deadlocked in nested set() calls.  Here the nested call returns."""
    flag = StopFlag(install=False)
    assert flag.wait(0.01) is False and not flag.is_set()
    nested: list[int] = []

    def again() -> None:   # as if the next SIGTERM came while the handler runs
        if not nested:
            nested.append(1)
            flag._handle(15, None)

    flag.wakers.append(again)
    flag._handle(15, None)
    assert flag.is_set() and flag.wait(5.0) is True and nested == [1] and flag.signal == 15
