"""Algorithm 2's step at one sensor (model/sensor_step.py) as a function: line by line against the paper's formulas,
and the vectorised engine held equal to it under random fault patterns (hypothesis), without any bus."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tasknet.deploy.results.certify import engine_realised
from tasknet.model.engine_faults import LinkFaults
from tasknet.model.estimator import consensus_step, local_update
from tasknet.model.faults import Fault, FaultError
from tasknet.model.graph import neighbours
from tasknet.model.noise import draw_run
from tasknet.model.realised import NOMINAL
from tasknet.model.replay import replay
from tasknet.model.sensor_step import SensorModel, SensorStep
from tasknet.model.simulate import simulate


def test_the_step_is_algorithm_2_line_by_line(small):
    """uhat = K (xhat - r) + u_r; xbar_0 = A xhat + B uhat + G (y - C xhat); xbar_l over what arrived; and the
    record says what was not Algorithm 2 on the whole graph."""
    sc, i = small, 3
    model = SensorModel.of(sc, i)
    rng = np.random.default_rng(4)
    xhat, y = rng.normal(size=sc.n), rng.normal(size=sc.C[i].shape[0])
    t, decision = 30, (0, int(sc.T_u))
    r, u_r = model.table.lookup_one(*decision[:1], t, decision[1])
    step = SensorStep(model, t, xhat, y, decision)
    np.testing.assert_allclose(step.xbar, local_update(xhat, y, r, u_r, True, sc.A, sc.B, sc.K, sc.G[i], sc.C[i]),
                               rtol=0, atol=1e-14)
    others = {j: rng.normal(size=sc.n) for j in model.neighbours}
    want = consensus_step(step.xbar, list(others.values()), sc.alpha)
    step.round(list(others.items()))
    np.testing.assert_allclose(step.xbar, want, rtol=0, atol=1e-14)
    for _ in range(sc.L - 1):
        step.round(list(others.items()))
    xhat_next, done = step.done()
    assert done is NOMINAL and xhat_next is step.xbar
    # no y in time (predicted), one neighbour's iterate missing in round 1, a stale decision: each recorded
    late = SensorStep(model, t, xhat, None, (0, 3), stale=True)
    np.testing.assert_allclose(late.xbar, local_update(xhat, sc.C[i] @ xhat, *model.table.lookup_one(0, t, 3), True,
                                                       sc.A, sc.B, sc.K, sc.G[i], sc.C[i]), rtol=0, atol=1e-14)
    first = model.neighbours[0]
    late.round([(j, x) for j, x in others.items() if j != first])
    for _ in range(sc.L - 1):
        late.round(list(others.items()))
    _, done = late.done()
    assert not done.y and done.tick == (0, 3)
    assert done.summed[0] == tuple(j for j in model.neighbours if j != first)


def _edges(sc) -> list[tuple[int, int]]:
    return [(int(a) + 1, int(b) + 1) for a, b in sc.edges]


@st.composite
def fault_patterns(draw, sc) -> list[Fault]:
    """1-4 faults of the kinds the engine applies, at ticks 5..110 of the small scenario: link cuts with their heals,
    one-way and two-way link losses, a node's own loss (a sensor's, the plant's y, the center's u), kills of
    unscheduled sensors for good, and outages (a kill and its restart, a pause and its resume)."""
    scheduled = {int(s) + 1 for s in sc.schedule}
    free = [i for i in range(1, sc.n_sensors + 1) if i not in scheduled]
    faults: list[Fault] = []
    for _ in range(draw(st.integers(1, 4))):
        t = draw(st.integers(5, 100))
        end = draw(st.integers(t + 1, 110))
        kind = draw(st.sampled_from(["cut", "loss", "loss both", "own", "kill", "outage", "pause"]))
        a, b = draw(st.sampled_from(_edges(sc)))
        if kind == "cut":
            faults += [Fault(t, "cut", f"sensor/{a}", peer=f"sensor/{b}"), Fault(end, "heal", f"sensor/{a}",
                                                                                 peer=f"sensor/{b}")]
        elif kind.startswith("loss"):
            p = draw(st.floats(0.05, 0.9))
            faults.append(Fault(t, "delay", f"sensor/{a}", loss=p, peer=f"sensor/{b}"))
            if kind == "loss both":
                faults.append(Fault(t, "delay", f"sensor/{b}", loss=p, peer=f"sensor/{a}"))
        elif kind == "own":
            node = draw(st.sampled_from(["plant", "center", *(f"sensor/{i}" for i in range(1, sc.n_sensors + 1))]))
            faults += [Fault(t, "delay", node, loss=draw(st.floats(0.05, 0.9))), Fault(end, "heal", node)]
        else:
            node = f"sensor/{draw(st.sampled_from(free))}"
            if kind == "kill":
                faults.append(Fault(t, "kill", node))
            else:
                back = "restart" if kind == "outage" else "resume"
                faults += [Fault(t, "kill" if kind == "outage" else "pause", node), Fault(end + 1, back, node)]
    return sorted(faults, key=lambda f: f.tick)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_the_vectorised_engine_is_the_pure_step_under_random_faults(small, data):
    """The engine's fast path (every sensor and run at once) against the pure step, sensor by sensor, under the
    network the engine says it had (replay): x, every sensor's estimate and u to 1e-12."""
    faults = data.draw(fault_patterns(small))
    try:
        lf = LinkFaults(small, faults)
    except FaultError:
        assume(False)   # (a combination the engine refuses, in one line: not this test's business)
    res = simulate(small, runs=1, faults=lf)
    realised = engine_realised(res, lf)
    rep = replay(small, realised, draw_run(small, 0), list(map(int, res.own_first["u_from"]))
                 if res.own_first is not None else None)
    np.testing.assert_allclose(rep.x, res.x[:, 0], rtol=0, atol=1e-12)
    known = ~np.isnan(res.xhat_first)
    np.testing.assert_allclose(rep.xhat[known], res.xhat_first[known], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.u, res.u[:, 0], rtol=0, atol=1e-12)


def test_the_per_sensor_loop_steps_every_sensor_through_it(small):
    """simulate_per_sensor is the pure step for every sensor, the rounds synchronous: the vectorised engine's run."""
    from tasknet.model.simulate import simulate_per_sensor

    nbrs = neighbours(small.adjacency)
    lf = LinkFaults(small, [Fault(20, "cut", "sensor/1", peer=f"sensor/{int(nbrs[0][0]) + 1}")])
    loop, vec = simulate_per_sensor(small, faults=lf), simulate(small, runs=1, faults=lf)
    np.testing.assert_allclose(loop.xhat_first, vec.xhat_first, rtol=0, atol=1e-12)
