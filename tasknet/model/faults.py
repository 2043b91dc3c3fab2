"""Scripted faults: `[[faults]]` entries of a scenario (or of a `--faults FILE`), read and checked.

Each entry names a tick, an action and a node (a host for the host kinds); a link fault its other end (`peer`);
then the fields of its kind.  Every kind is one class of model/kinds/ (its fields and their checks, its TOML form,
its description); this module does what every entry shares and hands the rest to the entry's kind.  The
launcher applies an entry once the center has reached its tick (deploy/launch/controller.py); the nodes apply
the plan made of them (model/plan.py)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from tasknet.model.kinds import KINDS, FaultError, FaultKind
from tasknet.model.kinds.fields import (  # noqa: F401  (re-exported: the checks live with the kinds)
    MAX_PAUSE_S,
    ROLES,
    check_delay,
    check_host_name,
    check_link,
    check_node,
)

FAULT_KINDS: dict[str, FaultKind] = KINDS   # every kind, one class each (model/kinds/)
ACTIONS = tuple(FAULT_KINDS)
HOST_ACTIONS = tuple(n for n, k in FAULT_KINDS.items() if k.on == "host")
PEER_ACTIONS = tuple(n for n, k in FAULT_KINDS.items() if "peer" in k.fields)


def only_for(field: str) -> str:
    """'only for action = "pause" or "freeze"': the kinds whose entries may carry `field` ("host": host faults)."""
    names = [f'"{n}"' for n, k in FAULT_KINDS.items() if (k.on == "host" if field == "host" else field in k.fields)]
    return "only for action = " + (", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0])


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
        return KINDS[self.action].describe(self)


def check_edge(node: str, peer: str, adjacency: Any) -> None:
    """A link fault's two sensors must be neighbours in the graph (else there is no link to fault)."""
    i, j = int(node.split("/")[1]), int(peer.split("/")[1])
    if not adjacency[i - 1, j - 1]:
        raise FaultError(f"{node} and {peer} are not neighbours: there is no link between them to fault")


FIELDS = ("tick", "action", "node", "ms", "jitter_ms", "loss", "for_s", "peer", "host",
          *sorted({f for k in KINDS.values() for f in k.fields} - {"ms", "jitter_ms", "loss", "for_s", "peer"}))
MAX_FAULTS = 1000   # scripted faults of one run (a chaos schedule of the paper scenario draws ~40)


def parse_faults(entries: Any, n_sensors: int, horizon: int, path: str = "faults") -> tuple[Fault, ...]:
    """The `[[faults]]` array of tables, sorted by tick; FaultError('faults[2].action: ...') if bad."""
    if not isinstance(entries, list):
        raise FaultError(f"{path}: must be an array of tables ([[faults]])")
    if len(entries) > MAX_FAULTS:
        raise FaultError(f"{path}: at most {MAX_FAULTS} faults, got {len(entries)} (each is applied between two "
                         "ticks, in order; thousands hold the run back)")
    out = [_entry(entry, f"{path}[{k}]", n_sensors, horizon) for k, entry in enumerate(entries)]
    return tuple(sorted(out, key=lambda f: f.tick))


def _entry(entry: Any, here: str, n_sensors: int, horizon: int) -> Fault:
    """One entry: the fields every entry has (tick, action, node or host, a link's peer), then its kind's own."""
    if not isinstance(entry, dict):
        raise FaultError(f"{here}: must be a table")
    unknown = set(entry) - set(FIELDS)
    if unknown:
        raise FaultError(f"{here}.{sorted(unknown, key=str)[0]}: unknown field (expected {', '.join(FIELDS)})")
    tick = entry.get("tick")
    if isinstance(tick, bool) or not isinstance(tick, int) or not 0 <= tick < horizon:
        raise FaultError(f"{here}.tick: must be an integer in 0..{horizon - 1}, got {tick!r}")
    action = entry.get("action")
    if action not in ACTIONS:
        raise FaultError(f"{here}.action: must be one of {', '.join(ACTIONS)}, got {action!r}")
    kind = FAULT_KINDS[action]
    if kind.on == "host":
        extra = set(entry) - {"tick", "action", "host"}
        if extra:
            raise FaultError(f"{here}.{sorted(extra, key=str)[0]}: {action} takes a host only")
        try:
            return Fault(tick, action, "", host=check_host_name(entry.get("host")))
        except FaultError as exc:
            raise FaultError(f"{here}.host: {exc}") from None
    if "host" in entry:
        raise FaultError(f"{here}.host: {only_for('host')}")
    try:
        node = check_node(entry.get("node"), n_sensors)
    except FaultError as exc:
        raise FaultError(f"{here}.node: {exc}") from None
    peer = ""
    if "peer" in entry or kind.needs_peer:
        if "peer" not in kind.fields:
            raise FaultError(f"{here}.peer: {only_for('peer')}")
        try:
            peer = check_link(node, entry.get("peer"), n_sensors)
        except FaultError as exc:
            raise FaultError(f"{here}.peer: {exc}") from None
    extra = set(entry) - {"tick", "action", "node", "peer"} - kind.fields
    if extra:
        field = sorted(extra, key=str)[0]
        raise FaultError(f"{here}.{field}: {only_for(field)}")
    return Fault(tick, action, node, peer=peer, **kind.check({**entry, "node": node}, here))


def live_fault(request: dict, tick: int, n_sensors: int, horizon: int) -> Fault:
    """A live request ({"action": ..., "node": ..., its kind's fields}) as the fault it asks for at `tick`: read
    and checked as a faults file's entry is (the same fields, the same checks), the error naming the field."""
    try:
        return _entry({**request, "tick": min(tick, horizon - 1)}, "request", n_sensors, horizon)
    except FaultError as exc:
        raise FaultError(str(exc).removeprefix("request.")) from None


def faults_toml(faults: Iterable[Fault]) -> str:
    """A faults file's text of these faults: [[faults]] tables parse_faults reads back as the same faults."""
    lines = []
    for f in faults:
        lines += ["[[faults]]", f"tick = {f.tick}", f'action = "{f.action}"']
        if f.host:
            lines += [f'host = "{f.host}"', ""]
            continue
        lines.append(f'node = "{f.node}"')
        if f.peer:
            lines.append(f'peer = "{f.peer}"')
        lines += [*KINDS[f.action].toml(f), ""]
    return "\n".join(lines)


def paused_for_good(faults: Sequence[Fault]) -> Fault | None:
    """A scripted pause of the plant or the center that nothing ends (no later resume, no for_s): no tick passes
    after it, so the run could not end (the engine refuses it, `tasknet up` too, before anything starts)."""
    for f in faults:
        if f.action == "pause" and f.node in ("plant", "center") and not f.for_s and not any(
                g.action == "resume" and g.node == f.node and g.tick >= f.tick for g in faults):
            return f
    return None
