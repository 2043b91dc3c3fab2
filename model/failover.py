"""Which sensor the center reads when s(t) is gone (a tasknet policy; the paper has no faults).

Policy, in order: the next live sensor on the schedule (later stages first, so a
switch later needs no second change), else the live sensor nearest to s in graph
hops (ties: the lower id).  None when no sensor is alive: the center then
predicts open loop.
"""

from __future__ import annotations

import numpy as np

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


def backup_sensor(sc: Scenario, eta: int, s: int, alive: set[int], hops: np.ndarray | None = None) -> int | None:
    """The sensor (0-based) that takes over from s in stage eta, given the live set (0-based).

    hops: hop_matrix(sc.adjacency), if the caller keeps it (the center asks every tick)."""
    for k in range(eta + 1, sc.n_stages):
        cand = int(sc.schedule[k])
        if cand != s and cand in alive:
            return cand
    dist = hops[s] if hops is not None else hops_from(sc.adjacency, s)
    live = sorted((dist[j], j) for j in alive if j != s and np.isfinite(dist[j]))
    return int(live[0][1]) if live else None
