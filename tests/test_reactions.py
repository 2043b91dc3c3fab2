"""The roles' fault reactions as the pure objects they are, without Zenoh (issue 43, step 7): the center's late
estimate (center/late.py, I23), the plant's held input (plant/process.HeldInput, I23), a rejoiner's open-loop
prediction (agents/rejoin.Predictor).  Failover's read is tests/test_center_read.py, the sensor's step
tests/test_sensor_step.py."""

from __future__ import annotations

import numpy as np
import pytest

from tasknet.agents.rejoin import Predictor
from tasknet.bus.counters import Counters
from tasknet.center.late import LateEstimate
from tasknet.model.estimator import prediction
from tasknet.model.law import open_loop
from tasknet.model.realised import CHAIN
from tasknet.model.reference import ReferenceTable
from tasknet.plant.process import HeldInput

X1 = np.array([0.3, -0.1, 0.05])   # (the small scenario's state is 3-dimensional, its input 1)
X9 = np.array([9.0, 9.0, 9.0])


def _u(k: float) -> np.ndarray:
    return np.array([k])


def test_an_estimate_in_time_is_read_as_it_is_and_named_its_source(small):
    late = LateEstimate()
    x = X1
    assert late.read(7, x, 4) is x and late.source == (4, 7) and late.newest == 7


def test_without_one_the_center_predicts_open_loop_from_its_last(small):
    late, counters = LateEstimate(), Counters()
    late.read(7, X1, 4)
    late.sent(7, _u(0.5))
    got = late.predict(counters, small, 8, X1, _u(0.5))
    assert np.allclose(got, small.A @ X1 + small.B @ _u(0.5), rtol=0, atol=1e-15)
    assert late.source == (CHAIN, 7) and counters.reseeded == 0


def test_an_estimate_that_came_late_reseeds_the_prediction_through_the_u_sent_since(small):
    """I23: s(t)'s estimate for tick 8 came when 8 was done; at 11 the center predicts from it through u(8..10),
    not from its own chain, and names it as the source."""
    late, counters = LateEstimate(), Counters()
    late.read(7, X9, 4)
    for k in range(7, 11):
        late.sent(k, _u(0.1 * k))
    late.offer(8, X1, 2)
    late.offer(6, 5 * X9, 2)   # (older than what the center rests on: ignored)
    got = late.predict(counters, small, 11, X9, _u(1.0))
    want = open_loop(X1, [_u(0.8), _u(0.9), _u(1.0)], small.A, small.B)
    assert np.allclose(got, want, rtol=0, atol=1e-15)
    assert late.source == (2, 8) and late.newest == 8 and counters.reseeded == 1
    chain = late.predict(counters, small, 12, got, _u(1.1))   # (used once: then the chain again)
    assert late.source == (CHAIN, 8) and counters.reseeded == 1
    assert np.allclose(chain, small.A @ got + small.B @ _u(1.1), rtol=0, atol=1e-15)


def test_a_late_estimate_past_the_kept_inputs_is_not_predicted_from(small):
    late, counters = LateEstimate(), Counters()
    for k in range(0, 3 * LateEstimate.KEEP):
        late.sent(k, _u(0.0))
    late.offer(1, X1, 2)   # (u(1) no longer kept)
    late.predict(counters, small, 3 * LateEstimate.KEEP, X9, _u(0.0))
    assert late.source == (CHAIN, -1) and counters.reseeded == 0


def test_the_plant_holds_its_last_u_when_u_t_does_not_come():
    hold = HeldInput()
    assert np.array_equal(hold.held([1, 0, 2, 2], 1)[0], np.zeros(1)) and hold.stale   # (before any u: zeros)
    hold.applied(4, _u(0.4))
    u, decision = hold.held([1, 0, 2, 2], 1)
    assert u[0] == pytest.approx(0.4) and decision == [1, 0, 2, 2] and hold.stale and hold.applied_at == 4
    hold.applied(5, _u(0.5))
    assert not hold.stale


def test_a_u_that_came_late_is_held_with_its_decision_if_newer_than_the_one_held():
    """I23: u(5) came when the plant was at 7, after it had held u(4): at 7 it holds u(5) and its decision; a
    late u older than the applied one, or one for the tick now current, does not count."""
    hold = HeldInput()
    hold.applied(4, _u(0.4))
    hold.came_late(3, _u(0.3), [9, 9, 9, 9], current=7)   # (older than the one applied)
    hold.came_late(7, _u(0.7), [8, 8, 8, 8], current=7)   # (the current tick's: not late)
    hold.came_late(5, _u(0.5), [2, 100, 3, 3], current=7)
    u, decision = hold.held([1, 0, 2, 2], 1)
    assert u[0] == pytest.approx(0.5) and decision == [2, 100, 3, 3] and hold.applied_at == 5
    u, decision = hold.held([1, 0, 2, 2], 1)   # (then it goes on holding u(5), with the decision it is given)
    assert u[0] == pytest.approx(0.5) and decision == [1, 0, 2, 2]


def test_a_rejoiners_prediction_is_algorithm_2_without_inputs_on_its_last_tick(small):
    """agents/rejoin.Predictor: xhat(t) carried to tau by prediction() on the last tick(t)'s (eta, t_eta), step by
    step, and `how` is the record the realised map reads (its steps predicted from t, on that tick)."""
    table = ReferenceTable.build(small.references, small.A, small.B)
    t, tau, tick = small.T_u - 2, small.T_u + 5, {"eta": 0, "t_eta": int(small.T_u)}
    xhat = X1
    got = Predictor(small, table, t, xhat, tick)(tau)
    want = xhat
    for k in range(t, tau):
        r, u_r = table.lookup_one(0, k, int(small.T_u))
        want = prediction(want, r, u_r, k >= small.T_u, small.A, small.B, small.K)
    assert np.allclose(got, want, rtol=0, atol=1e-15)
    assert not np.allclose(got, open_loop(xhat, [np.zeros(small.p)] * (tau - t), small.A, small.B))   # (K acts)
    assert Predictor(small, table, t, xhat, tick).how == {"seed": "own", "from": t, "tk": [0, int(small.T_u)]}
