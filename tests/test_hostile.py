"""Hostile input on the bus: every role stays up, counts and logs each drop, and the result is unchanged."""

from __future__ import annotations

import json
import math
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh

from cluster_helpers import assert_matches_engine, run_beside, start_up, summary, wait_for_run_file, wait_for_tick
from conftest import SMALL
from tasknet.bus import codec
from tasknet.bus.keys import Keys
from tasknet.bus.session import zenoh_config
from tasknet.model.system import load_scenario

pytestmark = pytest.mark.cluster
SPRAY_PAUSE_S = 0.2   # between rounds of ~650 garbage messages: thousands dropped by every role (at 0.02 s: 150 s a run)


def _payloads(t: int, i: int, horizon: int) -> list[bytes]:
    """Everything a role must refuse, for a message that would otherwise be read at tick t."""
    nan3 = np.array([math.nan, 0.0, 1.0])
    inf3 = np.array([math.inf, 0.0, 1.0])
    return [
        b"\x00\xffgarbage",                                               # not msgpack
        msgpack.packb([1, 2, 3]),                                          # not a map
        msgpack.packb({"v": 2, "k": "y", "i": i, "t": t}),                 # unknown version
        msgpack.packb({"v": 1, "k": "y", "i": i}),                         # fields missing
        codec.pack("y", i=i, t=t, y=codec.vec(np.zeros(5))),               # wrong dimension
        codec.pack("y", i=i, t=t, y=codec.vec(np.array([math.nan]))),      # NaN
        codec.est_msg(i, t, 0, nan3), codec.est_msg(i, t, 0, inf3),        # NaN / inf iterates
        codec.est_msg(i, t, 0, np.zeros(7)),                               # wrong dimension
        codec.est_msg(99, t, 0, np.zeros(3)),                              # unknown sensor id
        codec.est_msg(i, t, 7, np.zeros(3)),                               # no such round
        codec.u_msg(t, np.array([math.inf]), False), codec.u_msg(t, np.zeros(4), False),
        codec.tick_msg(t, 9, 0, 1, 1, False), codec.tick_msg(t, 0, 0, 99, 1, False),
        codec.y_msg(i, t, np.zeros(1), [9, 0, 1, 1]), codec.y_msg(i, t, np.zeros(1), [0, 0, 1]),   # bad tick(t)
        codec.y_msg(i, t, np.zeros(1), [0, 0, 1, 1], t0=-1.0), codec.u_msg(t, np.zeros(1), False, (0, 0, 0, 1)),
        codec.x_msg(t, nan3),
        codec.est_msg(i, horizon + 50, 0, np.zeros(3)),                    # far future (key says t)
        codec.pack("status", t=t, eta=0, s=1),
        codec.dev_msg(i, 1, horizon + 9, None, True, None), codec.pack("dev", i=i, q=1, s=t, m=1),   # bad reports
        codec.est_msg(i, t, 0, np.zeros(2), [i, 0, t]),                    # a cone naming report 0
    ]


def _spray(session: zenoh.Session, keys: Keys, sc, stop: threading.Event, sent: list[int]) -> None:
    horizon = sc.horizon
    t = 30
    while not stop.is_set():
        for i in range(1, sc.n_sensors + 1):
            targets = [keys.y(i, t), keys.est(i, t, 0), keys.est(i, t, sc.L), keys.est(i, t + 1, 1)]
            for key in targets:
                for payload in _payloads(t, i, horizon):
                    session.put(key, payload)
                    sent[0] += 1
        for key in (keys.u(t), keys.tick(t), keys.x(t), keys.status(t), keys.u("start"), keys.dev(1, 1)):
            for payload in _payloads(t, 1, horizon):
                session.put(key, payload)
                sent[0] += 1
        # far past and far future ticks in valid-looking keys, and ids nobody has
        for key in (keys.y(1, 10**8), keys.tick(10**8), keys.est(1, 10**8, 0), keys.y(99, t), keys.est(99, t, 0)):
            session.put(key, codec.tick_msg(0, 0, 0, 1, 1, True))
            sent[0] += 1
        t = min(t + 7, horizon - 1)
        time.sleep(SPRAY_PAUSE_S)


def test_garbage_on_every_key_changes_nothing(tmp_path):
    """The codec's own defence, so --insecure: with access control on, an outsider cannot even connect
    (tests/test_security.py), and a role's garbage reaches only the keys it may use."""
    long = tmp_path / "long.toml"
    long.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [400, 300]"))
    sc = load_scenario(long)
    out = tmp_path / "run"
    proc = start_up(long, out, "--no-rerun", "--run", "1", "--insecure")
    info = wait_for_run_file(out)
    keys = Keys(info["run_id"])
    session = zenoh.open(zenoh_config("client", connect=[info["endpoint"]]))
    wait_for_tick(out, 20)
    code, stderr, sent = run_beside(proc, lambda stop, sent: _spray(session, keys, sc, stop, sent), (session,))
    assert code == 0, stderr
    assert sent > 1000
    s = summary(out)
    assert set(s["exit_codes"].values()) == {0}
    assert_matches_engine(out, sc, run=1)
    msgs = s["messages"]
    for role in ["plant", "center", "recorder"] + [f"sensor-{i}" for i in range(1, sc.n_sensors + 1)]:
        assert msgs[role]["dropped_invalid"] > 0, (role, msgs[role])
    for name in ["plant", "center", "sensor-3"]:
        assert "dropped invalid message" in (out / "logs" / f"{name}.log").read_text()
    print(json.dumps({k: v["dropped_invalid"] for k, v in msgs.items()}))
