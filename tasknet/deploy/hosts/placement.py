"""Hosts and the links between them: where each node of a run lives (`tasknet up --hosts N|FILE`).

A placement is data, as Mininet's Topo is: hosts, which nodes each holds, and a link between every two
hosts with its rate (a real tbf limit) and user-space delay, jitter and loss.  deploy/hosts/netns.py turns it
into namespaces and veth pairs on this machine, deploy/launch/plan.py into the commands to run on each host.

    [[hosts]]                     # --hosts FILE (TOML)
    name = "h1"
    nodes = ["plant", "center", "sensor/1", "sensor/2"]   # optional; sensors: all listed, or none
    address = "192.168.1.10"      # optional: this host's address on a real network (tasknet plan)

    [[links]]                     # optional; unnamed pairs are perfect links
    between = ["h1", "h2"]
    rate = "10mbit"               # tbf rate (tc syntax: kbit, mbit, gbit)
    delay_ms = 5.0
    jitter_ms = 1.0
    loss = 0.01

Unlisted sensors are spread over the hosts by model/graph.balanced_parts (few graph edges cut); the
plant and the center go to the first host unless a host lists them.
"""

from __future__ import annotations

import ipaddress
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tasknet.deploy.launch.topology import node_names
from tasknet.model.faults import FaultError, check_delay, check_node
from tasknet.model.graph import balanced_parts, cut_edges
from tasknet.model.system import Scenario

HOST_NAME = re.compile(r"^[a-z][a-z0-9]{0,7}$")   # part of namespace and interface names (15 bytes at most)
MAX_HOSTS = 16            # every pair of hosts is a link with its own /24 (120 of them)
RATE = re.compile(r"^[0-9]{1,9}(\.[0-9]{1,6})?(bit|kbit|mbit|gbit)$")
MIN_RATE_BITS, MAX_RATE_BITS = 8e3, 100e9   # tc's tbf: bits per second


def rate_bits(rate: str) -> float:
    """A tc rate ("10mbit") in bits per second."""
    unit = next(u for u in ("kbit", "mbit", "gbit", "bit") if rate.endswith(u))
    return float(rate[: -len(unit)]) * {"bit": 1, "kbit": 1e3, "mbit": 1e6, "gbit": 1e9}[unit]


class HostsError(ValueError):
    """A bad --hosts value or hosts file: one line naming the field."""


@dataclass(frozen=True)
class Link:
    """Between two hosts: a veth pair (netns) or a network path (real hosts)."""
    a: str
    b: str
    rate: str | None = None     # tbf: a real limit on both directions
    delay_ms: float = 0.0       # user-space, applied by the receiving node (bus/links.py)
    jitter_ms: float = 0.0
    loss: float = 0.0

    @property
    def impaired(self) -> bool:
        return self.delay_ms > 0 or self.jitter_ms > 0 or self.loss > 0


@dataclass(frozen=True)
class Hosts:
    names: tuple[str, ...]
    where: dict[str, str]                   # node name -> host
    links: tuple[Link, ...]                 # one per pair of hosts, in pair order
    addresses: dict[str, str] = field(default_factory=dict)   # real hosts: host -> address (tasknet plan)

    def host_of(self, node: str) -> str:
        return self.where[node]

    def nodes_on(self, host: str) -> list[str]:
        return [node for node, h in self.where.items() if h == host]

    def link(self, a: str, b: str) -> Link:
        return next(ln for ln in self.links if {ln.a, ln.b} == {a, b})

    def links_of(self, host: str) -> list[Link]:
        return [ln for ln in self.links if host in (ln.a, ln.b)]

    def check_host(self, host: str) -> str:
        if host not in self.names:
            raise HostsError(f"unknown host {host!r}: this run has {', '.join(self.names)}")
        return host

    def summary(self, sc: Scenario) -> str:
        counts = ", ".join(f"{h} {len(self.nodes_on(h))}" for h in self.names)
        return (f"{len(self.names)} hosts ({counts} nodes), {self.edges_cut(sc)} of {_edges(sc)} graph edges "
                "between hosts")

    def edges_cut(self, sc: Scenario) -> int:
        parts = np.array([self.names.index(self.where[f"sensor/{i}"]) for i in range(1, sc.n_sensors + 1)])
        return cut_edges(sc.adjacency, parts)

    def as_dict(self) -> dict:
        return {"names": list(self.names), "where": self.where, "addresses": self.addresses,
                "links": [ln.__dict__ for ln in self.links]}

    @classmethod
    def from_dict(cls, d: dict) -> Hosts:
        return cls(tuple(d["names"]), dict(d["where"]), tuple(Link(**ln) for ln in d["links"]),
                   dict(d.get("addresses", {})))


def _edges(sc: Scenario) -> int:
    return int(np.triu(sc.adjacency).sum())


def spread(sc: Scenario, n_hosts: int) -> Hosts:
    """`--hosts N`: hosts h1..hN, sensors split evenly cutting few edges, plant and center on h1."""
    if not 1 <= n_hosts <= min(MAX_HOSTS, sc.n_sensors):
        raise HostsError(f"--hosts: must be 1..{min(MAX_HOSTS, sc.n_sensors)} (at most {MAX_HOSTS}, and no "
                         f"more than the {sc.n_sensors} sensors), got {n_hosts}")
    names = tuple(f"h{k}" for k in range(1, n_hosts + 1))
    return _place(sc, names, {"plant": names[0], "center": names[0]}, {})


def _place(sc: Scenario, names: tuple[str, ...], fixed: dict[str, str], link_params: dict[frozenset, Link],
           addresses: dict[str, str] | None = None) -> Hosts:
    where = dict(fixed)
    if not any(n.startswith("sensor/") for n in fixed):
        parts = balanced_parts(sc.adjacency, len(names))
        where.update({f"sensor/{i + 1}": names[p] for i, p in enumerate(parts)})
    where = {n: where[n] for n in node_names(sc)}
    links = tuple(link_params.get(frozenset((a, b)), Link(a, b))
                  for k, a in enumerate(names) for b in names[k + 1:])
    return Hosts(names, where, links, addresses or {})


def hosts_option(value: str, sc: Scenario) -> Hosts:
    """`--hosts N` or `--hosts FILE`; HostsError with one line if bad."""
    if value.isascii() and value.isdigit():
        if len(value) > 3:
            raise HostsError(f"--hosts: at most {MAX_HOSTS} hosts, got {value}")
        return spread(sc, int(value))
    from tasknet.deploy.results.files import FileError, read_toml

    path = Path(value)
    if not os.path.lexists(value):   # (os.path: a folder it may not look into is no traceback)
        raise HostsError(f"--hosts: {value!r} is neither a number of hosts nor a file")
    try:
        data = read_toml(path, "hosts file")
    except FileError as exc:
        raise HostsError(str(exc)) from None
    return hosts_from_dict(data, sc, str(path))


def hosts_from_dict(data: dict, sc: Scenario, source: str = "hosts") -> Hosts:
    unknown = set(data) - {"hosts", "links"}
    if unknown:
        raise HostsError(f"{source}: {sorted(map(str, unknown))[0]}: unknown table (expected [[hosts]], [[links]])")
    entries = data.get("hosts")
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise HostsError(f"{source}: hosts: must be a non-empty array of tables ([[hosts]])")
    if len(entries) > MAX_HOSTS:
        raise HostsError(f"{source}: hosts: at most {MAX_HOSTS} hosts, got {len(entries)}")
    names: list[str] = []
    fixed: dict[str, str] = {}
    addresses: dict[str, str] = {}
    for k, entry in enumerate(entries):
        here = f"{source}: hosts[{k}]"
        extra = set(entry) - {"name", "nodes", "address"}
        if extra:
            raise HostsError(f"{here}.{sorted(map(str, extra))[0]}: unknown field (expected name, nodes, address)")
        name = entry.get("name")
        if not isinstance(name, str) or not HOST_NAME.match(name):
            raise HostsError(f"{here}.name: must be 1-8 lower-case letters and digits, starting with a letter, "
                             f"got {name!r}")
        if name in names:
            raise HostsError(f"{here}.name: {name!r} named twice")
        names.append(name)
        if "address" in entry:
            addresses[name] = _address(entry["address"], f"{here}.address")
            twice = [h for h in addresses if h != name and addresses[h] == addresses[name]]
            if twice:
                raise HostsError(f"{here}.address: {addresses[name]} is host {twice[0]}'s address too")
        nodes = entry.get("nodes", [])
        if not isinstance(nodes, list):
            raise HostsError(f"{here}.nodes: must be an array of node names")
        for node in nodes:
            try:
                node = check_node(node, sc.n_sensors)
            except FaultError as exc:
                raise HostsError(f"{here}.nodes: {exc}") from None
            if node in fixed:
                raise HostsError(f"{here}.nodes: {node} is placed twice ({fixed[node]} and {name})")
            fixed[node] = name
    sensors = [n for n in fixed if n.startswith("sensor/")]
    if sensors and len(sensors) != sc.n_sensors:
        missing = next(f"sensor/{i}" for i in range(1, sc.n_sensors + 1) if f"sensor/{i}" not in fixed)
        raise HostsError(f"{source}: hosts: {missing} is on no host (place every sensor, or none and let "
                         f"tasknet spread them)")
    if not sensors and len(names) > sc.n_sensors:
        raise HostsError(f"{source}: hosts: {len(names)} hosts for {sc.n_sensors} sensors")
    for role in ("plant", "center"):
        fixed.setdefault(role, names[0])
    params = _links(data.get("links", []), names, source)
    return _place(sc, tuple(names), fixed, params, addresses)


def _address(value: Any, here: str) -> str:
    """A host's own unicast address: not unspecified, multicast, broadcast or reserved."""
    try:
        address = ipaddress.ip_address(value if isinstance(value, str) else "")
    except ValueError:
        raise HostsError(f"{here}: must be an IP address, got {value!r}") from None
    why = "unspecified (every address)" if address.is_unspecified else "multicast" if address.is_multicast else \
        "the broadcast address" if address == ipaddress.IPv4Address("255.255.255.255") else \
        "reserved" if address.is_reserved else None
    if why:
        raise HostsError(f"{here}: {address} is {why}; a host needs its own unicast address")
    return str(address)


def _links(entries: Any, names: list[str], source: str) -> dict[frozenset, Link]:
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise HostsError(f"{source}: links: must be an array of tables ([[links]])")
    out: dict[frozenset, Link] = {}
    for k, entry in enumerate(entries):
        here = f"{source}: links[{k}]"
        extra = set(entry) - {"between", "rate", "delay_ms", "jitter_ms", "loss"}
        if extra:
            raise HostsError(f"{here}.{sorted(map(str, extra))[0]}: unknown field (expected between, rate, delay_ms, "
                             "jitter_ms, loss)")
        pair = entry.get("between")
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in names for p in pair) and pair[0] != pair[1]):
            raise HostsError(f"{here}.between: must name two different hosts of {', '.join(names)}, got {pair!r}")
        if frozenset(pair) in out:
            raise HostsError(f"{here}.between: the link {pair[0]}-{pair[1]} is given twice")
        rate = entry.get("rate")
        if rate is not None and not (isinstance(rate, str) and RATE.match(rate)):
            raise HostsError(f"{here}.rate: must be a tc rate such as \"10mbit\" or \"512kbit\", got {rate!r}")
        if rate is not None and not MIN_RATE_BITS <= rate_bits(rate) <= MAX_RATE_BITS:
            raise HostsError(f"{here}.rate: must be in 8kbit..100gbit (a slower link holds one tick's messages for "
                             f"seconds), got {rate!r}")
        try:
            ms, jitter, loss = check_delay(entry.get("delay_ms", 0.0), entry.get("jitter_ms", 0.0),
                                           entry.get("loss", 0.0))
        except FaultError as exc:
            raise HostsError(f"{here}: {exc}".replace(": ms:", ": delay_ms:")) from None
        a, b = sorted(pair, key=names.index)
        out[frozenset(pair)] = Link(a, b, rate, ms, jitter, loss)
    return out
