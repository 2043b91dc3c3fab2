"""The kinds that act on messages and links: delay (with loss), heal, cut.  Each class holds its fields, their
checks, its TOML form and its description; their schedules are the plan's cuts, link losses and own losses
(model/schedule.py, I26, I27, I30); live, the launcher sends the node its `ctl` (deploy/launch/controller.py)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from tasknet.model.kinds.base import Arg, FaultError, FaultKind
from tasknet.model.kinds.fields import check_delay


def _link(fault: Any, arrow: str) -> str:
    return f"{arrow}{fault.peer}" if fault.peer else ""


class Delay(FaultKind):
    name, color, command = "delay", "tab:orange", True
    does = "delay (and lose) one node's outgoing messages, or with --to those to one sensor"
    fields = frozenset({"ms", "jitter_ms", "loss", "peer"})
    arguments = (Arg(("ms",), "ms", {"type": float, "help": "added latency, ms"}),
                 Arg(("--jitter",), "jitter_ms", {"type": float, "default": 0.0, "metavar": "MS",
                                                  "help": "uniform jitter +- ms (default 0)"}),
                 Arg(("--loss",), "loss", {"type": float, "default": 0.0, "metavar": "P",
                                           "help": "probability a message is lost (default 0)"}),
                 Arg(("--to",), "peer", {"help": "only the messages to this sensor (the link NODE -> PEER)"}))

    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        if "ms" not in entry:
            raise FaultError(f"{here}.ms: missing field (delay needs ms)")
        try:
            ms, jitter, loss = check_delay(entry["ms"], entry.get("jitter_ms", 0.0), entry.get("loss", 0.0))
        except FaultError as exc:
            raise FaultError(f"{here}.{exc}") from None
        return {"ms": ms, "jitter_ms": jitter, "loss": loss}

    def toml(self, fault: Any) -> list[str]:
        return [f"ms = {fault.ms!r}", f"jitter_ms = {fault.jitter_ms!r}", f"loss = {fault.loss!r}"]

    def describe(self, fault: Any) -> str:
        return f"delay {fault.node}{_link(fault, ' --to ')} {fault.ms:g} ms (jitter {fault.jitter_ms:g} ms, " \
               f"loss {fault.loss:g})"


class Heal(FaultKind):
    name, color, command = "heal", "tab:olive", True
    does = "undo delay and the node's link faults, or with PEER the link between two sensors"
    fields = frozenset({"peer"})
    arguments = (Arg(("peer",), "peer", {"nargs": "?", "help": "the sensor at the link's other end"}),)

    def describe(self, fault: Any) -> str:
        return f"heal {fault.node}{_link(fault, ' ')}"


class Cut(FaultKind):
    name, color, command = "cut", "tab:brown", True
    does = "cut the link between two sensors: each leaves the other out"
    fields = frozenset({"peer"})
    needs_peer = True
    arguments = (Arg(("peer",), "peer", {"help": "the sensor at the link's other end"}),)

    def describe(self, fault: Any) -> str:
        return f"cut {fault.node}{_link(fault, ' ')}"
