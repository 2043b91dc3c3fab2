"""Scripted faults: `[[faults]]` entries of a scenario (or of a `--faults FILE`), validated.

Each entry names a tick, an action and a node; delay also takes ms, jitter_ms and loss; freeze takes for_s
(SIGSTOP, then SIGCONT after for_s seconds of wall time, not announced: what a GC pause or a stalled VM does --
a frozen role is waited for up to the run's grace, deploy/launch/freezes.py -- where a pause is a scripted outage its
neighbours leave out).  Link faults name two sensors (`cut`, and `delay` / `heal` with `peer`: the link from
node to peer); host faults (`partition`, `reconnect`) name a host of `--hosts` instead of a node.  The launcher
applies an entry once the center has reached its tick (deploy/launch/controller.py); this module only reads and
checks them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from tasknet.model.kinds import KINDS, FaultError, FaultKind


@dataclass(frozen=True)
class ListedKind:
    """A kind from before model/kinds/: what it acts on, the fields an entry of it may carry, what it does (the
    help of its live command, if it has one) and its colour in the figures; its checks are below, its schedule in
    model/schedule.py, deploy/launch/controller.py applies it.  A kind of model/kinds/ has all of that in its
    class."""
    name: str
    on: str                             # "node" (plant, center, sensor/<i>) or "host" (an emulated host)
    does: str
    color: str
    fields: frozenset[str] = frozenset()   # beyond tick, action and node (or host)
    command: bool = True                # a live command of its own (`tasknet NAME`)


FAULT_KINDS: dict[str, ListedKind | FaultKind] = {k.name: k for k in (
    ListedKind("kill", "node", "kill one node (SIGKILL)", "tab:red"),
    ListedKind("pause", "node", "pause one node on purpose (SIGSTOP; its neighbours leave it out)",
              "tab:purple", frozenset({"for_s"})),
    ListedKind("resume", "node", "resume a paused node (SIGCONT)", "tab:green"),
    ListedKind("restart", "node", "restart a sensor; it rejoins the run", "tab:blue"),
    ListedKind("delay", "node", "delay (and lose) one node's outgoing messages, or with --to those to one sensor",
              "tab:orange", frozenset({"ms", "jitter_ms", "loss", "peer"})),
    ListedKind("heal", "node", "undo delay and the node's link faults, or with PEER the link between two sensors",
              "tab:olive", frozenset({"peer"})),
    ListedKind("cut", "node", "cut the link between two sensors: each leaves the other out", "tab:brown",
              frozenset({"peer"})),
    ListedKind("partition", "host", "cut an emulated host off (its links go down)", "black"),
    ListedKind("reconnect", "host", "bring a partitioned host's links back up", "tab:cyan"),
    ListedKind("freeze", "node", "stop a node unannounced for for_s seconds (SIGSTOP, then SIGCONT): what a GC "
              "pause or a stalled VM does", "tab:pink", frozenset({"for_s"}), command=False),
    *KINDS.values(),
)}
ACTIONS = tuple(FAULT_KINDS)
HOST_ACTIONS = tuple(n for n, k in FAULT_KINDS.items() if k.on == "host")
PEER_ACTIONS = tuple(n for n, k in FAULT_KINDS.items() if "peer" in k.fields)
ROLES = ("plant", "center")


def only_for(field: str) -> str:
    """'only for action = "pause" or "freeze"': the kinds whose entries may carry `field` ("host": host faults)."""
    names = [f'"{n}"' for n, k in FAULT_KINDS.items() if (k.on == "host" if field == "host" else field in k.fields)]
    return "only for action = " + (", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0])
MAX_PAUSE_S = 600.0   # pause ... for_s: a lock-step pause of the plant or the center stops every tick meanwhile


@dataclass(frozen=True)
class Fault:
    tick: int
    action: str
    node: str           # "plant", "center" or "sensor/<i>"
    ms: float = 0.0     # delay: added latency of the node's outgoing messages
    jitter_ms: float = 0.0
    loss: float = 0.0   # delay: probability that an outgoing message is dropped
    for_s: float = 0.0  # pause: resumed after this many seconds of wall time (0: by a resume entry); freeze: its length
    peer: str = ""      # cut, delay, heal: the link between node and this sensor (delay: node -> peer)
    host: str = ""      # partition, reconnect: an emulated host (--hosts)
    by: int = 0         # slow: the ticks the sensor's clock is behind (model/kinds/slow.py)

    def describe(self) -> str:
        if self.action in KINDS:
            return KINDS[self.action].describe(self)
        if self.host:
            return f"{self.action} {self.host}"
        extra = f" {self.ms:g} ms (jitter {self.jitter_ms:g} ms, loss {self.loss:g})" if self.action == "delay" else ""
        extra += f" for {self.for_s:g} s" if self.for_s else ""
        link = (f" --to {self.peer}" if self.action == "delay" else f" {self.peer}") if self.peer else ""
        return f"{self.action} {self.node}{link}{extra}"


def check_host_name(host: Any) -> str:
    """A host name as --hosts FILE allows it (whether the run has it is checked when it is applied)."""
    import re

    if isinstance(host, str) and re.fullmatch(r"[a-z][a-z0-9]{0,7}", host):
        return host
    raise FaultError(f"unknown host {host!r}: a host name is 1-8 lower-case letters and digits (h1, h2, ...)")


def check_link(node: str, peer: Any, n_sensors: int) -> str:
    """The other end of a link fault: a sensor other than node (node is a sensor too)."""
    if peer is None or peer == "":
        raise FaultError(f"missing: a link fault names its other end, peer = \"sensor/J\" (J in 1..{n_sensors})")
    peer = check_node(peer, n_sensors)
    if not (node.startswith("sensor/") and peer.startswith("sensor/")) or peer == node:
        raise FaultError(f"a link fault is between two different sensors, got {node} and {peer}")
    return peer


def check_node(node: Any, n_sensors: int) -> str:
    """NODE as `plant`, `center` or `sensor/<i>` with 1 <= i <= n_sensors; raises FaultError."""
    if isinstance(node, str):
        if node in ROLES:
            return node
        kind, _, num = node.partition("/")
        if kind == "sensor" and num.isascii() and num.isdigit() and len(num) <= 9 and 1 <= int(num) <= n_sensors:
            return f"sensor/{int(num)}"
    raise FaultError(f"unknown node {node!r}: use plant, center or sensor/1..sensor/{n_sensors}")


def check_delay(ms: Any, jitter_ms: Any, loss: Any) -> tuple[float, float, float]:
    """Delay parameters; raises FaultError naming the bad one."""
    values = {"ms": ms, "jitter_ms": jitter_ms, "loss": loss}
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v < 0:
            raise FaultError(f"{name}: must be a number >= 0, got {v!r}")
    if loss > 1:
        raise FaultError(f"loss: must be a probability in [0, 1], got {loss!r}")
    if ms > 60_000 or jitter_ms > 60_000:
        raise FaultError("ms, jitter_ms: at most 60000")
    return float(ms), float(jitter_ms), float(loss)


def check_edge(node: str, peer: str, adjacency: Any) -> None:
    """A link fault's two sensors must be neighbours in the graph (else there is no link to fault)."""
    i, j = int(node.split("/")[1]), int(peer.split("/")[1])
    if not adjacency[i - 1, j - 1]:
        raise FaultError(f"{node} and {peer} are not neighbours: there is no link between them to fault")


_FIELD_ORDER = ["tick", "action", "node", "ms", "jitter_ms", "loss", "for_s", "peer", "host",
                *sorted({f for k in KINDS.values() for f in k.fields})]   # (as the error lists them)
FIELDS = frozenset(_FIELD_ORDER)
_KIND_FIELDS = frozenset(f for k in KINDS.values() for f in k.fields)


def _entry_of(kind: FaultKind, entry: dict, here: str, tick: int, n_sensors: int) -> Fault:
    """An entry of a kind of model/kinds/: its node, then its own fields by its class."""
    try:
        node = check_node(entry.get("node"), n_sensors)
    except FaultError as exc:
        raise FaultError(f"{here}.node: {exc}") from None
    extra = set(entry) - {"tick", "action", "node"} - kind.fields
    if extra:
        field = sorted(extra, key=str)[0]
        raise FaultError(f"{here}.{field}: {only_for(field)}")
    return Fault(tick, kind.name, node, **kind.check({**entry, "node": node}, here))


MAX_FAULTS = 1000   # scripted faults of one run (a chaos schedule of the paper scenario draws ~40)


def parse_faults(entries: Any, n_sensors: int, horizon: int, path: str = "faults") -> tuple[Fault, ...]:
    """The `[[faults]]` array of tables, sorted by tick; FaultError('faults[2].action: ...') if bad."""
    if not isinstance(entries, list):
        raise FaultError(f"{path}: must be an array of tables ([[faults]])")
    if len(entries) > MAX_FAULTS:
        raise FaultError(f"{path}: at most {MAX_FAULTS} faults, got {len(entries)} (each is applied between two "
                         "ticks, in order; thousands hold the run back)")
    out = []
    for k, entry in enumerate(entries):
        here = f"{path}[{k}]"
        if not isinstance(entry, dict):
            raise FaultError(f"{here}: must be a table")
        unknown = set(entry) - FIELDS
        if unknown:
            raise FaultError(f"{here}.{sorted(unknown, key=str)[0]}: unknown field (expected "
                             f"{', '.join(sorted(FIELDS, key=_FIELD_ORDER.index))})")
        tick = entry.get("tick")
        if isinstance(tick, bool) or not isinstance(tick, int) or not 0 <= tick < horizon:
            raise FaultError(f"{here}.tick: must be an integer in 0..{horizon - 1}, got {tick!r}")
        action = entry.get("action")
        if action not in ACTIONS:
            raise FaultError(f"{here}.action: must be one of {', '.join(ACTIONS)}, got {action!r}")
        if action in HOST_ACTIONS:
            extra = set(entry) - {"tick", "action", "host"}
            if extra:
                raise FaultError(f"{here}.{sorted(extra, key=str)[0]}: {action} takes a host only")
            try:
                out.append(Fault(tick, action, "", host=check_host_name(entry.get("host"))))
            except FaultError as exc:
                raise FaultError(f"{here}.host: {exc}") from None
            continue
        if "host" in entry:
            raise FaultError(f"{here}.host: {only_for('host')}")
        if action in KINDS:
            out.append(_entry_of(KINDS[action], entry, here, tick, n_sensors))
            continue
        theirs = set(entry) & _KIND_FIELDS   # (a field of a model/kinds/ kind on an entry of another)
        if theirs:
            field = sorted(theirs)[0]
            raise FaultError(f"{here}.{field}: {only_for(field)}")
        try:
            node = check_node(entry.get("node"), n_sensors)
        except FaultError as exc:
            raise FaultError(f"{here}.node: {exc}") from None
        peer = ""
        if "peer" in entry or action == "cut":
            if action not in PEER_ACTIONS:
                raise FaultError(f"{here}.peer: {only_for('peer')}")
            try:
                peer = check_link(node, entry.get("peer"), n_sensors)
            except FaultError as exc:
                raise FaultError(f"{here}.peer: {exc}") from None
        if action == "restart" and not node.startswith("sensor/"):
            raise FaultError(f"{here}.action: restart is for sensors only (the plant and the center hold the "
                             f"run's state), got node {node!r}")
        if action == "delay":
            if "ms" not in entry:
                raise FaultError(f"{here}.ms: missing field (delay needs ms)")
            try:
                ms, jitter, loss = check_delay(entry["ms"], entry.get("jitter_ms", 0.0), entry.get("loss", 0.0))
            except FaultError as exc:
                raise FaultError(f"{here}.{exc}") from None
            out.append(Fault(tick, action, node, ms, jitter, loss, peer=peer))
        else:
            extra = set(entry) & {"ms", "jitter_ms", "loss"}
            if extra:
                raise FaultError(f"{here}.{sorted(extra, key=str)[0]}: {only_for(sorted(extra, key=str)[0])}")
            for_s = entry.get("for_s", 0.0)
            if "for_s" in entry and "for_s" not in FAULT_KINDS[action].fields:
                raise FaultError(f"{here}.for_s: {only_for('for_s')}")
            if action == "freeze" and "for_s" not in entry:
                raise FaultError(f"{here}.for_s: missing field (freeze needs for_s, its length in seconds)")
            if isinstance(for_s, bool) or not isinstance(for_s, (int, float)) or not 0 <= for_s <= MAX_PAUSE_S or \
                    (action == "freeze" and for_s <= 0):
                raise FaultError(f"{here}.for_s: must be a number of seconds in ({'0' if action == 'freeze' else '[0'}"
                                 f", {MAX_PAUSE_S:g}], got {for_s!r}".replace("([0", "[0"))
            out.append(Fault(tick, action, node, for_s=float(for_s), peer=peer))
    return tuple(sorted(out, key=lambda f: f.tick))


def faults_toml(faults: Iterable[Fault]) -> str:
    """A faults file's text of these faults: [[faults]] tables parse_faults reads back as the same faults."""
    lines = []
    for f in faults:
        lines += ["[[faults]]", f"tick = {f.tick}", f'action = "{f.action}"']
        if f.host:
            lines += [f'host = "{f.host}"', ""]
            continue
        lines.append(f'node = "{f.node}"')
        if f.action in KINDS:
            lines += [*KINDS[f.action].toml(f), ""]
            continue
        if f.peer:
            lines.append(f'peer = "{f.peer}"')
        if f.action == "delay":
            lines += [f"ms = {f.ms!r}", f"jitter_ms = {f.jitter_ms!r}", f"loss = {f.loss!r}"]
        if f.for_s:
            lines.append(f"for_s = {f.for_s!r}")
        lines.append("")
    return "\n".join(lines)


def paused_for_good(faults: Sequence[Fault]) -> Fault | None:
    """A scripted pause of the plant or the center that nothing ends (no later resume, no for_s): no tick passes
    after it, so the run could not end (the engine refuses it, `tasknet up` too, before anything starts)."""
    for f in faults:
        if f.action == "pause" and f.node in ("plant", "center") and not f.for_s and not any(
                g.action == "resume" and g.node == f.node and g.tick >= f.tick for g in faults):
            return f
    return None
