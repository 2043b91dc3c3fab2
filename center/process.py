"""The control center: Algorithm 1 (event-triggered task switching) over the bus.

    start:  when every role is ready, release tick 0 (center/u/start, center/tick/0)
    For t = T_u, T_u + 1, ...   (before T_u: u = 0, no switching)
        receive xhat_{s(t)}(t) from sensor s(t)          net/<s>/est/<t>/<L>
        u(t) by (5); f(t) with chi(t), phi(t) of (6); switch?   model.control.CenterLaw
        send u(t) to the plant                           center/u/<t>
        broadcast {eta, t_eta, s} valid at t+1           center/tick/<t+1>
"""

from __future__ import annotations

import time

import numpy as np

from bus import codec
from bus.keys import HELLO, role_name
from bus.runtime import RoleOptions, RoleRuntime, wait_until
from model.control import CenterLaw
from model.switching import CAUSES, NO_SWITCH
from model.system import Scenario

ROLE = "center"
WINDOW = 8


def next_sensor(sc: Scenario, eta: int) -> int:
    """The sensor that becomes s(t+1) if stage eta switches now (0-based)."""
    return int(sc.schedule[min(eta + 1, sc.n_stages - 1)])


def run_center(sc: Scenario, opts: RoleOptions, expect: set[str]) -> int:
    """expect: the roles whose `ready/<role>` tokens release tick 0 (plant, every sensor, recorder)."""
    rt = RoleRuntime(sc, opts, ROLE)
    keys = rt.keys
    try:
        law = CenterLaw(sc, 1)
        rt.node.subscribe(keys.finals(sc.L))
        ready: set[str] = set()
        rt.node.watch(keys.ready_all(), lambda key, alive: (ready.add if alive else ready.discard)(
            keys.role_of_token(key)))
        hello_keys = [keys.u(HELLO), keys.tick(HELLO), keys.status(HELLO)]
        rt.start_handshake(hello_keys, {role_name("sensor", i + 1) for i in range(sc.n_sensors)})

        finals: dict[tuple[int, int], np.ndarray] = {}
        clock = [0]

        def on_message(msg: codec.Message) -> None:
            if msg.kind == "est" and msg.l == sc.L:
                key = (msg.t, msg.i - 1)
                if msg.t < clock[0]:
                    rt.counters.ignored += 1   # s_next's spare estimate for a tick already done
                elif msg.t > clock[0] + WINDOW:
                    rt.counters.late += 1
                elif key in finals:
                    rt.counters.duplicate += 1
                else:
                    finals[key] = msg.body["x"]

        everyone = expect | {ROLE}
        if not wait_until(rt, lambda: everyone <= ready, on_message, timeout=120.0):
            return rt.stopped(f"roles not ready: {sorted(everyone - ready)}")
        rt.release()

        def broadcast_tick(t: int, done: bool) -> None:
            eta = int(law.state.eta[0])
            rt.send(keys.tick(t), codec.tick_msg(t, eta, int(law.state.t_eta[0]), int(law.sensor()[0]) + 1,
                                                 next_sensor(sc, eta) + 1, done))

        rt.send(keys.u("start"), codec.start())
        broadcast_tick(0, False)
        rt.log.info("center: tick 0 released")
        t = 0
        while True:
            s = int(law.sensor()[0])
            if t == 0:
                xhat_s = np.array(sc.initial_estimate, dtype=float)
            else:
                if not wait_until(rt, lambda t=t, s=s: (t, s) in finals, on_message, timeout=opts.deadline_s):
                    return rt.stopped(f"no estimate from sensor {s + 1} for tick {t}")
                xhat_s = finals.pop((t, s))
            for key in [k for k in finals if k[0] < t]:
                del finals[key]
            eta = int(law.state.eta[0])
            d = law.tick(t, xhat_s[None, :])
            done = bool(law.complete[0])
            cause = int(d.cause[0])
            rt.send(keys.u(t), codec.u_msg(t, d.u[0], done))
            broadcast_tick(t + 1, done)
            rt.send(keys.status(t), codec.status_msg(t, eta, s + 1, xhat_s, d.r[0], d.u[0], float(d.f[0]), d.chi,
                                                     float(d.phi[0]), cause))
            rt.record({"t": t, "wall": time.time(), "eta": eta, "s": s + 1, "t_eta": int(law.state.t_eta[0]),
                       "xhat_s": xhat_s.tolist(),
                       "r": d.r[0].tolist(), "u_r": d.u_r[0].tolist(), "u": d.u[0].tolist(), "f": float(d.f[0]),
                       "chi": d.chi, "phi": float(d.phi[0]), "cause": cause})
            _telemetry(rt, sc, t, eta, xhat_s, d)
            if cause != NO_SWITCH:
                rt.log.info("center: t=%d switch to eta %d by %s (f = %.4g)", t, eta + 1, CAUSES[cause], d.f[0])
            if done:
                rt.log.info("center: complete at tick %d", t)
                return 0
            t += 1
            clock[0] = t
    finally:
        rt.close()


def _telemetry(rt: RoleRuntime, sc: Scenario, t: int, eta: int, xhat_s: np.ndarray, d) -> None:
    tel = rt.telemetry
    target = min(eta + 1, sc.n_stages)
    tel.points("world/xhat_s", t, xhat_s)
    tel.points("world/r", t, d.r[0])
    tel.ellipse("world/controlled_ball", t, xhat_s, d.chi)
    tel.scalar("plots/bound/f", t, d.f[0])
    tel.scalar("plots/bound/g", t, d.phi[0] + np.linalg.norm(d.r[0] - sc.ball_centers[target]))
    tel.scalar("plots/bound/chi", t, d.chi)
    tel.scalar("plots/bound/phi", t, d.phi[0])
    tel.scalar("plots/bound/target_radius", t, sc.ball_radii[target])
    cause = int(d.cause[0])
    if cause != NO_SWITCH:
        tel.text("events", t, f"switch to stage {eta + 1} by {CAUSES[cause]} (f = {d.f[0]:.4g})")
    tel.end_tick()
