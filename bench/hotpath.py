"""The Python cost of one tick of each role, with Zenoh replaced by a replay (`make bench`, section hotpath).

The cluster on 2 cores is CPU-bound (README, "Performance"): every microsecond a role's main loop
spends per tick is paid 32 times a tick, and the plant's and the center's lie on the tick's critical
path.  Here one role runs its real main loop (agents/, center/, plant/, bus/runtime.py, bus/session.Node)
in this process against a fake session that answers each put at once with what the rest of the
cluster would send (a sensor's neighbours' iterates and y(t+1) with tick(t+1); the plant's u(t); the
center's x(t) and final estimates), so nothing waits and what is timed is the role's own work:
decoding, bookkeeping, maths, records.  A benchmark, never a test: the real bus is in tests/.

    python bench/hotpath.py [--ticks 3000] [--role sensor|plant|center|all] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import json
import pstats
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasknet import native  # noqa: E402

native.install()   # measured as the roles run it: the compiled hot path, while fresh

from tasknet.bus import codec  # noqa: E402
from tasknet.bus import session as bus_session  # noqa: E402
from tasknet.bus.clock import beacon_at  # noqa: E402
from tasknet.bus.keys import HELLO, Keys, role_name  # noqa: E402
from tasknet.bus.runtime import RoleOptions  # noqa: E402
from tasknet.model.graph import neighbours  # noqa: E402
from tasknet.model.system import Scenario, load_scenario  # noqa: E402

RUN_ID = "hotpath"
SENSOR = 7   # the sensor whose loop is timed (not s(t): it sends no final)
PUT = zenoh.SampleKind.PUT


class _Sample:
    __slots__ = ("key_expr", "payload", "kind")

    def __init__(self, key: str, payload: bytes = b"") -> None:
        self.key_expr, self.payload, self.kind = key, zenoh.ZBytes(payload), PUT


class _Declared:
    def undeclare(self) -> None:
        pass


class _Info:
    def zid(self) -> str:
        return "0"

    def peers_zid(self) -> list[str]:
        return []


def _matches(pattern: str, key: str) -> bool:
    return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))


class FakeSession:
    """What zenoh.open returns here: one role's subscriptions and tokens; its puts answered by `world`."""

    world: Callable[[FakeSession, str, bytes], None] = staticmethod(lambda s, k, p: None)
    tokens: list[str] = []   # the other roles' liveliness tokens (alive/..., ready/...)

    def __init__(self) -> None:
        self.deliver: Callable[[object], None] | None = None
        self.watchers: list[tuple[str, Callable[[object], None]]] = []
        self.own_tokens: list[str] = []
        self.info = _Info()
        self.state: dict = {}

    # data
    def declare_subscriber(self, pattern: str, handler: object) -> _Declared:
        self.deliver = handler.callback   # every subscription feeds the one mailbox
        return _Declared()

    def declare_queryable(self, pattern: str, handler: object) -> _Declared:
        return _Declared()

    def get(self, *args: object, **kwargs: object) -> None:
        pass

    def put(self, key: str, payload: bytes, **kwargs: object) -> None:
        type(self).world(self, key, payload)

    def send(self, key: str, payload: bytes) -> None:
        self.deliver(_Sample(key, payload))

    # liveliness
    def liveliness(self) -> FakeSession:
        return self

    def declare_token(self, key: str) -> _Declared:
        self.own_tokens.append(key)
        for pattern, alert in self.watchers:
            if _matches(pattern, key):
                alert(_Sample(key))
        return _Declared()

    def close(self) -> None:
        pass


def _liveliness_subscriber(s: FakeSession, pattern: str, handler: object, history: bool = False) -> _Declared:
    s.watchers.append((pattern, handler.callback))
    for key in FakeSession.tokens + s.own_tokens:
        if _matches(pattern, key):
            handler.callback(_Sample(key))
    return _Declared()


class _Liveliness:
    def __init__(self, s: FakeSession) -> None:
        self.s = s

    def declare_subscriber(self, pattern: str, handler: object, history: bool = False) -> _Declared:
        return _liveliness_subscriber(self.s, pattern, handler, history)

    def declare_token(self, key: str) -> _Declared:
        return self.s.declare_token(key)


FakeSession.liveliness = lambda self: _Liveliness(self)


def _tick_of(key: str) -> int | None:
    last = key.rsplit("/", 1)[1]
    return int(last) if last.isdigit() else None


def _world_sensor(sc: Scenario, keys: Keys, ticks: int) -> Callable:
    """Sensor SENSOR's neighbours, plant and center: each of its iterates answered at once."""
    nbrs = [int(j) + 1 for j in neighbours(sc.adjacency)[SENSOR - 1]]
    x = np.linspace(0.1, 0.4, sc.n)
    y = sc.C[SENSOR - 1] @ x
    own = keys.est(SENSOR, "", 0).rsplit("/", 2)[0] + "/"

    def inputs(s: FakeSession, t: int) -> None:
        s.send(keys.y(SENSOR, t), codec.y_msg(SENSOR, t, y, [0, 0, 1, 2]))   # with tick(t), as the plant relays it
        if t >= ticks - 1:
            s.send(keys.tick(t), codec.tick_msg(t, 0, 0, 1, 2, True))

    def world(s: FakeSession, key: str, payload: bytes) -> None:
        if key.startswith(own) and key.endswith("/0"):
            if HELLO in key:
                if not s.state.get("started"):
                    s.state["started"] = True
                    inputs(s, 0)
                return
            t1 = int(key.split("/")[-2])
            for j in nbrs:
                s.send(keys.est(j, t1, 0), codec.est_msg(j, t1, 0, x))
            inputs(s, t1)
    FakeSession.tokens = [k for j in nbrs for k in (keys.alive(role_name("sensor", j)),
                                                    keys.ready(role_name("sensor", j)))]
    return world


def _world_plant(sc: Scenario, keys: Keys, ticks: int) -> Callable:
    """The center: start on the plant's first hello, u(t) on its last y(t)."""
    last_y = keys.y(sc.n_sensors, "")
    u = np.full(sc.p, 0.01)

    def world(s: FakeSession, key: str, payload: bytes) -> None:
        if key.endswith(HELLO):
            if not s.state.get("started"):
                s.state["started"] = True
                s.send(keys.u(HELLO), codec.hello("center"))
                s.send(keys.u("start"), codec.start(0.0, (0, 0, 1, 2)))
        elif key.startswith(last_y):
            t = _tick_of(key)
            s.send(keys.u(t), codec.u_msg(t, u, t + 1 >= ticks, (0, 0, 1, 2)))
    FakeSession.tokens = [keys.alive("center"), keys.ready("center")]
    return world


def _world_center(sc: Scenario, keys: Keys, ticks: int) -> Callable:
    """The plant and the sensors: x(t+1) and the finals of s(t+1) and s_next on each u(t), which carries
    the decision for t + 1."""
    x = np.linspace(0.1, 0.4, sc.n)
    u_prefix = keys.u("")

    def world(s: FakeSession, key: str, payload: bytes) -> None:
        if key.endswith(HELLO):
            if not s.state.get("hellos"):
                s.state["hellos"] = True
                for i in range(1, sc.n_sensors + 1):
                    s.send(keys.est(i, HELLO, sc.L), codec.hello(role_name("sensor", i)))
        elif key.startswith(u_prefix):
            t = _tick_of(key)
            body = codec.msgpack.unpackb(payload)
            if t is None or "d" not in body:
                return
            t += 1
            s.send(keys.x(t), codec.x_msg(t, x))
            # s(t) and its backup; the sensors whose pace beacon falls on t (bus/clock.beacon_at)
            senders = sorted(set(body["d"][2:]) | {i for i in range(1, sc.n_sensors + 1) if beacon_at(i, t)})
            for i in senders:
                s.send(keys.est(i, t, sc.L), codec.est_msg(i, t, sc.L, x))
    roles = ["plant"] + [role_name("sensor", i) for i in range(1, sc.n_sensors + 1)]
    FakeSession.tokens = [k for r in roles for k in (keys.alive(r), keys.ready(r))]
    return world


WORLDS = {"sensor": _world_sensor, "plant": _world_plant, "center": _world_center}


def _run_role(role: str, sc: Scenario, opts: RoleOptions) -> int:
    if role == "sensor":
        from tasknet.agents.process import run_sensor
        return run_sensor(sc, opts, SENSOR)
    if role == "plant":
        from tasknet.plant.process import run_plant
        return run_plant(sc, opts)
    from tasknet.center.process import run_center
    return run_center(sc, opts, {"plant"} | {role_name("sensor", i + 1) for i in range(sc.n_sensors)})


def run(role: str, ticks: int, profile: bool = False) -> dict:
    """Time `ticks` ticks of one role's main loop (paper scenario): CPU microseconds per tick."""
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    # stages that make the horizon `ticks`: the center runs to it (the replay's estimates reach no ball)
    stage = -(-(ticks - sc.T_u) // sc.n_stages)
    sc = sc.with_overrides(stage_lengths=np.full(sc.n_stages, stage, dtype=sc.stage_lengths.dtype))
    ticks = sc.horizon
    keys = Keys(RUN_ID)
    FakeSession.world = staticmethod(WORLDS[role](sc, keys, ticks))
    bus_session.zenoh.open = lambda conf: FakeSession()
    with tempfile.TemporaryDirectory() as tmp:
        opts = RoleOptions(run_id=RUN_ID, connect=[], records=Path(tmp), seed=1)
        gc.freeze()   # as every role does when it starts (deploy/launch/node.py)
        prof = cProfile.Profile() if profile else None
        t0, c0 = time.perf_counter(), time.thread_time()
        if prof:
            prof.enable()
        code = _run_role(role, sc, opts)
        if prof:
            prof.disable()
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    if prof:
        pstats.Stats(prof).sort_stats("tottime").print_stats(35)
    return {"role": role, "ticks": ticks, "exit": code, "us_per_tick": round(cpu / ticks * 1e6, 1),
            "wall_us_per_tick": round(wall / ticks * 1e6, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=3000)
    p.add_argument("--role", choices=[*WORLDS, "all"], default="all")
    p.add_argument("--profile", action="store_true")
    a = p.parse_args()
    for role in WORLDS if a.role == "all" else [a.role]:
        print(json.dumps(run(role, a.ticks, a.profile)), flush=True)


if __name__ == "__main__":
    main()
