"""What reaches the center: the final estimates by (tick, sensor), the plant's clock, the `ready` tokens and how far
each sensor has reported (the pace's beacons), sorted as they come (Zenoh's callback thread hands them over)."""

from __future__ import annotations

from tasknet.bus import codec
from tasknet.bus.clock import MESSAGE_WINDOW
from tasknet.bus.keys import role_name
from tasknet.bus.runtime import RoleRuntime
from tasknet.center.certificate import CenterCertificate
from tasknet.center.late import LateEstimate
from tasknet.model.system import Scenario


class CenterInbox:
    """finals[(t, i)]: sensor i's (0-based) xhat_i(t), None if it came as a null message (lost); plant_at: the
    newest x(t) seen, the plant's clock (never its value: lock-step open loop must not run ahead of the plant);
    ready: the roles holding `ready` (a sensor without it resynchronises and sends no final); progress[i]: the
    newest tick sensor i has reported; plant_gone: the plant's token went during the current wait."""

    def __init__(self, rt: RoleRuntime, sc: Scenario, cert: CenterCertificate | None, late: LateEstimate) -> None:
        self.rt, self.L, self.cert, self.late = rt, sc.L, cert, late
        self.finals: dict[tuple[int, int], object] = {}
        self.ready: set[str] = set()
        self.progress: dict[int, int] = {}
        self.plant_at = -1
        self.clock = 0                    # the tick under way
        self.read_from: set[int] = set()  # (0-based) the sensors whose late estimates count (I23)
        self.plant_gone = False
        self.sensor_of = {role_name("sensor", i + 1): i for i in range(sc.n_sensors)}
        rt.watch(rt.keys.ready_all(), self.on_ready)

    def watch_plant(self) -> None:
        """A frozen plant holds the estimates back: its token's going makes a lock-step wait start over."""
        self.rt.watch(self.rt.keys.alive("plant"), self._on_plant_token)

    def _on_plant_token(self, _key: str, is_alive: bool) -> None:
        if not is_alive:
            self.plant_gone = True

    def on_ready(self, key: str, is_ready: bool) -> None:
        role = self.rt.keys.role_of_token(key)
        if is_ready:
            self.ready.add(role)
        else:
            self.ready.discard(role)
        if is_ready and role in self.sensor_of:   # in sync (again): it reports from the tick under way on
            i = self.sensor_of[role]
            self.progress[i] = max(self.progress.get(i, -1), self.clock)

    def on_message(self, msg: codec.Message) -> None:
        cert = self.cert
        if msg.kind == "x":
            self.plant_at = max(self.plant_at, msg.t)
            if cert is not None:
                cert.on_x(msg, self.clock)
        elif msg.kind == "dev":
            if cert is not None:
                cert.on_report(msg)
        elif msg.kind == "head":
            if cert is not None:
                cert.on_head(msg)
        elif msg.kind == "est" and msg.l == self.L:
            if cert is not None and ("c" in msg.body or "q" in msg.body):
                cert.on_final(msg)
            self._on_final(msg)

    def _on_final(self, msg: codec.Message) -> None:
        counters, i = self.rt.counters, msg.i - 1
        if msg.t > self.progress.get(i, -1):   # (a null message is progress too)
            self.progress[i] = msg.t
        key = (msg.t, i)
        if msg.t < self.clock:
            counters.ignored += 1   # s_next's spare estimate for a tick already done, or a late one
            if not msg.lost and i in self.read_from:
                self.late.offer(msg.t, msg.body["x"], i)
        elif msg.t > self.clock + MESSAGE_WINDOW:
            counters.late += 1
        elif key in self.finals:
            counters.duplicate += 1
        else:
            self.finals[key] = None if msg.lost else msg.body["x"]   # None: lost (a null message)

    def drop_before(self, t: int) -> None:
        for key in [k for k in self.finals if k[0] < t]:
            del self.finals[key]
