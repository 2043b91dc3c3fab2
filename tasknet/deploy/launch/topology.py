"""Where each process of a run listens and what it connects to: a placement is data, made here.

    router   one Zenoh router; every process a client of it (the default)
    peer     every process a peer listening on its own port and connecting to the launcher; gossip
             on, so the peers find each other and link all to all (a full mesh)
    graph    the emulated network is the link graph: each sensor a peer with direct links only to
             its graph neighbours, the plant and the center (sensor i connects to its neighbours of
             lower id, so each edge is one link), the center linked to the plant, scouting and gossip
             off.  No router on the data path: no process but the plant and the center can take the
             run down.  The launcher (recorder, control plane) links to every node, for health
             reports, control messages and liveliness; it carries no data between roles.
"""

from __future__ import annotations

from dataclasses import dataclass

from tasknet.bus.access import CONTROL, ROUTER
from tasknet.bus.security import scheme
from tasknet.model.graph import neighbours
from tasknet.model.system import Scenario

TOPOLOGIES = ("router", "peer", "graph")


@dataclass(frozen=True)
class Placement:
    mode: str                        # Zenoh mode: client or peer
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    links_only: bool = False         # gossip off: links only to `connect` and to whoever connects here


def endpoint(port: int, tls: bool = False) -> str:
    """A loopback endpoint: TLS where the run's links are (bus/security.py), else plain TCP."""
    return f"{scheme(tls)}/127.0.0.1:{port}"


def node_names(sc: Scenario) -> list[str]:
    return ["plant", "center"] + [f"sensor/{i}" for i in range(1, sc.n_sensors + 1)]


def placements(topology: str, sc: Scenario, launcher: str, ports: dict[str, int],
               rejoining: frozenset[str] = frozenset(), tls: bool = False) -> dict[str, Placement]:
    """Every node's placement and the launcher's ("recorder"); launcher: the run's endpoint.

    ports: each node's own listening port (peer and graph).  rejoining: sensors restarted during the
    run; in graph they connect to all their neighbours (the higher ones' links to them went down)."""
    names = node_names(sc)
    if topology == "router":
        return {name: Placement("client", connect=(launcher,)) for name in names + ["recorder"]}
    if topology == "peer":
        out = {name: Placement("peer", listen=(endpoint(ports[name], tls),), connect=(launcher,)) for name in names}
        return {**out, "recorder": Placement("peer", listen=(launcher,))}
    if topology != "graph":
        raise ValueError(f"unknown topology {topology!r}: use one of {', '.join(TOPOLOGIES)}")
    ep = {name: endpoint(ports[name], tls) for name in names}
    out = {"plant": Placement("peer", listen=(ep["plant"],), links_only=True),
           "center": Placement("peer", listen=(ep["center"],), connect=(ep["plant"],), links_only=True)}
    for i, nbrs in enumerate(neighbours(sc.adjacency)):
        name = f"sensor/{i + 1}"
        peers = [int(j) + 1 for j in nbrs if name in rejoining or int(j) < i]
        out[name] = Placement("peer", listen=(ep[name],),
                              connect=(ep["plant"], ep["center"], *(ep[f"sensor/{j}"] for j in peers)),
                              links_only=True)
    out["recorder"] = Placement("peer", listen=(launcher,), connect=tuple(ep[name] for name in names),
                                links_only=True)
    return out


def sensor_neighbours(sc: Scenario) -> dict[int, list[int]]:
    """Sensor id -> its neighbours' ids, 1-based as on the wire."""
    return {i + 1: [int(j) + 1 for j in nbrs] for i, nbrs in enumerate(neighbours(sc.adjacency))}


def expected_links(sc: Scenario) -> dict[str, set[str]]:
    """graph: the nodes each node has a Zenoh link to (the launcher's recorder included)."""
    out: dict[str, set[str]] = {"plant": {"center", "recorder"}, "center": {"plant", "recorder"}}
    for i, nbrs in enumerate(neighbours(sc.adjacency)):
        name = f"sensor/{i + 1}"
        out[name] = {"plant", "center", "recorder"} | {f"sensor/{int(j) + 1}" for j in nbrs}
        out["plant"].add(name)
        out["center"].add(name)
    return out


def enforced_roles(sc: Scenario, role: str) -> frozenset[str] | None:
    """graph: the roles whose access rules a sensor enforces on its links -- the ones it links with
    (expected_links), the launcher's control and another host's router; anyone else finds no rule of
    its own (bus/access.only_subjects).  None for the plant and the center: they link with everyone."""
    if not role.startswith("sensor/"):
        return None
    return frozenset(expected_links(sc)[role] | {CONTROL, ROUTER})
