"""Generate the paper's system with N sensors: scenarios/paper-n100.toml, paper-n300.toml (and the bench's N sweep).

The same plant, noise, gains, tasks and stages as scenarios/paper.toml (Section 5); the sensors
are N points placed uniformly (seeded) in a 2.4 x 1 rectangle like the paper's Fig. 3, linked when
closer than the radius that gives a mean degree of about 3 (the paper's graph: 46 edges on 30 nodes,
mean 3.07), then joined into one component by the shortest edge between components, repeatedly.
Sensors 1..N/3 see x1 + x2, the next third x1, the rest x2; s(t) is the sensor nearest to 1, N/2
and N whose estimation-error map at L = 1 is Schur (model/bounds.error_map: the sparse graph does not
make every sensor a good s(t)).  alpha is left to the scenario's default, 2 / (lambda_2 + lambda_max).

    python scenarios/tools/make_sized.py 100 > scenarios/paper-n100.toml
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

PAPER = Path(__file__).resolve().parents[1] / "paper.toml"
MEAN_DEGREE = 3.0
WIDTH = 2.4


def sized_graph(n: int, seed: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Positions (n, 2) and 0-based edges of a connected geometric graph of mean degree about 3."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 1, (n, 2)) * [WIDTH, 1.0]
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    radius = np.sqrt(MEAN_DEGREE * WIDTH / (np.pi * (n - 1)))   # expected degree n pi r^2 / area
    edges = {(i, j) for i in range(n) for j in range(i + 1, n) if dist[i, j] < radius}
    while True:
        parts = _components(n, edges)
        if len(parts) == 1:
            return pos, sorted(edges)
        first = parts[0]
        rest = [k for k in range(n) if k not in first]
        sub = dist[np.ix_(sorted(first), rest)]
        a, b = np.unravel_index(np.argmin(sub), sub.shape)
        i, j = sorted((sorted(first)[a], rest[b]))
        edges.add((int(i), int(j)))


def _components(n: int, edges: set[tuple[int, int]]) -> list[set[int]]:
    nbrs: dict[int, list[int]] = {k: [] for k in range(n)}
    for i, j in edges:
        nbrs[i].append(j)
        nbrs[j].append(i)
    seen: set[int] = set()
    parts = []
    for k in range(n):
        if k in seen:
            continue
        part, stack = set(), [k]
        while stack:
            v = stack.pop()
            if v not in part:
                part.add(v)
                stack.extend(nbrs[v])
        seen |= part
        parts.append(part)
    return parts


def sized_scenario(n: int, seed: int | None = None) -> str:
    """The TOML text of the paper's scenario with n sensors (seed: the graph's, default n)."""
    pos, edges = sized_graph(n, n if seed is None else seed)
    third = n // 3
    groups = [(1, third, "[[1.0, 1.0]]"), (third + 1, 2 * third, "[[1.0, 0.0]]"), (2 * third + 1, n, "[[0.0, 1.0]]")]
    text = PAPER.read_text()
    text = re.sub(r'^name = .*$', f'name = "paper-n{n}"', text, count=1, flags=re.M)
    text = re.sub(r'^description = .*$', f'description = "Section 5\'s system with N = {n} sensors, '
                  f'n = 2, three task balls, L = 1"', text, count=1, flags=re.M)
    text = re.sub(r"\[\[sensors\]\].*?(?=\[graph\])", "".join(
        f"[[sensors]]\nids = [{a}, {b}]\nC = {c}\nG = [[0.34], [0.54]]\n\n" for a, b, c in groups), text, flags=re.S)
    text = re.sub(r"^edges = .*$", "edges = " + json.dumps([[i + 1, j + 1] for i, j in edges]), text, flags=re.M)
    text = re.sub(r"^positions = .*$", "positions = " + json.dumps(pos.round(3).tolist()), text, flags=re.M)
    text = re.sub(r"^alpha = .*\n", "", text, flags=re.M)
    text = re.sub(r"^schedule = \[.*?\].*$", "schedule = " + json.dumps(_stable_schedule(text, n)), text, flags=re.M)
    header = (f"# The paper's system (scenarios/paper.toml) with {n} sensors on a connected random geometric graph,\n"
              f"# made by scenarios/tools/make_sized.py {n}: {len(edges)} edges, "
              f"mean degree {2 * len(edges) / n:.2f}.\n")
    return header + text


def _stable_schedule(text: str, n: int, radius: float = 0.995) -> list[int]:
    """For each of 1, n/2, n, the nearest sensor id whose error map (L = 1) has spectral radius < radius."""
    import sys
    import tempfile

    sys.path.insert(0, str(PAPER.parents[1]))
    from tasknet.model.bounds import error_map_radii
    from tasknet.model.system import load_scenario

    with tempfile.NamedTemporaryFile("w", suffix=".toml") as f:
        f.write(re.sub(r"^schedule = \[.*?\].*$", "schedule = [1, 1, 1]", text, flags=re.M))
        f.flush()
        sc = load_scenario(f.name, check_bounds=False)
    chosen = []
    for want in (1, n // 2, n):
        for cand in sorted(range(1, n + 1), key=lambda k: (abs(k - want), k)):
            if error_map_radii(sc, np.array([cand - 1]))[cand] < radius:
                chosen.append(cand)
                break
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", type=int)
    parser.add_argument("--seed", type=int)
    args = parser.parse_args()
    print(sized_scenario(args.n, args.seed), end="")


if __name__ == "__main__":
    main()
