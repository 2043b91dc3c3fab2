"""The kinds that act on an emulated host (`--hosts`): partition and reconnect.  An entry names a host, not a
node; its sensors' outage is the plan's (partition_outages, I33), live the emulation's links go down and up
(deploy/hosts/emulation.py)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tasknet.model.kinds.base import FaultKind
from tasknet.model.kinds.fields import sensor_index


class Partition(FaultKind):
    name, on, color, command = "partition", "host", "black", True
    does = "cut an emulated host off (its links go down)"

    def describe(self, fault: Any) -> str:
        return f"partition {fault.host}"


class Reconnect(FaultKind):
    name, on, color, command = "reconnect", "host", "tab:cyan", True
    does = "bring a partitioned host's links back up"

    def describe(self, fault: Any) -> str:
        return f"reconnect {fault.host}"


def partition_outages(faults: Sequence[Any], where: dict[str, str] | None) -> dict[int, tuple[int, int]]:
    """The sensors (0-based) of a host partitioned and then reconnected -> (the partition's tick, the reconnect's),
    the first such pair of each host (I33); where: node -> host (none: no host, no partition)."""
    out: dict[int, tuple[int, int]] = {}
    down: dict[str, int] = {}
    for f in sorted(faults, key=lambda f: f.tick):
        if f.action == "partition":
            down.setdefault(f.host, f.tick)
        elif f.action == "reconnect" and f.host in down:
            k = down.pop(f.host)
            for node, host in (where or {}).items():
                if host == f.host and node.startswith("sensor/"):
                    out.setdefault(sensor_index(node), (k, f.tick))
    return out


def partitioned_hosts(faults: Sequence[Any]) -> list[str]:
    """The hosts some fault partitions, sorted."""
    return sorted({f.host for f in faults if f.action == "partition"})
