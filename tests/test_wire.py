"""bus/wire.py's fixed layouts of est and y: what any msgpack reader reads, and what Codec.decode makes of them
read without msgpack -- the same as the general decoder, byte by byte mutated, or it defers to that decoder."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PAPER
from tasknet.bus import codec, wire
from tasknet.bus.codec import BadMessage
from tasknet.bus.keys import Keys
from tasknet.model.system import load_scenario

SC = load_scenario(PAPER)
KEYS = Keys("wire")
CODEC = codec.Codec(KEYS, SC.n, SC.p, [int(m) for m in SC.output_dims], SC.horizon, SC.L, SC.n_stages)
QUICK = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _outcome(decode, key: str, payload: bytes) -> tuple:
    """A decode's result as plain data: the message's ids and body, or the reason it was refused."""
    try:
        msg = decode(key, payload)
    except BadMessage as exc:
        return ("refused", str(exc))
    body = msg.body
    if msg.kind == "est" and not msg.lost:
        body = {"x": body["x"].tolist()}
    elif msg.kind == "y" and not msg.lost:
        body = {"y": body["y"].tolist(), "tick": body["tick"]}
    return (msg.kind, msg.t, msg.i, msg.l, msg.hello, msg.lost, body)


def _general(key: str, payload: bytes) -> codec.Message:
    return CODEC._decode(key, payload)   # parses the key and unpacks the map: no fixed-layout reading


def test_est_in_its_layout_is_the_schemas_map():
    x = np.array([0.25, -3.5])
    payload = codec.est_msg(4, 17, 1, x)
    assert len(payload) == wire.EST_HEAD.size + 16
    assert msgpack.unpackb(payload) == {"v": 1, "k": "est", "i": 4, "t": 17, "l": 1, "x": x.astype("<f8").tobytes()}
    assert CODEC._fixed(KEYS.est(4, 17, 1), payload) is not None   # read without msgpack
    assert _outcome(CODEC.decode, KEYS.est(4, 17, 1), payload) == \
        ("est", 17, 4, 1, False, False, {"x": [0.25, -3.5]})


def test_y_in_its_layout_is_the_schemas_map_and_carries_tick_t():
    m = int(SC.output_dims[1])
    y = np.arange(m, dtype=float) + 0.5
    payload = codec.y_msg(2, 8, y, [1, 6, 2, 3], 12.5, held=True)
    assert msgpack.unpackb(payload) == {"v": 1, "k": "y", "i": 2, "t": 8, "d": [1, 6, 2, 3], "h": True, "t0": 12.5,
                                        "y": y.astype("<f8").tobytes()}
    assert CODEC._fixed(KEYS.y(2, 8), payload) is not None
    tick = {"eta": 1, "t_eta": 6, "s": 2, "s_next": 3, "t0": 12.5, "held": True}
    assert _outcome(CODEC.decode, KEYS.y(2, 8), payload) == ("y", 8, 2, None, False, False,
                                                             {"y": y.tolist(), "tick": tick})


def test_what_has_no_fixed_layout_is_packed_the_general_way():
    # no decision (the plant held u and had none), three ints, a float among them, a vector too long for bin8
    for payload in (codec.y_msg(2, 8, np.zeros(1)), codec.y_msg(2, 8, np.zeros(1), [1, 6, 2]),
                    codec.y_msg(2, 8, np.zeros(1), [1, 6, 2, 3.0]), codec.est_msg(1, 2, 0, np.zeros(wire.VECTOR_MAX + 1))):
        assert wire.read_y(payload) is None and wire.read_est(payload, SC.n) is None
        assert isinstance(msgpack.unpackb(payload), dict)
    assert CODEC.decode(KEYS.y(2, 8), codec.y_msg(2, 8, np.zeros(1))).body["tick"] is None


@pytest.mark.parametrize("case", ["est", "y"])
@QUICK
@given(data=st.data())
def test_a_valid_message_decodes_as_the_general_decoder_decodes_it(case, data):
    i = data.draw(st.integers(1, SC.n_sensors))
    t = data.draw(st.integers(0, SC.horizon + 1))
    if case == "est":
        l = data.draw(st.integers(0, SC.L))
        key, payload = KEYS.est(i, t, l), codec.est_msg(i, t, l, np.array(data.draw(st.lists(FINITE, min_size=SC.n,
                                                                                               max_size=SC.n))))
    else:
        m = int(SC.output_dims[i - 1])
        decision = [data.draw(st.integers(0, SC.n_stages)), data.draw(st.integers(0, SC.horizon)),
                    data.draw(st.integers(1, SC.n_sensors)), data.draw(st.integers(1, SC.n_sensors))]
        key = KEYS.y(i, t)
        payload = codec.y_msg(i, t, np.array(data.draw(st.lists(FINITE, min_size=m, max_size=m))), decision,
                              data.draw(st.floats(0, 1e10)), data.draw(st.booleans()))
    assert CODEC._fixed(key, payload) is not None
    assert _outcome(CODEC.decode, key, payload) == _outcome(_general, key, payload)


@pytest.mark.parametrize("case", ["est", "y"])
@QUICK
@given(data=st.data())
def test_a_mutated_message_is_refused_or_read_exactly_as_the_general_decoder_reads_it(case, data):
    """Bytes replaced or cut, the key changed: the fixed-layout reading never accepts what the general
    decoder refuses, nor reads anything differently."""
    m = int(SC.output_dims[2])
    if case == "est":
        key, payload = KEYS.est(3, 40, 0), codec.est_msg(3, 40, 0, np.array([1.5, -2.0]))
    else:
        key, payload = KEYS.y(3, 40), codec.y_msg(3, 40, np.ones(m), [1, 30, 3, 4], 0.0, False)
    raw = bytearray(payload)
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    mutated = bytes(raw)
    key = data.draw(st.sampled_from([key, KEYS.est(3, 41, 0), KEYS.y(3, 41), KEYS.est(2, 40, 0), KEYS.y(4, 40)]))
    assert _outcome(CODEC.decode, key, mutated) == _outcome(_general, key, mutated)


def test_bad_values_in_the_layout_are_refused_with_the_general_reason():
    cases = [(KEYS.est(3, 5, 0), codec.est_msg(3, 5, 0, np.array([np.nan, 0.0])), "x not finite"),
             (KEYS.est(99, 5, 0), codec.est_msg(99, 5, 0, np.zeros(2)), "unknown sensor 99"),
             (KEYS.est(3, 5, 7), codec.est_msg(3, 5, 7, np.zeros(2)), "bad consensus round"),
             (KEYS.est(3, 5, 0), codec.est_msg(3, 5, 0, np.zeros(3)), "x must be 2 float64"),
             (KEYS.est(3, 6, 0), codec.est_msg(3, 5, 0, np.zeros(2)), "tick in payload does not match key"),
             (KEYS.y(3, 5), codec.y_msg(3, 5, np.zeros(int(SC.output_dims[2])), [0, 0, 1, 99]),
              "s_next names no sensor"),
             (KEYS.y(3, 5), codec.y_msg(3, 5, np.zeros(int(SC.output_dims[2])), [0, 0, 1, 1], -1.0), "t0")]
    for key, payload, reason in cases:
        assert payload.startswith((wire.EST_OPEN, wire.Y_OPEN))   # written in the fixed layout, refused on reading
        with pytest.raises(BadMessage, match=reason):
            CODEC.decode(key, payload)


def test_reports_cones_and_held_u_are_checked():
    """The certificate's messages (agents/reports.py, center/certificate.py): what is well formed decodes, the rest is
    refused with a reason (never a crash)."""
    good = codec.dev_msg(3, 2, 100, [[2, 4]], False, [1, 837])
    msg = CODEC.decode(KEYS.dev(3, 2), good)
    assert (msg.kind, msg.i, msg.t, msg.body["P"], msg.body["tk"], msg.body["m"]) == ("dev", 3, 2, [[2, 4]], [1, 837],
                                                                                     False)
    assert CODEC.decode(KEYS.dev(3, 3), codec.dev_msg(3, 3, 5, None, True, None, seed="initial")).body["seed"] == \
        "initial"
    bad = {
        KEYS.dev(3, 2): [codec.dev_msg(4, 2, 100, None, True, None),          # sender is not the key's
                         codec.dev_msg(3, 5, 100, None, True, None),          # q is not the key's
                         codec.dev_msg(3, 2, 10**6, None, True, None),        # no such step
                         codec.dev_msg(3, 2, 100, [[2], [4]], True, None),    # two rounds, L = 1
                         codec.dev_msg(3, 2, 100, [[0]], True, None),         # no sensor 0
                         codec.dev_msg(3, 2, 100, None, True, [1]),           # tk of one int
                         codec.dev_msg(3, 2, 100, None, True, None, seed="x"),
                         codec.dev_msg(3, 2, 100, None, True, None, first=101),
                         codec.pack("dev", i=3, q=2, s=100, m="yes")],
        KEYS.dev(3, 0): [codec.dev_msg(3, 0, 100, None, True, None)],         # reports are numbered from 1
        KEYS.est(4, 17, 1): [codec.est_msg(4, 17, 1, np.zeros(2), [3, 1]),    # not triples
                             codec.est_msg(4, 17, 1, np.zeros(2), [31, 1, 5]),  # no sensor 31
                             codec.est_msg(4, 17, 1, np.zeros(2), [3, 0, 5]),   # report 0
                             codec.pack("est", i=4, t=17, l=1, x=codec.vec(np.zeros(2)), q=-1)],
        KEYS.x(9): [codec.x_msg(9, np.zeros(2), 8), codec.x_msg(9, np.zeros(2), -2)],
    }
    for key, payloads in bad.items():
        for payload in payloads:
            with pytest.raises(BadMessage):
                CODEC.decode(key, payload)
    # a cone names each incarnation's stream of reports: every sensor restarted once is twice N entries
    two_each = [v for i in range(1, SC.n_sensors + 1) for stream in (7, 8) for v in (i, stream * 10_000 + 1, 16)]
    assert CODEC.decode(KEYS.est(4, 17, 1), codec.est_msg(4, 17, 1, np.zeros(2), two_each)).body["c"] == two_each
    est = CODEC.decode(KEYS.est(4, 17, 1), codec.est_msg(4, 17, 1, np.array([1.0, 2.0]), [3, 1, 16], 2))
    assert est.body["c"] == [3, 1, 16] and est.body["q"] == 2 and est.body["x"].tolist() == [1.0, 2.0]
    assert wire.read_est(codec.est_msg(4, 17, 1, np.zeros(2), [3, 1, 16]), 2) is None   # (not the fixed layout)
    assert CODEC.decode(KEYS.x(9), codec.x_msg(9, np.zeros(2), 3)).body["h"] == 3
    assert CODEC.decode(KEYS.x(9), codec.x_msg(9, np.zeros(2), -1)).body["h"] == -1
