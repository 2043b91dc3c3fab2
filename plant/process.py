"""The plant: x(t+1) = A x(t) + B u(t) + w(t), y_i(t) = C_i x(t) + v_i(t), system (1).

    on start:      publish x(0) and y_i(0) for every sensor
    on u(t):       x(t+1) = A x(t) + B u(t) + w(t); publish x(t+1), y_i(t+1)
    on u(t).done:  the run is complete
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

from tasknet.bus import codec
from tasknet.bus.clock import WARM_UP_S
from tasknet.bus.keys import HELLO
from tasknet.bus.runtime import RoleOptions, RoleRuntime, start_timeout, wait_until
from tasknet.model.control import measure, plant_step
from tasknet.model.estimator import stacked_padded_gains
from tasknet.model.noise import draw_run
from tasknet.model.system import Scenario

ROLE = "plant"
WINDOW = 8  # ticks ahead that a message may legitimately be


def run_plant(sc: Scenario, opts: RoleOptions) -> int:
    rt = RoleRuntime(sc, opts, ROLE)
    keys = rt.keys
    try:
        noise = draw_run(sc, opts.run, opts.seed)
        x = noise.x0.copy()
        dims = [int(m) for m in sc.output_dims]
        _, outputs = stacked_padded_gains(sc.G, sc.C)
        sensors = range(1, sc.n_sensors + 1)
        rt.node.subscribe(keys.u_all())
        hello_keys = [keys.y(i + 1, HELLO) for i in range(sc.n_sensors)] + [keys.x(HELLO)]
        rt.start_handshake(hello_keys, {"center"})

        clock = rt.clock
        started = [False]
        current = [0]   # the tick the plant is at
        inputs: dict[int, tuple[np.ndarray, bool, list[int] | None] | None] = {}
        decision: list[list[int] | None] = [None]   # the center's last decision, for the tick published next
        stale = [False]   # it came with an earlier u than u(t-1): that one was held
        # realtime: the newest u that came after its tick was done, and its decision: what a hold applies
        # next (I23), not the last u that came in time, which under a steady overload may be ancient
        came_late: list = [-1, None, None]
        held_from = [-1]   # the tick of the u the plant holds
        t0 = [0.0]

        def on_message(msg: codec.Message) -> None:
            if msg.kind == "start":
                started[0] = True
                clock.start(msg.body["t0"])
                t0[0] = msg.body["t0"]
                decision[0] = msg.body.get("d")
            elif msg.kind == "u":
                if not current[0] <= msg.t <= current[0] + WINDOW:
                    rt.counters.late += 1
                    if held_from[0] < msg.t < current[0] and not msg.lost and msg.t > came_late[0]:
                        came_late[:] = [msg.t, msg.body["u"], msg.body.get("d")]
                elif msg.t in inputs:
                    rt.counters.duplicate += 1
                else:   # None: lost (lock-step: its null message came), held like a late one
                    inputs[msg.t] = None if msg.lost else (msg.body["u"], msg.body["done"], msg.body.get("d"))

        if not wait_until(rt, lambda: started[0], on_message, timeout=start_timeout(sc.n_sensors)):
            return rt.stopped("no start")
        rt.release()

        def outputs_of(t: int) -> list[tuple[str, bytes, tuple]]:
            y = measure(x, noise.v[t], outputs)   # every sensor's y_i(t) at once (zero-padded rows)
            d, start, held = decision[0], t0[0], stale[0]
            return [(keys.y(i, t), codec.y_msg(i, t, y[i - 1, : dims[i - 1]], d, start, held), ("y", t, i))
                    for i in sensors]

        def publish(t: int) -> None:
            # (h: the u applied at t - 1 was an earlier one, held: the center's certificate counts its cost)
            rt.send(keys.x(t), codec.x_msg(t, x, held_from[0] if held_from[0] < t - 1 else None))
            rt.send_all(outputs_of(t))

        def wait_wall(ticks: float) -> None:   # realtime: let the wall clock reach t0 + ticks P
            if clock.realtime:
                wait_until(rt, lambda: rt.stop.is_set(), on_message, clock.timeout(ticks))

        t = 0
        u_held = np.zeros(sc.p)
        if clock.realtime:   # warm up just before t0 (bus/clock.WARM_UP_S): y(0)'s messages, built and dropped
            wait_wall(-WARM_UP_S / clock.period_s)
            outputs_of(0)
        wait_wall(0)
        publish(0)
        while True:
            rt.tick = t
            if t not in inputs:
                rt.expect({keys.u(t): t}, 1, on_message, clock.timeout(t + 1, scale=6))
            came = wait_until(rt, lambda t=t: t in inputs, on_message, timeout=clock.timeout(t + 1, scale=6),
                              recover=lambda t=t: [keys.u(t)])
            if came and inputs[t] is not None:
                u, done, decision[0] = inputs.pop(t)
                held = stale[0] = False
                held_from[0] = t
            elif (came or clock.realtime) and not rt.stop.is_set():
                inputs.pop(t, None)
                if came_late[0] > held_from[0]:   # a newer u came late: hold that one (I23)
                    held_from[0], u_held = came_late[0], came_late[1]
                    decision[0] = came_late[2] or decision[0]
                u, done, held, stale[0] = u_held, False, True, True
                rt.counters.held_inputs += 1
            else:
                return rt.stopped(f"no u({t})")
            u_held = u
            rt.record({"t": t, "wall": time.time(), "x": x.tolist(), "u": u.tolist(), "held": held})
            rt.telemetry.points("world/x", t, x)
            rt.telemetry.end_tick()
            if done or t + 1 >= sc.horizon:
                break
            wait_wall(t + 1)
            x = plant_step(x, u, noise.w[t], sc.A, sc.B)
            t += 1
            current[0] = t
            publish(t)
        rt.log.info("plant: complete at tick %d", t)
        return 0
    finally:
        rt.close()
