"""Faults in the engine: a faults file's link faults applied at exact ticks, vectorised over the runs.

Interpretation I26 (docs/interpretations.md): a link fault scripted for tick k acts on step k of Algorithm 2,
xhat(k) -> xhat(k+1), and on every later step until it is healed.  A cut of the link between sensors i and j
means neither sums the other's iterates in any round of those steps (line 6 of Algorithm 2 over the graph
without the edge); a heal at tick h restores the edge from step h on.  Every run of a Monte Carlo batch has the
same faults, so a step's consensus is one matrix for all of them: I - alpha L(G_k), the Laplacian of the graph
the step had.

The same steps are what a cluster's sensors apply: the launcher gives each the schedule of the run's scripted
cuts (`--link-cuts`, format_cuts / parse_cuts), and a sensor drops a neighbour's iterates of a cut step and does
not wait for them (agents/inbox.py), whenever they arrive, so a lock-step cluster run with scripted cuts equals
the engine's.  Cuts given live (`tasknet cut`) act when their message arrives instead.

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


Edge = tuple[int, int]            # (i, j), i < j, 0-based
Steps = list[tuple[int, int | None]]   # [from, to) step intervals; to None: to the end of the run


def sensor_index(node: str) -> int:
    """0-based index of "sensor/<i>"."""
    return int(node.split("/", 1)[1]) - 1


def _edge(i: int, j: int) -> Edge:
    return (min(i, j), max(i, j))


def cut_intervals(faults: Sequence[Fault]) -> dict[Edge, Steps]:
    """Each edge -> the steps it is cut in, from the cuts and heals of a faults list (in tick order, a file's order
    within a tick): `cut A B` opens an interval at its tick, `heal A B` closes it, `heal A` closes all of A's."""
    open_at: dict[Edge, int] = {}
    out: dict[Edge, Steps] = {}

    def close(edge: Edge, t: int) -> None:
        start = open_at.pop(edge)
        if t > start:
            out.setdefault(edge, []).append((start, t))

    for f in sorted(faults, key=lambda f: f.tick):
        if f.action not in LINK_KINDS or not f.node.startswith("sensor/"):
            continue
        i = sensor_index(f.node)
        if f.peer:
            edge = _edge(i, sensor_index(f.peer))
            if f.action == "cut":
                open_at.setdefault(edge, f.tick)
            elif edge in open_at:
                close(edge, f.tick)
        elif f.action == "heal":
            for edge in [e for e in open_at if i in e]:
                close(edge, f.tick)
    for edge, start in open_at.items():
        out.setdefault(edge, []).append((start, None))
    return out


def is_cut(steps: Steps, step: int) -> bool:
    return any(a <= step and (b is None or step < b) for a, b in steps)


def format_cuts(intervals: dict[Edge, Steps]) -> str:
    """The schedule as the launcher passes it to the sensors: `i-j:from:to,...` (1-based ids; to empty: the end)."""
    return ",".join(f"{i + 1}-{j + 1}:{a}:{'' if b is None else b}" for (i, j), steps in sorted(intervals.items())
                    for a, b in steps)


def parse_cuts(spec: str) -> dict[Edge, Steps]:
    """format_cuts' text back; ValueError naming the part that is not `i-j:from:to`."""
    out: dict[Edge, Steps] = {}
    for part in filter(None, spec.split(",")):
        try:
            pair, a, b = part.split(":")
            i, j = (int(v) - 1 for v in pair.split("-"))
            start, end = int(a), (int(b) if b else None)
        except ValueError:
            raise ValueError(f"{part!r} is not i-j:from:to") from None
        if i < 0 or j < 0 or i == j or start < 0 or (end is not None and end <= start):
            raise ValueError(f"{part!r} is not i-j:from:to")
        out.setdefault(_edge(i, j), []).append((start, end))
    return out


def cuts_of(intervals: dict[Edge, Steps], i: int) -> dict[int, Steps]:
    """Sensor i's (0-based) cut neighbours, 1-based as the bus names them, with the steps of each cut."""
    return {(b if a == i else a) + 1: steps for (a, b), steps in intervals.items() if i in (a, b)}


class LinkFaults:
    """The graph each step has under a fault schedule: cut edges as of step k, and its consensus matrix."""

    def __init__(self, adjacency: np.ndarray, alpha: float, faults: Sequence[Fault]) -> None:
        self.adjacency = np.asarray(adjacency, dtype=float)
        self.alpha = alpha
        self.events = [f for f in sorted(faults, key=lambda f: f.tick) if f.action in LINK_KINDS]
        self.intervals = cut_intervals(faults)
        for k, f in enumerate(faults):
            refused = _refusal(f)
            if refused:
                raise FaultError(f"faults[{k}].action: {refused}")
        self._nominal = consensus_matrix(laplacian(self.adjacency), alpha)
        self._cache: dict[frozenset[tuple[int, int]], np.ndarray] = {}

    @property
    def any(self) -> bool:
        return bool(self.intervals)

    def cut_at(self, t: int) -> frozenset[Edge]:
        """The edges cut in step t."""
        return frozenset(e for e, steps in self.intervals.items() if is_cut(steps, t))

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
        return tuple(j for j in neighbours if _edge(i, j) not in cut)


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
