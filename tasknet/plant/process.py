"""The plant: x(t+1) = A x(t) + B u(t) + w(t), y_i(t) = C_i x(t) + v_i(t), system (1).

    on start:      publish x(0) and y_i(0) for every sensor
    on u(t):       x(t+1) = A x(t) + B u(t) + w(t); publish x(t+1), y_i(t+1)
    on u(t).done:  the run is complete
    at a hold:     publish nothing of the held tick until go (bus/hold.py, _held)
The noise is drawn by model/noise.py exactly as the in-process engine draws it.  Each y_i(t) also
carries the center's decision {eta, t_eta, s, s_next} valid at t, which came with u(t-1) (with the start
message for t = 0): a sensor's tick(t) travels with its y(t) instead of as 30 more messages a tick
(docs/architecture.md, "Tick order").  A held u(t-1) brings none: y(t) then carries the last decision
the plant has, marked held (it changes only at a switch or a failover, and its s_next is who reads on).
Realtime mode (bus/clock.py): x(t), y(t) go out at t0 + t P, u(t) is applied at t0 + (t + 1) P; a u(t)
that has not come by then is replaced by the last one applied (held), counted, and dropped if it comes;
in lock-step a u(t) lost by a loss fault (its null message came) is held the same way.
"""

from __future__ import annotations

import time

import numpy as np

from tasknet.bus import codec, entities
from tasknet.bus.clock import MESSAGE_WINDOW, WARM_UP_S
from tasknet.bus.health import Phase
from tasknet.bus.keys import HELLO
from tasknet.bus.runtime import RoleOptions, RoleRuntime, start_timeout, wait_until
from tasknet.model.estimator import stacked_padded_gains
from tasknet.model.law import measure, plant_step
from tasknet.model.noise import draw_run
from tasknet.model.system import Scenario

ROLE = "plant"


class PlantInbox:
    """What the plant receives: the start (t0 and the center's first decision), u(t) for the ticks at most
    MESSAGE_WINDOW ahead, and -- realtime -- the newest u that came after its tick was done."""

    def __init__(self, rt: RoleRuntime) -> None:
        self.rt = rt
        self.started = False
        self.t0 = 0.0
        self.current = 0   # the tick the plant is at
        self.inputs: dict[int, tuple[np.ndarray, bool, list[int] | None] | None] = {}
        self.decision: list[int] | None = None   # the center's last decision, for the tick published next
        self.hold = HeldInput()

    def on_message(self, msg: codec.Message) -> None:
        if msg.kind == "start":
            self.started = True
            self.rt.clock.start(msg.body["t0"])
            self.t0 = msg.body["t0"]
            self.decision = msg.body.get("d")
        elif msg.kind == "u":
            if not self.current <= msg.t <= self.current + MESSAGE_WINDOW:
                self.rt.counters.late += 1
                if not msg.lost:
                    self.hold.came_late(msg.t, msg.body["u"], msg.body.get("d"), self.current)
            elif msg.t in self.inputs:
                self.rt.counters.duplicate += 1
            else:   # None: lost (lock-step: its null message came), held like a late one
                self.inputs[msg.t] = None if msg.lost else (msg.body["u"], msg.body["done"], msg.body.get("d"))


class HeldInput:
    """The u the plant applies when u(t) did not come in time, or was lost (interpretation I23): the newest u
    that came after its tick was done if there is one newer than the one held, else the one applied last."""

    def __init__(self) -> None:
        self.u = None          # what a hold applies (None before the first u: zeros)
        self.applied_at = -1   # the tick of the u the plant holds (or last applied)
        self.stale = False     # the u applied at t - 1 was an earlier one, held
        self._late: tuple[int, np.ndarray | None, list[int] | None] = (-1, None, None)

    def came_late(self, t: int, u: np.ndarray, decision: list[int] | None, current: int) -> None:
        if self.applied_at < t < current and t > self._late[0]:
            self._late = (t, u, decision)

    def applied(self, t: int, u: np.ndarray) -> None:
        self.u, self.applied_at, self.stale = u, t, False

    def held(self, decision: list[int] | None, p: int) -> tuple[np.ndarray, list[int] | None]:
        """(the u to hold, the decision that now goes with y(t+1))."""
        t_late, u_late, d_late = self._late
        if t_late > self.applied_at:   # a newer u came late: hold that one (I23)
            self.u, self.applied_at, decision = u_late, t_late, d_late or decision
        self.stale = True
        return (self.u if self.u is not None else np.zeros(p)), decision


def run_plant(sc: Scenario, opts: RoleOptions) -> int:
    """System (1) as a process: publish x(t) and every y_i(t), wait for u(t), step."""
    rt = RoleRuntime(sc, opts, ROLE)
    keys = rt.keys
    try:
        noise = draw_run(sc, opts.run, opts.seed)
        x = noise.x0.copy()
        rt.subscribe(keys.u_all())
        rt.keep(keys.x(""))   # every x(t) kept: the center's certificate asks for any it lacks
        rt.start_handshake([keys.y(i + 1, HELLO) for i in range(sc.n_sensors)] + [keys.x(HELLO)], {"center"})
        box = PlantInbox(rt)
        if not wait_until(rt, lambda: box.started, box.on_message, timeout=start_timeout(sc.n_sensors)):
            return rt.stopped("no start")
        rt.release()
        out = _Outputs(rt, sc, box, noise)
        t = 0
        out.warm_up()
        if rt.hold.due(0) and not _held(rt, box, 0):
            return rt.stopped("held at tick 0")
        out.publish(0, x)
        while True:
            rt.tick = t
            got = _next_input(rt, box, t)
            if got is None:
                return rt.stopped(f"no u({t})")
            u, done, held = got
            rt.record({"t": t, "wall": time.time(), "x": x.tolist(), "u": u.tolist(), "held": held})
            rt.telemetry.points(entities.X, t, x)
            rt.telemetry.end_tick()
            if done or t + 1 >= sc.horizon:
                break
            out.wait_wall(t + 1)
            x = plant_step(x, u, noise.w[t], sc.A, sc.B)   # system (1)
            t += 1
            box.current = t
            if rt.hold.due(t) and not _held(rt, box, t):
                return rt.stopped(f"held at tick {t}")
            out.publish(t, x)
        rt.log.info("plant: complete at tick %d", t)
        return 0
    finally:
        rt.close()


def _held(rt: RoleRuntime, box: PlantInbox, t: int) -> bool:
    """The run held at tick t: x(t) and y(t) wait for go (every sensor has done step t - 1, the center tick
    t - 1); the health report says HELD at once, the event log says where.  False: stopped meanwhile."""
    hold = rt.hold
    asked, hold.held = hold.at, True
    late = f" (the hold asked for tick {asked} came after it)" if asked is not None and asked < t else ""
    rt.tick = t   # (at the hold: wait_until says so, records and Rerun rows written out)
    rt.health.show(Phase.HELD, held_at=t)
    rt.event(t, f"held at tick {t}{late}: nothing of tick {t} is published until go", "WARN")
    went_on = wait_until(rt, lambda: not hold.due(t), box.on_message, timeout=float("inf"))   # (go, or a later hold)
    rt.health.show(Phase.RUNNING, held_at=-1)
    rt.health.now(t)
    if went_on:
        rt.event(t, f"going on from tick {t}")
    return went_on


def _next_input(rt: RoleRuntime, box: PlantInbox, t: int) -> tuple[np.ndarray, bool, bool] | None:
    """(u(t), whether the run is done, whether u was held), or None: lock-step and no u(t) came at all."""
    clock = rt.clock
    if t not in box.inputs:
        rt.expect({rt.keys.u(t): t}, 1, box.on_message, clock.timeout(t + 1, scale=6))
    came = wait_until(rt, lambda: t in box.inputs, box.on_message, timeout=clock.timeout(t + 1, scale=6),
                      recover=lambda: [rt.keys.u(t)])
    if came and box.inputs[t] is not None:
        u, done, box.decision = box.inputs.pop(t)
        box.hold.applied(t, u)
        return u, done, False
    if not (came or clock.realtime) or rt.stop.is_set():
        return None
    box.inputs.pop(t, None)
    u, box.decision = box.hold.held(box.decision, rt.sc.p)
    rt.counters.held_inputs += 1
    return u, False, True


class _Outputs:
    """x(t) to the center and every y_i(t) to its sensor, on the wall clock in realtime."""

    def __init__(self, rt: RoleRuntime, sc: Scenario, box: PlantInbox, noise) -> None:
        self.rt, self.box, self.noise = rt, box, noise
        self.dims = [int(m) for m in sc.output_dims]
        _, self.gains = stacked_padded_gains(sc.G, sc.C)
        self.sensors = range(1, sc.n_sensors + 1)

    def messages(self, t: int, x: np.ndarray) -> list[tuple[str, bytes, tuple]]:
        keys, box = self.rt.keys, self.box
        y = measure(x, self.noise.v[t], self.gains)   # every sensor's y_i(t) at once (zero-padded rows)
        return [(keys.y(i, t), codec.y_msg(i, t, y[i - 1, : self.dims[i - 1]], box.decision, box.t0,
                                           box.hold.stale), ("y", t, i)) for i in self.sensors]

    def publish(self, t: int, x: np.ndarray) -> None:
        # (h: the u applied at t - 1 was an earlier one, held: the center's certificate counts its cost)
        held_from = self.box.hold.applied_at
        self.rt.send(self.rt.keys.x(t), codec.x_msg(t, x, held_from if held_from < t - 1 else None))
        self.rt.send_all(self.messages(t, x))

    def wait_wall(self, ticks: float) -> None:
        """Realtime: let the wall clock reach t0 + ticks P (lock-step: at once)."""
        if self.rt.clock.realtime:
            wait_until(self.rt, self.rt.stop.is_set, self.box.on_message, self.rt.clock.timeout(ticks))

    def warm_up(self) -> None:
        """Realtime: y(0)'s messages built and dropped just before t0 (bus/clock.WARM_UP_S), then wait for t0."""
        if self.rt.clock.realtime:
            self.wait_wall(-WARM_UP_S / self.rt.clock.period_s)
            self.messages(0, self.noise.x0)
        self.wait_wall(0)
