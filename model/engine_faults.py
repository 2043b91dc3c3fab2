"""Faults in the engine: a faults file's link faults applied at exact ticks, vectorised over the runs.

Interpretation I26 (docs/interpretations.md): a link fault scripted for tick k acts on step k of Algorithm 2,
xhat(k) -> xhat(k+1), and on every later step until it is healed.  A cut of the link between sensors i and j
means neither sums the other's iterates in any round of those steps (line 6 of Algorithm 2 over the graph
without the edge); a heal at tick h restores the edge from step h on.  Every run of a Monte Carlo batch has the
same faults, so a step's consensus is one matrix for all of them: I - alpha L(G_k), the Laplacian of the graph
the step had.

What only costs time in lock-step is accepted as nothing to apply: a delay without loss (lock-step waits for
every message) and a freeze (within the grace it only costs time; the cluster shows it equal to the engine,
tests/test_whole_system.py).  Every other kind is refused in one line for now: kills, pauses, restarts and
losses change who steps and what arrives in ways the engine does not model yet.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tasknet.model.faults import Fault, FaultError
from tasknet.model.graph import consensus_matrix, laplacian

LINK_KINDS = ("cut", "heal")
TIMING_ONLY = ("freeze",)   # ... and "delay" without loss


def sensor_index(node: str) -> int:
    """0-based index of "sensor/<i>"."""
    return int(node.split("/", 1)[1]) - 1


class LinkFaults:
    """The graph each step has under a fault schedule: cut edges as of step k, and its consensus matrix."""

    def __init__(self, adjacency: np.ndarray, alpha: float, faults: Sequence[Fault]) -> None:
        self.adjacency = np.asarray(adjacency, dtype=float)
        self.alpha = alpha
        self.events = [f for f in sorted(faults, key=lambda f: f.tick) if f.action in LINK_KINDS]
        for k, f in enumerate(faults):
            refused = _refusal(f)
            if refused:
                raise FaultError(f"faults[{k}].action: {refused}")
        self._nominal = consensus_matrix(laplacian(self.adjacency), alpha)
        self._cache: dict[frozenset[tuple[int, int]], np.ndarray] = {}

    @property
    def any(self) -> bool:
        return bool(self.events)

    def cut_at(self, t: int) -> frozenset[tuple[int, int]]:
        """The edges (i < j) cut in step t."""
        cut: set[tuple[int, int]] = set()
        for f in self.events:
            if f.tick > t:
                break
            if not f.node.startswith("sensor/"):
                continue
            i = sensor_index(f.node)
            if f.peer:
                j = sensor_index(f.peer)
                edge = (min(i, j), max(i, j))
                if f.action == "cut":
                    cut.add(edge)
                else:
                    cut.discard(edge)
            elif f.action == "heal":   # every link fault of the node
                cut = {e for e in cut if i not in e}
        return frozenset(cut)

    def mixing(self, t: int) -> np.ndarray:
        """I - alpha L of the graph step t has."""
        cut = self.cut_at(t)
        if not cut:
            return self._nominal
        if cut not in self._cache:
            adj = self.adjacency.copy()
            for i, j in cut:
                adj[i, j] = adj[j, i] = 0.0
            self._cache[cut] = consensus_matrix(laplacian(adj), self.alpha)
        return self._cache[cut]

    def summed(self, t: int, i: int, neighbours: Sequence[int]) -> tuple[int, ...]:
        """The neighbours sensor i sums in each round of step t (model/realised.Step's view of the same graph)."""
        cut = self.cut_at(t)
        return tuple(j for j in neighbours if (min(i, j), max(i, j)) not in cut)


def _refusal(f: Fault) -> str | None:
    """Why the engine does not apply this fault (None: it does, or it only costs time)."""
    if f.action in LINK_KINDS:
        if f.action == "cut" or f.node.startswith("sensor/"):
            return None
        return f"heal {f.node}: the engine heals only sensors' links (a delay of {f.node} only costs time)"
    if f.action in TIMING_ONLY or (f.action == "delay" and f.loss == 0):
        return None
    what = f"{f.action} with loss" if f.action == "delay" else f.action
    return f"{what} is not applied by the engine yet (only link cuts and heals): run it with `tasknet up`"
