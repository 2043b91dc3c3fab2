import numpy as np

from tasknet.model.graph import (
    adjacency,
    consensus_matrix,
    default_alpha,
    is_connected,
    laplacian,
    neighbours,
    spectrum,
)


def test_paper_graph_spectrum_within_two_percent_of_section_5(paper):
    lambda2, lambda_max = spectrum(paper.laplacian)
    assert abs(lambda2 / 0.17 - 1) < 0.02
    assert abs(lambda_max / 6.66 - 1) < 0.02
    assert is_connected(paper.adjacency)
    assert paper.n_sensors == 30 and paper.positions.shape == (30, 2)


def test_default_alpha_is_two_over_spectrum_sum_and_paper_rounds_it(paper):
    lambda2, lambda_max = spectrum(paper.laplacian)
    assert default_alpha(paper.laplacian) == 2 / (lambda2 + lambda_max)
    assert abs(default_alpha(paper.laplacian) - 0.29) < 0.005
    assert paper.alpha == 0.29


def test_laplacian_of_a_path_and_disconnection():
    edges = np.array([[0, 1], [1, 2]])
    lap = laplacian(adjacency(3, edges))
    np.testing.assert_array_equal(lap, [[1, -1, 0], [-1, 2, -1], [0, -1, 1]])
    lambda2, lambda_max = spectrum(lap)
    assert np.isclose(lambda2, 1.0) and np.isclose(lambda_max, 3.0)
    assert is_connected(adjacency(3, edges))
    assert not is_connected(adjacency(4, edges))
    assert [list(nb) for nb in neighbours(adjacency(3, edges))] == [[1], [0, 2], [1]]


def test_consensus_matrix_preserves_the_average():
    rng = np.random.default_rng(0)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]])
    mixing = consensus_matrix(laplacian(adjacency(4, edges)), 0.3)
    x = rng.normal(size=(4, 2))
    np.testing.assert_allclose((mixing @ x).mean(axis=0), x.mean(axis=0), atol=1e-14)
