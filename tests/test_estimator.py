"""Algorithm 2: the vectorised step and the per-sensor step a sensor process calls must agree."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tasknet.model import estimator
from tasknet.model.graph import adjacency, consensus_matrix, laplacian, neighbours
from tasknet.model.law import control_law


def _random_setup(rng, n_sensors, n, p, m_max):
    dims = rng.integers(1, m_max + 1, n_sensors)
    C = tuple(rng.normal(size=(m, n)) for m in dims)
    G = tuple(rng.normal(scale=0.3, size=(n, m)) for m in dims)
    pairs = [(i, (i + 1) % n_sensors) for i in range(n_sensors)] + [(0, n_sensors // 2)]
    edges = np.array(sorted({(min(a, b), max(a, b)) for a, b in pairs if a != b}))
    adj = adjacency(n_sensors, edges)
    A, B, K = rng.normal(size=(n, n)), rng.normal(size=(n, p)), rng.normal(size=(p, n))
    return dims, C, G, adj, A, B, K


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_sensors=st.integers(3, 9), n=st.integers(1, 4), p=st.integers(1, 3),
       rounds=st.integers(0, 4), runs=st.integers(1, 3), control_on=st.booleans())
def test_vectorised_and_per_sensor_steps_agree(seed, n_sensors, n, p, rounds, runs, control_on):
    rng = np.random.default_rng(seed)
    dims, C, G, adj, A, B, K = _random_setup(rng, n_sensors, n, p, 3)
    alpha = 0.9 / adjacency_degree_max(adj) / 2
    g_pad, c_pad = estimator.stacked_padded_gains(G, C)
    xhat = rng.normal(size=(runs, n_sensors, n))
    y = np.zeros((runs, n_sensors, c_pad.shape[1]))
    for i, m in enumerate(dims):
        y[:, i, :m] = rng.normal(size=(runs, m))
    r, u_r = rng.normal(size=(runs, n)), rng.normal(size=(runs, p))
    vec = estimator.filter_step(xhat, y, r, u_r, control_on, A, B, K, g_pad, c_pad,
                                consensus_matrix(laplacian(adj), alpha), rounds)
    nbrs = neighbours(adj)
    for j in range(runs):
        iterates = [estimator.local_update(xhat[j, i], y[j, i, :dims[i]], r[j], u_r[j], control_on,
                                           A, B, K, G[i], C[i]) for i in range(n_sensors)]
        for _ in range(rounds):
            iterates = [estimator.consensus_step(iterates[i], np.array([iterates[k] for k in nbrs[i]]), alpha)
                        for i in range(n_sensors)]
        np.testing.assert_allclose(np.array(iterates), vec[j], rtol=1e-12, atol=1e-12)


def adjacency_degree_max(adj):
    return adj.sum(axis=1).max()


def test_predicted_control_of_s_equals_the_true_control():
    rng = np.random.default_rng(3)
    K = rng.normal(size=(2, 3))
    xhat = rng.normal(size=(5, 3))
    r, u_r = rng.normal(size=3), rng.normal(size=2)
    uhat = estimator.predicted_control(xhat, r, u_r, K, True)
    s = 2
    np.testing.assert_allclose(uhat[s], control_law(xhat[s], r, u_r, K, True), atol=1e-15)
    assert np.all(estimator.predicted_control(xhat, r, u_r, K, False) == 0)  # before T_u


def test_consensus_step_formula_and_isolated_sensor():
    own = np.array([1.0, 2.0])
    received = np.array([[0.0, 0.0], [2.0, 4.0], [1.0, 1.0]])
    expect = own - 0.2 * ((own - received[0]) + (own - received[1]) + (own - received[2]))
    np.testing.assert_allclose(estimator.consensus_step(own, received, 0.2), expect)
    np.testing.assert_array_equal(estimator.consensus_step(own, np.zeros((0, 2)), 0.2), own)
    np.testing.assert_allclose(estimator.consensus_step(own, list(received), 0.2), expect)   # as a sensor calls it
    np.testing.assert_array_equal(estimator.consensus_step(own, [], 0.2), own)


def test_gathered_update_is_local_update():
    rng = np.random.default_rng(9)
    for n, m, p in ((2, 1, 2), (4, 3, 2), (3, 2, 1)):
        A, B, K = rng.normal(size=(n, n)), rng.normal(size=(n, p)), rng.normal(size=(p, n))
        G_i, C_i = rng.normal(size=(n, m)), rng.normal(size=(m, n))
        for on in (False, True):
            M = estimator.local_update_matrix(A, B, K, G_i, C_i, on)
            for _ in range(20):
                xhat, y, r, u_r = rng.normal(size=n), rng.normal(size=m), rng.normal(size=n), rng.normal(size=p)
                np.testing.assert_allclose(estimator.gathered_update(M, xhat, y, r, u_r),
                                           estimator.local_update(xhat, y, r, u_r, on, A, B, K, G_i, C_i),
                                           rtol=1e-12, atol=1e-12)


def test_estimation_update_is_algorithm_2_line():
    rng = np.random.default_rng(5)
    A, B, K = rng.normal(size=(2, 2)), rng.normal(size=(2, 1)), rng.normal(size=(1, 2))
    G_i, C_i = rng.normal(size=(2, 1)), rng.normal(size=(1, 2))
    xhat, y, r, u_r = rng.normal(size=2), rng.normal(size=1), rng.normal(size=2), rng.normal(size=1)
    uhat = K @ (xhat - r) + u_r
    expect = A @ xhat + B @ uhat + G_i @ (y - C_i @ xhat)
    np.testing.assert_allclose(estimator.local_update(xhat, y, r, u_r, True, A, B, K, G_i, C_i), expect)
