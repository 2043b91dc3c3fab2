"""Algorithm 1: every branch of the switching state machine, and the center's tick."""

import numpy as np

from tasknet.model.law import CenterLaw
from tasknet.model.switching import EVENT, NO_SWITCH, TIMEOUT, SwitchState, event_bound, is_complete, switch_step

R = np.array([10.0])


def step(state, t, f, dwell=1, length=100, stages=3):
    return switch_step(state, t, np.array([f]), R, np.array([dwell]), np.array([length]), stages)


def test_event_with_dwell_one_switches_at_once():
    st, cause = step(SwitchState.initial(1, 0), 5, 9.0)
    assert cause[0] == EVENT and st.eta[0] == 1 and st.t_eta[0] == 6
    assert st.dwell_count[0] == 0  # the next target's dwell set starts empty


def test_outside_ball_and_before_timeout_does_nothing():
    st, cause = step(SwitchState.initial(1, 0), 5, 10.5)
    assert cause[0] == NO_SWITCH and st.eta[0] == 0 and st.t_eta[0] == 0


def test_f_equal_to_radius_counts_as_inside():
    _, cause = step(SwitchState.initial(1, 0), 5, 10.0)
    assert cause[0] == EVENT


def test_dwell_needs_consecutive_ticks():
    st = SwitchState.initial(1, 0)
    st, c = step(st, 3, 1.0, dwell=3)
    assert c[0] == NO_SWITCH and st.dwell_count[0] == 1
    st, c = step(st, 4, 1.0, dwell=3)
    assert c[0] == NO_SWITCH and st.dwell_count[0] == 2
    st, c = step(st, 5, 50.0, dwell=3)          # leaves the ball: the set is not extended
    assert c[0] == NO_SWITCH
    st, c = step(st, 6, 1.0, dwell=3)           # t-1 not in the set: restart at {t}
    assert c[0] == NO_SWITCH and st.dwell_count[0] == 1
    st, c = step(st, 7, 1.0, dwell=3)
    st, c = step(st, 8, 1.0, dwell=3)
    assert c[0] == EVENT and st.t_eta[0] == 9


def test_timeout_at_end_of_reference():
    st = SwitchState.initial(1, 4)               # t_0 = T_u = 4
    st, c = step(st, 4 + 100 - 2, 50.0)
    assert c[0] == NO_SWITCH
    st, c = step(st, 4 + 100 - 1, 50.0)          # t = T_{0,1} + t_0 - 1
    assert c[0] == TIMEOUT and st.eta[0] == 1 and st.t_eta[0] == 104


def test_timeout_also_when_inside_but_dwell_unmet():
    """Interpretation I2: the last reference tick switches even if f <= R but the dwell is short."""
    st = SwitchState.initial(1, 0)
    st, c = step(st, 98, 1.0, dwell=5)
    st, c = step(st, 99, 1.0, dwell=5)
    assert c[0] == TIMEOUT


def test_completion_after_last_stage_and_no_more_switches():
    st = SwitchState(eta=np.array([2]), t_eta=np.array([0]), dwell_count=np.array([0]), dwell_last=np.array([-2]))
    st, c = step(st, 3, 1.0)
    assert c[0] == EVENT and is_complete(st, 3)[0]
    st2, c2 = step(st, 4, 1.0)
    assert c2[0] == NO_SWITCH and st2.eta[0] == 3


def test_runs_switch_independently():
    st = SwitchState.initial(3, 0)
    st, c = switch_step(st, 0, np.array([1.0, 20.0, 1.0]), np.full(3, 10.0), np.array([1, 1, 2]),
                        np.array([1, 1, 5]), 2)
    assert list(c) == [EVENT, TIMEOUT, NO_SWITCH]
    assert list(st.eta) == [1, 1, 0]


def test_event_bound_is_min_of_both_controlled_ball_tests():
    target = np.array([3.0, 4.0])
    f = event_bound(1.0, np.array([2.0]), np.zeros((1, 2)), target[None, :] + [[0.5, 0.0]], target)
    assert f[0] == min(1.0 + 5.0, 2.0 + 0.5)


def test_center_law_no_control_and_no_switching_before_t_u(small):
    law = CenterLaw(small, 1)
    for t in range(small.T_u):
        d = law.tick(t, np.zeros((1, 3)))
        assert np.all(d.u == 0) and d.cause[0] == NO_SWITCH
        np.testing.assert_array_equal(d.r[0], small.ball_centers[0])
    d = law.tick(small.T_u, np.ones((1, 3)))
    assert np.any(d.u != 0)


def test_center_law_restarts_phi_at_a_switch(small):
    law = CenterLaw(small, 1)
    tb = law.bounds
    t = 0
    while True:
        d = law.tick(t, small.references[0].r[min(max(t - small.T_u, 0), 59)][None, :])
        if d.cause[0] != NO_SWITCH:
            break
        t += 1
    nxt = law.tick(t + 1, small.ball_centers[1][None, :])
    expected = np.sqrt(tb.lambda_max_Pstar * small.ball_radii[1] ** 2 / tb.lambda_min_Pstar)
    assert nxt.phi[0] == expected  # phi(t_eta) = sqrt(lmax/lmin) R_eta: the sum is empty again
