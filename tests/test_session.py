"""bus/session.BusNode on real Zenoh sessions: liveliness changes keep their place among the data."""

from __future__ import annotations

import signal
import time

import pytest

from tasknet.bus.keys import Keys
from tasknet.bus.runtime import EXPRESS_S, RoleOptions, RoleRuntime
from tasknet.bus.session import WAKE, BusNode
from tasknet.deploy.launch.rerun_server import free_port
from waiting import delivered, next_item, until


def test_a_node_s_last_messages_come_before_its_going():
    keys = Keys("order")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    node = BusNode(keys, "sensor/4", mode="peer", listen=[endpoint])
    alive: set[str] = set()
    node.watch(keys.alive_all(), lambda key, up: (alive.add if up else alive.discard)(keys.role_of_token(key)))
    node.subscribe(keys.est_of(1, 1))
    try:
        other = BusNode(keys, "sensor/1", mode="peer", connect=[endpoint])
        other.token(keys.alive("sensor/1"))
        deadline = time.monotonic() + 10
        while "sensor/1" not in alive and time.monotonic() < deadline:
            node.get(0.05)
        assert "sensor/1" in alive
        for t in range(5):   # its last iterates, then it leaves while this node is busy elsewhere
            other.put(keys.est(1, t + 1, 0), b"x")
        other.close()        # its token goes after the puts (BusNode.close lets them leave first)
        assert until(lambda: len(node.mailbox.samples) == 6)   # everything has arrived and waits in the inbox
        seen = []
        while (item := node.get(0.2)) is not None:
            seen.append((item[0] == WAKE, "sensor/1" in alive))
        # every iterate is handled while sensor 1 still counts as alive; its going comes after them
        assert seen == [(False, True)] * 5 + [(True, False)]
    finally:
        node.close()


@pytest.mark.wallclock
def test_what_was_missed_is_asked_again_and_a_spare_reply_is_dropped():
    """bus/recovery.py: a node answers from its recent puts; a reply whose original came first is spare."""
    keys = Keys("recover")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sender = BusNode(keys, "plant", mode="peer", listen=[endpoint])
    sender.serve(keys.outputs("plant"))
    receiver = BusNode(keys, "sensor/1", mode="peer", connect=[endpoint])
    try:
        receiver.subscribe(keys.y_of(1))
        assert delivered(lambda n: sender.put(keys.y(1, 0), n), receiver.get)
        sender.put(keys.y(2, 7), b"y7")        # not subscribed to (sensor 2's): never sent, kept by the sender
        sender.put(keys.y(1, 8), b"y8")        # the original arrives
        assert next_item(receiver.get) == (keys.y(1, 8), b"y8")
        receiver.ask(keys.y(2, 7))              # asked again, answered from the sender's recent puts
        got = [item for _ in range(5) if (item := receiver.get(0.3)) is not None]
        assert got == [(keys.y(2, 7), b"y7")] and receiver.recovered == 1
        sender.put(keys.y(1, 9), b"y9")         # in flight while it is asked for: the original comes first,
        receiver.ask(keys.y(1, 9))              # and the reply is spare (neither late nor a duplicate)
        got = [item for _ in range(5) if (item := receiver.get(0.3)) is not None]
        assert got == [(keys.y(1, 9), b"y9")]
        assert (receiver.recovered, receiver.recovered_spare) == (1, 1)
    finally:
        receiver.close()
        sender.close()


@pytest.mark.wallclock
def test_a_slow_cluster_asks_again_later():
    """bus/recovery.AskDelay: 0.5 s while waits are short; RECOVER_WAITS times the usual wait when a tick
    takes seconds (N = 300 on 2 cores), never more than RECOVER_AFTER_MAX_S."""
    from tasknet.bus.recovery import RECOVER_AFTER_MAX_S, RECOVER_AFTER_S, RECOVER_WAITS, AskDelay

    delay = AskDelay()
    assert delay.seconds() == RECOVER_AFTER_S
    for _ in range(200):
        delay.waited(0.005)            # N = 30: waits of milliseconds
    assert delay.seconds() == RECOVER_AFTER_S
    for _ in range(200):
        delay.waited(0.4)              # N = 300 in a slow hour
    assert abs(delay.seconds() - RECOVER_WAITS * 0.4) < 0.01
    for _ in range(200):
        delay.waited(60.0)             # a frozen plant: a wait counts as at most the cap
    assert delay.seconds() == RECOVER_AFTER_MAX_S
    for _ in range(200):
        delay.waited(0.0)              # fast again: back to the floor
    assert delay.seconds() == RECOVER_AFTER_S


@pytest.mark.wallclock
def test_the_express_lane_takes_only_what_the_wait_expects_and_stops_at_anything_else():
    """BusNode.take_expected: the expected samples at the head of the mailbox, in arrival order; the first other
    sample (data or a token) stops it and stays at the head for get(), which sees it as before."""
    keys = Keys("express")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    node = BusNode(keys, "sensor/4", mode="peer", listen=[endpoint])
    alive: set[str] = set()
    node.watch(keys.alive("sensor/1"), lambda key, up: (alive.add if up else alive.discard)(keys.role_of_token(key)))
    node.subscribe(keys.est_of(1, 1))
    node.subscribe(keys.est_of(2, 1))
    other = BusNode(keys, "sensor/1", mode="peer", connect=[endpoint])
    try:
        other.token(keys.alive("sensor/1"))
        deadline = time.monotonic() + 10
        while "sensor/1" not in alive and time.monotonic() < deadline:
            node.get(0.05)
        assert "sensor/1" in alive
        for j in (1, 2):
            assert delivered(lambda n, j=j: other.put(keys.est(j, 0, 0), n), node.get)
        want = {keys.est(1, 5, 0): 1, keys.est(2, 5, 0): 2}
        other.put(keys.est(1, 5, 0), b"a")
        other.put(keys.est(1, 6, 0), b"b")     # from ahead: not expected
        other.put(keys.est(2, 5, 0), b"c")
        assert node.take_expected(want, 2, 5.0) == [(keys.est(1, 5, 0), b"a")]
        assert next_item(node.get, 1.0) == (keys.est(1, 6, 0), b"b")   # left at the head, in order
        assert node.take_expected(want, 1, 5.0) == [(keys.est(2, 5, 0), b"c")]
        # nothing comes: it gives up after its timeout, and a token's going is not taken either
        started = time.monotonic()
        assert node.take_expected(want, 1, 0.2) == []
        assert 0.15 <= time.monotonic() - started < 2.0
        other.close()
        assert node.take_expected(want, 1, 5.0) == []
        assert node.get(1.0) == (WAKE, b"") and "sensor/1" not in alive
    finally:
        other.close()
        node.close()


@pytest.mark.wallclock
def test_the_express_lane_is_open_in_realtime_and_keeps_the_wait_s_own_deadline(small):
    """RoleRuntime.take_expected in realtime: what came is taken by key, and with nothing coming it gives up at
    the wait's wall-clock deadline (a tick's or a round's), not after EXPRESS_S."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGCONT)}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rt = RoleRuntime(small, RoleOptions("rtexpress", connect=[], mode="peer", listen=[endpoint], period_s=0.05),
                     "sensor/4")
    keys = rt.keys
    other = BusNode(keys, "sensor/1", mode="peer", connect=[endpoint])
    try:
        rt.node.subscribe(keys.est_of(1, small.L))
        alive = rt.tokens.alive({"sensor/1"})
        other.token(keys.alive("sensor/1"))
        deadline = time.monotonic() + 10
        while "sensor/1" not in alive and time.monotonic() < deadline:
            rt.receive(0.05)
        assert "sensor/1" in alive
        settled = time.monotonic() + 0.3   # (declarations spread; whatever else was on its way is taken)
        while time.monotonic() < settled:
            rt.receive(0.05)
        rt.release()
        rt.clock.start(time.time())
        assert rt.clock.realtime and rt.express()
        other.put(keys.est(1, 5, 0), b"a")
        assert until(lambda: rt.node.mailbox.samples)
        rt.health._at = time.monotonic()   # (its next report half a second off: not what ends the lane)
        assert rt.take_expected({keys.est(1, 5, 0): 1}, 1, rt.clock.timeout(20)) == [(keys.est(1, 5, 0), b"a")]
        for _ in range(3):   # (the wake-ups that sample left: any wake-up ends the lane at once, as a signal's does)
            assert rt.receive(0.0) is None
        ends_in = rt.clock.timeout(rt.clock.current_tick() + 2)   # 50-100 ms
        started = time.monotonic()
        assert rt.take_expected({keys.est(1, 6, 0): 1}, 1, ends_in) == []
        assert ends_in - 0.01 <= time.monotonic() - started < min(EXPRESS_S, ends_in + 0.1)
    finally:
        other.close()
        rt.close()
        for sig, handler in saved.items():
            signal.signal(sig, handler)


def test_a_node_whose_waits_end_only_by_asking_declares_its_subscriptions_anew():
    """bus/runtime.note_asked: after a host's partition and return, a far router was seen to route none of some
    sensors' inputs, which came only as replies to asking again (and the ask delay, fed those waits, grew 25 % a tick
    to 5 s).  Such waits no longer feed the ask delay, and five in a row re-declare the subscriptions, which must
    deliver as before."""
    from types import SimpleNamespace

    from tasknet.bus.recovery import RECOVER_AFTER_S, AskDelay
    from tasknet.bus.runtime import RESUBSCRIBE_AFTER

    keys = Keys("resub")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sender = BusNode(keys, "plant", mode="peer", listen=[endpoint])
    receiver = BusNode(keys, "sensor/1", mode="peer", connect=[endpoint])
    try:
        receiver.subscribe(keys.y_of(1))
        assert delivered(lambda n: sender.put(keys.y(1, 0), n), receiver.get)
        rt = SimpleNamespace(node=receiver, _asked_waits=0, role="sensor/1",
                             log=__import__("logging").getLogger("test"), ask_delay=AskDelay())
        for _ in range(RESUBSCRIBE_AFTER - 1):
            RoleRuntime.note_asked(rt, True)
        assert receiver.resubscribed == 0
        RoleRuntime.note_asked(rt, True)
        assert receiver.resubscribed == 1 and rt._asked_waits == 0
        assert delivered(lambda n: sender.put(keys.y(1, 3), n), receiver.get)   # (the new declaration delivers)
        assert rt.ask_delay.seconds() == RECOVER_AFTER_S
    finally:
        receiver.close()
        sender.close()
