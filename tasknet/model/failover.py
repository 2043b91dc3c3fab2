"""Which sensor the center reads when s(t) is gone (a tasknet policy; the paper has no faults).

Policy, in order: the next live sensor on the schedule (later stages first, so a
switch later needs no second change), else the live sensor nearest to s in graph
hops (ties: the lower id) -- each first among the sensors of a detectable part
of the live graph, then among all live ones.  None when no sensor is alive: the
center then predicts open loop.

Interpretation I22 (docs/interpretations.md): a part (connected component) of the
live graph runs its consensus alone, so its sensors' estimates converge only if
the part is collectively detectable by itself: A - G'C' Schur with G'C' averaged
over that part (I18 applied to each part).  The center reads a sensor of such a
part, and leaves a live s(t) whose part is not one when another part is
(center/process.py).
"""

from __future__ import annotations

import numpy as np

from tasknet.model.bounds import collective_gain, spectral_radius
from tasknet.model.system import Scenario


def hops_from(adj: np.ndarray, source: int) -> np.ndarray:
    """Breadth-first hop counts from `source` over the full graph (inf where unreachable)."""
    dist = np.full(len(adj), np.inf)
    dist[source] = 0
    frontier = [source]
    while frontier:
        nxt = []
        for i in frontier:
            for j in np.flatnonzero(adj[i]):
                if dist[j] == np.inf:
                    dist[j] = dist[i] + 1
                    nxt.append(j)
        frontier = nxt
    return dist


def hop_matrix(adj: np.ndarray) -> np.ndarray:
    """All-pairs hop counts over the full graph: row i is hops_from(adj, i)."""
    return np.array([hops_from(adj, i) for i in range(len(adj))])


def live_parts(adj: np.ndarray, alive: set[int]) -> list[set[int]]:
    """The connected components of the graph induced by the live sensors (0-based)."""
    parts, unseen = [], set(alive)
    while unseen:
        start = min(unseen)
        part, frontier = {start}, [start]
        while frontier:
            for j in np.flatnonzero(adj[frontier.pop()]):
                if int(j) in unseen and int(j) not in part:
                    part.add(int(j))
                    frontier.append(int(j))
        parts.append(part)
        unseen -= part
    return parts


def detectability_radius(sc: Scenario, sensors: set[int]) -> float:
    """rho(A - G'C') with G'C' the mean of G_i C_i over `sensors` (0-based): eq. (2) restricted to them (I18)."""
    ids = sorted(sensors)
    return spectral_radius(sc.A - collective_gain([sc.G[i] for i in ids], [sc.C[i] for i in ids]))


def part_detectable(sc: Scenario, part: set[int]) -> bool:
    """I22: the part of the live graph is collectively detectable by itself (eq. (2) on the part alone)."""
    return detectability_radius(sc, part) < 1.0


def detectable_sensors(sc: Scenario, alive: set[int], adj: np.ndarray | None = None) -> set[int]:
    """The live sensors (0-based) whose part of the live graph is collectively detectable by itself.

    adj: the graph as realised (links cut or lost left out, center/certificate.py); default the scenario's."""
    return {i for part in live_parts(sc.adjacency if adj is None else adj, alive) if part_detectable(sc, part)
            for i in part}


def backup_sensor(sc: Scenario, eta: int, s: int, alive: set[int], hops: np.ndarray | None = None,
                  adj: np.ndarray | None = None) -> int | None:
    """The sensor (0-based) that takes over from s in stage eta, given the live set (0-based).

    hops: hop_matrix(sc.adjacency), if the caller keeps it (the center asks every tick); adj: the realised graph
    (detectability of each part over it, I22)."""
    dist = hops[s] if hops is not None else hops_from(sc.adjacency, s)
    for pool in (detectable_sensors(sc, alive, adj), alive):
        for k in range(eta + 1, sc.n_stages):
            cand = int(sc.schedule[k])
            if cand != s and cand in pool:
                return cand
        near = sorted((dist[j], j) for j in pool if j != s and np.isfinite(dist[j]))
        if near:
            return int(near[0][1])
    return None
