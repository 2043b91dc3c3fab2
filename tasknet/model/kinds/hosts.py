"""The kinds that act on an emulated host (`--hosts`): partition and reconnect.  An entry names a host, not a
node; its sensors' outage is the plan's (model/schedule.partition_outages, I33), live the emulation's links go
down and up (deploy/hosts/emulation.py)."""

from __future__ import annotations

from typing import Any

from tasknet.model.kinds.base import FaultKind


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
