"""The plant: x(t+1) = A x(t) + B u(t) + w(t), y_i(t) = C_i x(t) + v_i(t), system (1).

    on start:      publish x(0) and y_i(0) for every sensor
    on u(t):       x(t+1) = A x(t) + B u(t) + w(t); publish x(t+1), y_i(t+1)
    on u(t).done:  the run is complete
The noise is drawn by model/noise.py exactly as the in-process engine draws it.
"""

from __future__ import annotations

import numpy as np

from bus import codec
from bus.keys import HELLO
from bus.runtime import RoleOptions, RoleRuntime, wait_until
from model.control import measure_sensor, plant_step
from model.noise import draw_run
from model.system import Scenario

ROLE = "plant"
WINDOW = 8  # ticks ahead that a message may legitimately be


def run_plant(sc: Scenario, opts: RoleOptions) -> int:
    rt = RoleRuntime(sc, opts, ROLE)
    keys = rt.keys
    try:
        noise = draw_run(sc, opts.run, opts.seed)
        x = noise.x0.copy()
        dims = sc.output_dims
        rt.node.subscribe(keys.u_all())
        hello_keys = [keys.y(i + 1, HELLO) for i in range(sc.n_sensors)] + [keys.x(HELLO)]
        rt.start_handshake(hello_keys, {"center"})

        started = [False]
        clock = [0]   # the tick the plant is at
        inputs: dict[int, tuple[np.ndarray, bool]] = {}

        def on_message(msg: codec.Message) -> None:
            if msg.kind == "start":
                started[0] = True
            elif msg.kind == "u":
                if not clock[0] <= msg.t <= clock[0] + WINDOW:
                    rt.counters.late += 1
                elif msg.t in inputs:
                    rt.counters.duplicate += 1
                else:
                    inputs[msg.t] = (msg.body["u"], msg.body["done"])

        if not wait_until(rt, lambda: started[0], on_message, timeout=120.0):
            return rt.stopped("no start")
        rt.release()

        def publish(t: int) -> None:
            rt.send(keys.x(t), codec.x_msg(t, x))
            for i in range(sc.n_sensors):
                y_i = measure_sensor(sc.C[i], x, noise.v[t, i, : dims[i]])
                rt.send(keys.y(i + 1, t), codec.y_msg(i + 1, t, y_i))

        t = 0
        publish(0)
        while True:
            if not wait_until(rt, lambda t=t: t in inputs, on_message, timeout=opts.deadline_s * 6):
                return rt.stopped(f"no u({t})")
            u, done = inputs.pop(t)
            rt.record({"t": t, "x": x.tolist(), "u": u.tolist()})
            rt.telemetry.points("world/x", t, x)
            rt.telemetry.end_tick()
            if done or t + 1 >= sc.horizon:
                break
            x = plant_step(x, u, noise.w[t], sc.A, sc.B)
            t += 1
            clock[0] = t
            publish(t)
        rt.log.info("plant: complete at tick %d", t)
        return 0
    finally:
        rt.close()
