"""Sensor graph: Laplacian, spectrum, consensus weight alpha (Section 2.1)."""

from __future__ import annotations

import numpy as np


def adjacency(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    """0-1 adjacency matrix of an undirected graph; edges are 0-based pairs."""
    adj = np.zeros((n_nodes, n_nodes))
    if len(edges):
        adj[edges[:, 0], edges[:, 1]] = 1.0
        adj[edges[:, 1], edges[:, 0]] = 1.0
    return adj


def laplacian(adj: np.ndarray) -> np.ndarray:
    """L = D - A (Section 2.1)."""
    return np.diag(adj.sum(axis=1)) - adj


def spectrum(lap: np.ndarray) -> tuple[float, float]:
    """(lambda_2(L), lambda_max(L)); the graph is connected iff lambda_2 > 0."""
    ev = np.linalg.eigvalsh(lap)
    lambda2 = float(ev[1]) if len(ev) > 1 else 0.0
    return lambda2, float(ev[-1])


def is_connected(adj: np.ndarray) -> bool:
    """Breadth-first reachability from node 0 (exact, unlike a spectral test)."""
    n = len(adj)
    if n == 0:
        return False
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        frontier = (adj[frontier].sum(axis=0) > 0) & ~seen
        seen |= frontier
    return bool(seen.all())


def alpha_max(lap: np.ndarray) -> float:
    """2 / lambda_max(L): consensus converges for 0 < alpha < this (inf for a lone sensor, L = 0)."""
    lambda_max = spectrum(lap)[1]
    return 2.0 / lambda_max if lambda_max > 0 else float("inf")


def default_alpha(lap: np.ndarray) -> float:
    """alpha = 2 / (lambda_2 + lambda_max), the choice of Section 5 (1 for a lone sensor: L = 0)."""
    lambda2, lambda_max = spectrum(lap)
    return 2.0 / (lambda2 + lambda_max) if lambda_max > 0 else 1.0


def consensus_matrix(lap: np.ndarray, alpha: float) -> np.ndarray:
    """I_N - alpha L: one consensus round of Algorithm 2 applied to all sensors."""
    return np.eye(len(lap)) - alpha * lap


def neighbours(adj: np.ndarray) -> list[np.ndarray]:
    """N_i for every sensor, as 0-based index arrays."""
    return [np.flatnonzero(row) for row in adj]
