"""What the center's certificate rests on (center/certificate.py, I25, I34): a tick is certified only when the center
has every x(k) up to it, every report its estimate rests on and, after it may have lost messages, every live
sensor's newest report number.  The certificate is fed messages as the bus would decode them; no Zenoh."""

from __future__ import annotations

import math

import numpy as np

from tasknet.agents.reports import STREAM
from tasknet.bus.codec import Message
from tasknet.bus.keys import Keys
from tasknet.center.certificate import ASK_AGAIN_S, CenterCertificate, Contiguous
from tasknet.model.law import CenterLaw

KEYS = Keys("k41")


def _cert(sc) -> CenterCertificate:
    return CenterCertificate(sc, CenterLaw(sc, 1, bound="tight").table, KEYS)


def _x(t: int, held_from: int | None = None) -> Message:
    return Message("x", t, None, None, False, {"x": np.zeros(3), **({} if held_from is None else {"h": held_from})})


def _bound(cert: CenterCertificate, t: int, source: tuple[int, int]) -> tuple[float, float]:
    """Tick t as the center has it: the bound, then the u it sent (every tick before t had one, from s fresh)."""
    while len(cert.realised.center) < t:
        k = len(cert.realised.center)
        cert.bound(k, 0, 5, (source[0], k))
        cert.sent_u(k, np.full(1, 0.01 * k))
    got = cert.bound(t, 0, 5, source)
    cert.sent_u(t, np.full(1, 0.01 * t))
    return got


def test_contiguous_numbers_out_of_order():
    seen = Contiguous(first=0)
    assert [seen.add(k) for k in (0, 2, 3, 2)] == [True, True, True, False]
    assert seen.through == 0 and seen.newest == 3 and seen.missing(5, 10) == [1, 4, 5]
    seen.add(1)
    assert seen.through == 3 and seen.missing(5, 1) == [4]


def test_every_x_up_to_the_tick_or_uncertified(small):
    cert = _cert(small)
    for t in range(4):
        cert.on_x(_x(t), t)
        assert math.isnan(_bound(cert, t, (1, t))[0])   # nothing differs from the nominal map: the law's own
    cert.on_x(_x(5), 5)                                 # x(4) never came: did the plant hold u(3)?
    assert _bound(cert, 5, (1, 5)) == (math.inf, math.inf)
    assert cert.lacking(5)[0] == ("x", 4) and KEYS.x(4) in cert.asks(5)
    cert.on_x(_x(4, held_from=2), 5)                    # asked again: it held u(2) at tick 3
    assert cert.lacking(5) == [("head", i) for i in range(1, 7)]   # (the jump: reports may be lost too)
    for i in range(1, 7):
        cert.on_head(_head(i))
    chi, phi = _bound(cert, 5, (1, 5))
    assert math.isfinite(chi) and math.isfinite(phi) and 3 in cert.held


def test_a_fault_whose_report_has_not_come_is_not_nominal(small):
    """The nominal shortcut comes after the completeness check: a final naming a report the center lacks."""
    cert = _cert(small)
    for t in range(3):
        cert.on_x(_x(t), t)
    q = 17 * STREAM + 1
    cert.on_final(Message("est", 2, 3, small.L, False, {"x": np.zeros(3), "c": [4, q, 1]}))
    cert.read(2, (2, 2))
    assert not cert.faulted() and cert.lacking(2) == [("dev", 4, 17, 1)]
    assert _bound(cert, 2, (2, 2)) == (math.inf, math.inf)
    assert cert.asks(2) == [KEYS.dev(4, q)]
    cert.on_report(Message("dev", q, 4, None, False, {"i": 4, "q": q, "s": 1, "m": False}))
    assert cert.lacking(2) == [] and cert.faulted()
    assert math.isfinite(_bound(cert, 2, (2, 2))[0])


def test_a_jump_in_x_asks_every_live_sensor_for_its_newest_report(small):
    cert = _cert(small)
    cert.live = lambda: {0, 1, 2, 3, 4}       # sensor 6 went before
    for t in range(3):
        cert.on_x(_x(t), t)
    cert.on_x(_x(9), 3)                       # the center's link lapsed: x(3..8) and maybe reports are gone
    assert cert.losses == 1 and cert.heads_wanted == {1, 2, 3, 4, 5}
    assert {KEYS.head(i) for i in range(1, 6)} <= set(cert.asks(3))
    for i in range(1, 6):
        q = 0 if i != 2 else 40 * STREAM + 3  # sensor 2 sent three reports the center never got
        cert.on_head(_head(i, q=q))
    assert cert.heads_wanted == set()
    assert [w for w in cert.lacking(3) if w[0] == "dev"] == [("dev", 2, 40, 3)]
    assert [k for k in cert.asks(3) if "/dev/" in k] == [KEYS.dev(2, 40 * STREAM + s) for s in (1, 2, 3)]


def _head(i: int, born: int = 0, q: int = 0) -> Message:
    return Message("head", None, i, None, False, {"i": i, "q": q, "s": 10, "b": born})


def test_a_sensor_restarted_since_a_loss_leaves_the_run_uncertified(small):
    """A sensor that has not answered is asked again, uncertified meanwhile (gone for good: to the end); one whose
    process began after the loss is a new incarnation: what the one before it reported meanwhile is lost."""
    cert = _cert(small)
    for t in range(13):
        cert.on_x(_x(t), t)
    cert.may_have_lost(10)
    for i in (1, 2, 3, 5):
        cert.on_head(_head(i))
    assert not cert.check_blind(11) and cert.lacking(11) == [("head", 4), ("head", 6)]
    assert _bound(cert, 11, (1, 11)) == (math.inf, math.inf)
    cert.on_head(_head(4, born=12))           # sensor 4 restarted at 12: its old incarnation's reports are lost
    cert.on_head(_head(6))
    assert cert.check_blind(12) and cert.blind_since == 12 and cert.blind == (4, 10)
    assert cert.lacking(12) == [] and _bound(cert, 12, (1, 12)) == (math.inf, math.inf)
    assert not cert.check_blind(13)           # (said once)


def test_realtime_asks_are_paced(small):
    cert = _cert(small)
    cert.on_x(_x(0), 0)
    cert.on_x(_x(3), 3)
    first = cert.asks_due(3, 100.0)
    assert KEYS.x(1) in first and KEYS.x(2) in first
    assert cert.asks_due(3, 100.0 + ASK_AGAIN_S / 2) == []
    assert set(cert.asks_due(3, 100.0 + ASK_AGAIN_S)) == set(first)
