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
    return alpha_max_of(spectrum(lap)[1])


def alpha_max_of(lambda_max: float) -> float:
    """2 / lambda_max(L), from lambda_max (inf for L = 0)."""
    return 2.0 / lambda_max if lambda_max > 0 else float("inf")


def default_alpha(lap: np.ndarray) -> float:
    """alpha = 2 / (lambda_2 + lambda_max), the choice of Section 5 (1 for a lone sensor: L = 0)."""
    return default_alpha_of(*spectrum(lap))


def default_alpha_of(lambda2: float, lambda_max: float) -> float:
    """2 / (lambda_2 + lambda_max), from the two eigenvalues (1 for L = 0)."""
    return 2.0 / (lambda2 + lambda_max) if lambda_max > 0 else 1.0


def consensus_matrix(lap: np.ndarray, alpha: float) -> np.ndarray:
    """I_N - alpha L: one consensus round of Algorithm 2 applied to all sensors."""
    return np.eye(len(lap)) - alpha * lap


def neighbours(adj: np.ndarray) -> list[np.ndarray]:
    """N_i for every sensor, as 0-based index arrays."""
    return [np.flatnonzero(row) for row in adj]


def cut_edges(adj: np.ndarray, parts: np.ndarray) -> int:
    """Edges whose two ends lie in different parts."""
    i, j = np.nonzero(np.triu(adj))
    return int(np.sum(parts[i] != parts[j]))


def balanced_parts(adj: np.ndarray, k: int) -> np.ndarray:
    """Part 0..k-1 of each node: sizes differ by at most one, few edges cut (host placement, issue 12).

    Spectral order (the Fiedler vector of each connected piece, pieces one after another), cut into k
    consecutive chunks, then greedy swaps of two nodes in different parts while one lowers the cut."""
    n = adj.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"cannot split {n} nodes into {k} parts")
    order = _spectral_order(adj)
    sizes = [n // k + (1 if p < n % k else 0) for p in range(k)]
    parts = np.empty(n, dtype=int)
    parts[order] = np.repeat(np.arange(k), sizes)
    nbr = neighbours(adj)
    improved = True
    while improved and k > 1:
        improved = False
        for a in range(n):
            for b in range(a + 1, n):
                pa, pb = parts[a], parts[b]
                if pa == pb:
                    continue
                # cut change if a and b trade places (their own edge stays cut either way)
                gain = (sum(parts[j] == pb for j in nbr[a] if j != b) - sum(parts[j] == pa for j in nbr[a])
                        + sum(parts[j] == pa for j in nbr[b] if j != a) - sum(parts[j] == pb for j in nbr[b]))
                if gain > 0:
                    parts[a], parts[b] = pb, pa
                    improved = True
    return parts


def _spectral_order(adj: np.ndarray) -> np.ndarray:
    n = adj.shape[0]
    seen = np.zeros(n, dtype=bool)
    order: list[int] = []
    for start in range(n):
        if seen[start]:
            continue
        piece, frontier = [start], [start]
        seen[start] = True
        while frontier:
            nxt = [int(j) for i in frontier for j in np.nonzero(adj[i])[0] if not seen[j]]
            for j in nxt:
                seen[j] = True
            piece += list(dict.fromkeys(nxt))
            frontier = list(dict.fromkeys(nxt))
        idx = np.array(sorted(piece))
        if len(idx) > 2:
            _, vecs = np.linalg.eigh(laplacian(adj[np.ix_(idx, idx)]))
            idx = idx[np.argsort(vecs[:, 1], kind="stable")]
        order += [int(i) for i in idx]
    return np.array(order)
