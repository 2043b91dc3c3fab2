"""Algorithm 2, the center's law (5) and system (1) run under a given realised network (model/realised.py).

What a cluster run did, tick by tick, is a `Realised`: which iterates each sensor summed, whether
it used y_i(t), the tick it stepped on, how it was seeded when it rejoined, where the center's
estimate came from and which u the plant applied.  `replay` executes exactly that with a given
noise, one sensor at a time as a sensor process does (model/sensor_step.SensorStep), so
the realised error map can be checked against the algorithm itself, and a cluster run against it.
The center's decisions (eta, t_eta per tick) are given, not re-decided.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasknet.model.law import control_law, measure_sensor, open_loop, plant_step
from tasknet.model.noise import RunNoise
from tasknet.model.realised import CHAIN, Realised
from tasknet.model.reference import ReferenceTable
from tasknet.model.sensor_step import SensorModel, SensorStep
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
    models = [SensorModel.of(sc, i, table) for i in range(N)]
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
        # Algorithm 2, sensor by sensor (model/sensor_step.py): the local update on the tick it stepped on, with
        # y_i(k) if it used it, then the rounds over the iterates it summed; beside it the rejoin's seed
        did = [realised.step(k, i) for i in range(N)]
        steps = [SensorStep(models[i], k, xhat[i], measure_sensor(sc.C[i], x, noise.v[k, i, : dims[i]])
                            if st.y and st.running else None, st.tick if st.tick is not None else (c.eta, c.t_eta))
                 for i, st in enumerate(did)]
        for l in range(sc.L):   # (synchronous: round l sums the iterates of round l - 1)
            iterates = [s.xbar for s in steps]
            for i, (s, st) in enumerate(zip(steps, did)):
                if isinstance(st.seed, tuple) and l == 0:   # seeded in round 1, kept through the later rounds
                    s.xbar = _seed(iterates, st.seed)
                elif st.seed is None and st.running:
                    s.round([(j, iterates[j]) for j in (st.summed[l] if l < len(st.summed) else nbrs[i])])
        xhat = [s.xbar for s in steps]
        for i, st in enumerate(did):
            if isinstance(st.seed, tuple) and sc.L == 0:
                xhat[i] = _seed(xhat, st.seed)
            elif st.seed == "initial":
                xhat[i] = np.array(sc.initial_estimate, dtype=float)
        x = plant_step(x, applied, noise.w[k], sc.A, sc.B)
    return out


def _seed(iterates: list[np.ndarray], seed: tuple[int, ...]) -> np.ndarray:
    """A rejoining sensor's xhat: the mean of these neighbours' round-0 iterates (I32; agents/rejoin.py)."""
    return np.mean([iterates[j] for j in seed], axis=0)
