"""What the surviving network can still do after sensors die (a tasknet report; the paper has no faults).

Interpretation I18 (docs/interpretations.md): with a live set V' the consensus
averages over V' only, so collective detectability (Assumption 2.1 (iii)) of
the survivors reads A - G'C' Schur stable with G'C' = (1/|V'|) sum_{i in V'} G_i C_i,
eq. (2) restricted to V'.  Connectivity is that of the subgraph induced by V'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasknet.model.failover import detectability_radius, live_parts
from tasknet.model.system import Scenario


@dataclass(frozen=True)
class MembershipReport:
    live: tuple[int, ...]            # 1-based ids of the live sensors
    connected: bool                  # the subgraph induced by the live sensors
    components: int
    detectable: bool                 # A - G'C' Schur over the live sensors (I18)
    detectability_radius: float      # its spectral radius (nan with no live sensor)

    def as_dict(self) -> dict:
        return {"live": list(self.live), "connected": self.connected, "components": self.components,
                "detectable": self.detectable, "detectability_radius": self.detectability_radius}


def components(adj: np.ndarray) -> int:
    """Number of connected components of an undirected graph."""
    return len(live_parts(adj, set(range(len(adj)))))


def membership_report(sc: Scenario, live: set[int]) -> MembershipReport:
    """Connectivity and collective detectability of the live sensors (0-based ids in `live`)."""
    ids = sorted(live)
    if not ids:
        return MembershipReport((), False, 0, False, float("nan"))
    sub = sc.adjacency[np.ix_(ids, ids)]
    radius = detectability_radius(sc, live)
    parts = components(sub)
    return MembershipReport(tuple(i + 1 for i in ids), parts == 1, parts, radius < 1.0, radius)
