"""Sensor i: Algorithm 2 (distributed filter with predicted control) over the bus.

    For t = 0, 1, ...
        receive y_i(t) from the plant and {eta, t_eta, s} valid at t from the center
        predicted control and estimation update -> xbar_{i,0}(t+1)    model.estimator.local_update
        For l = 1..L
            send xbar_{i,l-1}(t+1) to the neighbours               net/<i>/est/<t+1>/<l-1>
            receive xbar_{j,l-1}(t+1) from every neighbour j
            xbar_{i,l} = xbar_{i,l-1} - alpha sum_j (xbar_{i,l-1} - xbar_{j,l-1})   consensus_step
        xhat_i(t+1) = xbar_{i,L}(t+1); if i may be s(t+1), send it to the center   net/<i>/est/<t+1>/<L>
A neighbour whose iterate has not come by the deadline is left out of that sum (counted as late), and
one whose liveliness token is gone is not waited for at all: alpha is kept on the surviving edges, which
stays stable since removing edges cannot raise lambda_max(L) above 2/alpha.
"""

from __future__ import annotations

import numpy as np

from bus import codec
from bus.keys import HELLO, role_name
from bus.runtime import RoleOptions, RoleRuntime, wait_until
from bus.telemetry import entity_sensor
from model.estimator import consensus_step, local_update
from model.graph import neighbours
from model.reference import ReferenceTable
from model.system import Scenario

WINDOW = 8  # ticks ahead of this sensor that a message may legitimately be


def run_sensor(sc: Scenario, opts: RoleOptions, sensor_id: int) -> int:
    i = sensor_id - 1
    role = role_name("sensor", sensor_id)
    rt = RoleRuntime(sc, opts, role)
    keys = rt.keys
    try:
        nbrs = [int(j) + 1 for j in neighbours(sc.adjacency)[i]]
        table = ReferenceTable.build(sc.references, sc.A, sc.B)
        rt.node.subscribe(keys.y_of(sensor_id))
        rt.node.subscribe(keys.tick_all())
        for j in nbrs:
            rt.node.subscribe(keys.est_of(j, sc.L))
        # round 0 reaches the neighbours, round L the center (the same key when L = 0)
        rt.start_handshake(sorted({keys.est(sensor_id, HELLO, 0), keys.est(sensor_id, HELLO, sc.L)}),
                           {"plant", "center"} | {role_name("sensor", j) for j in nbrs})

        alive = rt.watch_alive({role_name("sensor", j) for j in nbrs})
        state = {"t": 0, "done_at": None}
        y: dict[int, np.ndarray] = {}
        ticks: dict[int, dict] = {}
        iterates: dict[tuple[int, int], dict[int, np.ndarray]] = {}
        neighbour_set = set(nbrs)

        def on_message(msg: codec.Message) -> None:
            t_now = state["t"]
            if msg.t < t_now or msg.t > t_now + WINDOW + 1:
                rt.counters.late += 1
                return
            if msg.kind == "tick" and msg.body["done"]:
                state["done_at"] = msg.t
                return
            if msg.kind == "y":
                _store(rt, y, msg.t, msg.body["y"])
            elif msg.kind == "tick":
                _store(rt, ticks, msg.t, msg.body)
            elif msg.kind == "est":
                sender = str(msg.i)
                rt.counters.est_from[sender] = rt.counters.est_from.get(sender, 0) + 1
                if msg.i not in neighbour_set:
                    rt.counters.dropped_invalid += 1
                elif msg.l >= sc.L:
                    rt.counters.ignored += 1   # a neighbour's final estimate, meant for the center
                else:
                    _store(rt, iterates.setdefault((msg.t, msg.l), {}), msg.i, msg.body["x"])
            else:
                rt.counters.ignored += 1

        def finished() -> bool:
            # tick(t_c + 1) says done: steps up to t_c - 1 (which give xhat(t_c)) still belong to the run
            return state["done_at"] is not None and state["t"] >= state["done_at"] - 1

        # tick 0, and every neighbour's token seen (else it would count as dead in round 0)
        if not wait_until(rt, lambda: (0 in ticks and len(alive) == len(nbrs)) or finished(), on_message,
                          timeout=120.0):
            return rt.stopped("no tick 0")
        rt.release()

        xhat = np.array(sc.initial_estimate, dtype=float)
        rt.record({"t": 0, "xhat": xhat.tolist(), "received": [], "missing": 0})
        t = 0
        while not finished():
            if not wait_until(rt, lambda t=t: (t in y and t in ticks) or finished(), on_message, opts.deadline_s * 6):
                return rt.stopped(f"no y({t}) or tick {t}")
            if finished():
                break
            tick = ticks.pop(t)
            y_t = y.pop(t)
            r, u_r = table.lookup(np.array([tick["eta"]]), t, np.array([tick["t_eta"]]))
            xbar = local_update(xhat, y_t, r[0], u_r[0], t >= sc.T_u, sc.A, sc.B, sc.K, sc.G[i], sc.C[i])
            may_be_s = sensor_id in (tick["s"], tick["s_next"])
            received, missing = [], 0
            for l in range(sc.L + 1):
                if l < sc.L or may_be_s:
                    rt.send(keys.est(sensor_id, t + 1, l), codec.est_msg(sensor_id, t + 1, l, xbar))
                if l == sc.L:
                    break
                box = iterates.setdefault((t + 1, l), {})

                def round_complete(box: dict = box) -> bool:
                    # every live neighbour's iterate is here; a neighbour whose token is gone is left out
                    return all(j in box or role_name("sensor", j) not in alive for j in nbrs) or finished()

                wait_until(rt, round_complete, on_message, opts.deadline_s)
                if finished():   # the run ended while this round was under way: nothing is late
                    break
                present = [j for j in nbrs if j in box]       # sorted by id: the sum order is fixed
                dead = [j for j in nbrs if j not in box and role_name("sensor", j) not in alive]
                rt.counters.left_out_dead += len(dead)
                missing += len(nbrs) - len(present) - len(dead)
                received.append(len(present))
                xbar = consensus_step(xbar, np.array([box[j] for j in present]).reshape(-1, sc.n), sc.alpha)
                del iterates[(t + 1, l)]
            if finished():
                break
            rt.counters.late += missing
            xhat = xbar
            t += 1
            state["t"] = t
            for key in [k for k in iterates if k[0] <= t]:   # stragglers of rounds already summed
                del iterates[key]
            rt.record({"t": t, "xhat": xhat.tolist(), "received": received, "missing": missing})
            rt.telemetry.points(entity_sensor(sensor_id), t, xhat)
            rt.telemetry.end_tick()
        rt.log.info("%s: done at tick %s", role, state["done_at"])
        return 0
    finally:
        rt.close()


def _store(rt: RoleRuntime, box: dict, key: int, value: object) -> None:
    if key in box:
        rt.counters.duplicate += 1
    else:
        box[key] = value
