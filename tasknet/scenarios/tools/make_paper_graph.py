"""Generate the 30-node sensor graph of scenarios/paper.toml.

The paper (Section 5, Fig. 3) gives only the spectrum of its graph:
lambda_2(L) = 0.17 and lambda_max(L) = 6.66.  This script places 30 nodes on
a jittered 6 x 5 grid in a 2.4 x 1 rectangle (seeded), starts from the
6 x 5 grid graph and hill-climbs over single edge additions/removals
between nodes closer than 0.75 (keeping the graph connected and the maximum
degree <= 5) until both eigenvalues are within 0.5% of the targets and the
estimation-error map of Algorithm 2 with L = 1 (model/bounds.py,
error_map) is Schur stable for every sensor as s(t): the spectrum alone does
not decide that, and the paper reports a converging estimation error.  It
prints the TOML lines pasted into scenarios/paper.toml.

    python scenarios/tools/make_paper_graph.py [--seed 3]
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

TARGET_L2, TARGET_LMAX = 0.17, 6.66


def laplacian(n: int, edges: set[tuple[int, int]]) -> np.ndarray:
    lap = np.zeros((n, n))
    for i, j in edges:
        lap[i, j] = lap[j, i] = -1.0
    np.fill_diagonal(lap, -lap.sum(axis=1))
    return lap


def spectrum(n: int, edges: set[tuple[int, int]]) -> tuple[float, float]:
    ev = np.linalg.eigvalsh(laplacian(n, edges))
    return float(ev[1]), float(ev[-1])


# Section 5's system: sensors 1-10 see x1 + x2, 11-20 see x1, 21-30 see x2; G_i = (0.34, 0.54)^T.
A = np.array([[1.01, 0.05], [0.0, 1.01]])
BK = np.diag([-0.6, -0.7])
C_ROWS = [np.array([[1.0, 1.0]])] * 10 + [np.array([[1.0, 0.0]])] * 10 + [np.array([[0.0, 1.0]])] * 10
GAIN = np.array([[0.34], [0.54]])


def worst_error_radius(n: int, edges: set[tuple[int, int]], alpha: float = 0.29) -> float:
    """max over s of the spectral radius of the stacked error map with L = 1 (see model/bounds.py)."""
    mixing = np.kron(np.eye(n) - alpha * laplacian(n, edges), np.eye(2))
    local = np.zeros((2 * n, 2 * n))
    for i in range(n):
        local[2 * i:2 * i + 2, 2 * i:2 * i + 2] = A + BK - GAIN @ C_ROWS[i]
    worst = 0.0
    for s in range(n):
        m = local.copy()
        m[:, 2 * s:2 * s + 2] -= np.tile(BK, (n, 1))
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(mixing @ m)))))
    return worst


def cost(n: int, edges: set[tuple[int, int]]) -> float:
    l2, lmax = spectrum(n, edges)
    spectral = (l2 / TARGET_L2 - 1.0) ** 2 + (lmax / TARGET_LMAX - 1.0) ** 2
    if spectral > 1e-3:
        return spectral + 1.0
    return spectral + 10.0 * max(0.0, worst_error_radius(n, edges) - 0.995)


def max_degree(n: int, edges: set[tuple[int, int]]) -> int:
    deg = np.zeros(n, dtype=int)
    for i, j in edges:
        deg[i] += 1
        deg[j] += 1
    return int(deg.max())


def search(seed: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    rng = np.random.default_rng(seed)
    cols, rows = 6, 5
    grid = np.array([(c * 2.4 / (cols - 1), r / (rows - 1)) for r in range(rows) for c in range(cols)])
    pos = grid + rng.uniform(-0.08, 0.08, grid.shape)
    n = len(pos)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    candidates = [(i, j) for i, j in itertools.combinations(range(n), 2) if dist[i, j] < 0.75]
    edges = {(r * cols + c, r * cols + c + 1) for r in range(rows) for c in range(cols - 1)}
    edges |= {(r * cols + c, (r + 1) * cols + c) for r in range(rows - 1) for c in range(cols)}
    best = cost(n, edges)
    for _ in range(20000):
        i, j = candidates[rng.integers(len(candidates))]
        trial = set(edges)
        trial.symmetric_difference_update({(i, j)})
        if max_degree(n, trial) > 5 or spectrum(n, trial)[0] < 1e-9:
            continue
        c = cost(n, trial)
        if c <= best:
            edges, best = trial, c
        if best < 2.5e-5:
            break
    return pos, sorted(edges)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    seed = parser.parse_args().seed
    pos, edges = search(seed)
    l2, lmax = spectrum(len(pos), set(edges))
    radius = worst_error_radius(len(pos), set(edges))
    print(f"# seed {seed}: lambda_2 = {l2:.4f}, lambda_max = {lmax:.4f}, {len(edges)} edges, "
          f"worst error-map radius {radius:.4f}")
    print("edges = [" + ", ".join(f"[{i + 1}, {j + 1}]" for i, j in edges) + "]")
    print("positions = [" + ", ".join(f"[{x:.3f}, {y:.3f}]" for x, y in pos) + "]")


if __name__ == "__main__":
    main()
