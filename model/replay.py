"""Algorithm 2, the center's law (5) and system (1) run under a given realised network (model/realised.py).

What a cluster run did, tick by tick, is a `Realised`: which iterates each sensor summed, whether
it used y_i(t), the tick it stepped on, how it was seeded when it rejoined, where the center's
estimate came from and which u the plant applied.  `replay` executes exactly that with a given
noise, one sensor at a time as a sensor process does (model.estimator's one-sensor functions), so
the realised error map can be checked against the algorithm itself, and a cluster run against it.
The center's decisions (eta, t_eta per tick) are given, not re-decided.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasknet.model.control import control_law, measure_sensor, open_loop, plant_step
from tasknet.model.estimator import consensus_step, local_update, prediction
from tasknet.model.noise import RunNoise
from tasknet.model.realised import CHAIN, Realised
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario


@dataclass
class Replayed:
    x: np.ndarray        # (T, n)
    xhat: np.ndarray     # (T, N, n): every sensor's estimate
    xhat_c: np.ndarray   # (T, n): the estimate the center used
    u: np.ndarray        # (T, p): u(t) the center sent
    u_applied: np.ndarray

    def estimation_error(self) -> np.ndarray:
        return np.linalg.norm(self.xhat_c - self.x, axis=1)


def replay(sc: Scenario, realised: Realised, noise: RunNoise, u_from: list[int] | None = None,
           table: ReferenceTable | None = None) -> Replayed:
    """Run the realised structure with `noise`; fills realised.center[k].u and .u_applied with what it computed.

    u_from[k]: the tick of the u the plant applied at k (default k: u(k) itself; earlier: it held that one)."""
    table = table or ReferenceTable.build(sc.references, sc.A, sc.B)
    T, N, n = realised.ticks, sc.n_sensors, sc.n
    dims = sc.output_dims
    from tasknet.model.graph import neighbours

    nbrs = [[int(j) for j in row] for row in neighbours(sc.adjacency)]
    x = noise.x0.astype(float).copy()
    xhat = [np.array(sc.initial_estimate, dtype=float) for _ in range(N)]
    out = Replayed(np.zeros((T, n)), np.zeros((T, N, n)), np.zeros((T, n)), np.zeros((T, sc.p)), np.zeros((T, sc.p)))
    xhat_c = np.array(sc.initial_estimate, dtype=float)
    for k in range(T):
        c = realised.center[k]
        on = k >= sc.T_u
        out.x[k], out.xhat[k] = x, np.array(xhat)
        j, tp = c.source
        if tp == k:
            xhat_c = out.xhat[k, j].copy()
        elif j == CHAIN:
            xhat_c = open_loop(xhat_c, [out.u[k - 1]], sc.A, sc.B)
        else:
            xhat_c = open_loop(out.xhat[tp, j], list(out.u[tp:k]), sc.A, sc.B)
        out.xhat_c[k] = xhat_c
        r_c, u_rc = table.lookup_one(c.eta, k, c.t_eta)
        u = control_law(xhat_c, r_c, u_rc, sc.K, on)
        out.u[k] = u
        applied = out.u[u_from[k]] if u_from is not None else u
        out.u_applied[k] = applied
        c.u, c.u_applied = u.copy(), applied.copy()
        # Algorithm 2, sensor by sensor: local update, then the rounds as summed
        iterates = []
        for i in range(N):
            st = realised.step(k, i)
            eta, t_eta = st.tick if st.tick is not None else (c.eta, c.t_eta)
            r_i, u_ri = table.lookup_one(eta, k, t_eta)
            if st.y and st.running:
                y_i = measure_sensor(sc.C[i], x, noise.v[k, i, : dims[i]])
                iterates.append(local_update(xhat[i], y_i, r_i, u_ri, on, sc.A, sc.B, sc.K, sc.G[i], sc.C[i]))
            else:
                iterates.append(prediction(xhat[i], r_i, u_ri, on, sc.A, sc.B, sc.K))
        for l in range(sc.L):
            nxt = []
            for i in range(N):
                st = realised.step(k, i)
                if isinstance(st.seed, tuple) and l == 0:   # seeded in round 1, kept through the later rounds
                    nxt.append(np.mean([iterates[j] for j in st.seed], axis=0))
                    continue
                if st.seed is not None or not st.running:
                    nxt.append(iterates[i])
                    continue
                got = st.summed[l] if l < len(st.summed) else nbrs[i]
                nxt.append(consensus_step(iterates[i], [iterates[j] for j in got], sc.alpha))
            iterates = nxt
        for i in range(N):
            st = realised.step(k, i)
            if isinstance(st.seed, tuple) and sc.L == 0:
                iterates[i] = np.mean([iterates[j] for j in st.seed], axis=0)
            elif st.seed == "initial":
                iterates[i] = np.array(sc.initial_estimate, dtype=float)
        xhat = iterates
        x = plant_step(x, applied, noise.w[k], sc.A, sc.B)
    return out
