import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tasknet.model.reference import (
    ReferenceTable,
    UnreachableError,
    minimum_energy_reference,
    reachability_matrix,
    step_residual,
)


def _check_eq4(ref, a, b, start, goal, tol):
    assert np.array_equal(ref.r[0], start)           # r(1) = c_i
    assert np.array_equal(ref.r[-1], goal)           # r(T) = c_{i+1}
    scale = max(1.0, np.abs(ref.r).max())
    assert step_residual(ref, a, b) <= tol * scale   # r(k+1) = A r(k) + B u(k)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 4), p=st.integers(1, 3), length=st.integers(2, 60))
def test_eq4_holds_for_random_reachable_pairs(seed, n, p, length):
    rng = np.random.default_rng(seed)
    a = rng.normal(scale=0.6, size=(n, n))
    a /= max(1.0, np.abs(np.linalg.eigvals(a)).max() / 1.1)  # unstable allowed, not 1e12-sized states
    b = rng.normal(size=(n, p))
    gamma = reachability_matrix(a, b, length - 1)
    start = rng.normal(scale=10, size=n)
    goal = np.linalg.matrix_power(a, length - 1) @ start + gamma @ rng.normal(size=gamma.shape[1])
    ref = minimum_energy_reference(a, b, start, goal, length)
    _check_eq4(ref, a, b, start, goal, 1e-9)
    # least energy: no other solution of Gamma u = d is shorter (compare with the pseudo-inverse)
    d = goal - np.linalg.matrix_power(a, length - 1) @ start
    best = np.linalg.lstsq(gamma, d, rcond=None)[0]
    assert np.linalg.norm(ref.u[:-1]) <= np.linalg.norm(best) * (1 + 1e-4) + 1e-9  # the end-point fix costs little


def test_paper_references_hold_eq4_to_1e9(paper):
    for k, ref in enumerate(paper.references):
        assert ref.length == paper.stage_lengths[k]
        _check_eq4(ref, paper.A, paper.B, paper.ball_centers[k], paper.ball_centers[k + 1], 1e-12)


def test_non_invertible_b_reference(small):
    assert small.B.shape == (3, 1)
    for k, ref in enumerate(small.references):
        _check_eq4(ref, small.A, small.B, small.ball_centers[k], small.ball_centers[k + 1], 1e-12)


def test_hold_input_keeps_the_goal():
    a = np.array([[1.01, 0.05], [0.0, 1.01]])
    ref = minimum_energy_reference(a, np.eye(2), np.zeros(2), np.array([3.0, 4.0]), 10)
    np.testing.assert_allclose(a @ ref.r[-1] + ref.u[-1], ref.r[-1], atol=1e-12)


def test_unreachable_goal_is_a_clear_error():
    a = np.eye(2)
    b = np.array([[0.0], [1.0]])  # x1 can never move
    with pytest.raises(UnreachableError, match="misses the centre"):
        minimum_energy_reference(a, b, np.zeros(2), np.array([1.0, 0.0]), 50)
    with pytest.raises(UnreachableError, match="length 1"):
        minimum_energy_reference(a, b, np.zeros(2), np.array([0.0, 1.0]), 1)


def test_reference_table_lookup_clamps_and_holds_after_completion(paper):
    table = ReferenceTable.build(paper.references, paper.A, paper.B)
    r, u = table.lookup(np.array([0, 1, 3]), 905, np.array([0, 900, 0]))
    np.testing.assert_array_equal(r[0], paper.references[0].r[-1])    # clamped to the stage's end
    np.testing.assert_array_equal(r[1], paper.references[1].r[5])
    np.testing.assert_array_equal(r[2], paper.ball_centers[-1])        # complete: hold c_k*
    r0, _ = table.lookup(np.array([0]), -3, np.array([0]))             # before T_u: r_01(1) = c_0
    np.testing.assert_array_equal(r0[0], paper.ball_centers[0])


def test_reference_table_lookup_one_equals_lookup(paper):
    table = ReferenceTable.build(paper.references, paper.A, paper.B)
    for eta, t, t_eta in [(0, 905, 0), (1, 905, 900), (3, 905, 0), (0, -3, 0), (2, 1500, 1100), (9, 4, 2)]:
        r, u = table.lookup(np.array([eta]), t, np.array([t_eta]))
        r1, u1 = table.lookup_one(eta, t, t_eta)
        np.testing.assert_array_equal(r1, r[0])
        np.testing.assert_array_equal(u1, u[0])
