"""Fault kinds as classes (model/kinds/base.py says what a kind holds).  `KINDS` is the registry, in the order
help and errors list them: model/faults.py reads and checks entries through it, model/plan.py carries the parts
of the kinds that have one (`PLANNED`) to the nodes, the engine and the sensors apply those; adding a kind is its
class, its entry here and its test.

    process.py   kill, pause, resume, restart, freeze      (a node's process)
    links.py     delay, heal, cut                          (messages and links)
    hosts.py     partition, reconnect                      (an emulated host)
    slow.py      slow                                      (a sensor's clock; the first with a part of its own)
"""

from __future__ import annotations

from tasknet.model.kinds.base import FaultError, FaultKind
from tasknet.model.kinds.hosts import Partition, Reconnect
from tasknet.model.kinds.links import Cut, Delay, Heal
from tasknet.model.kinds.process import Freeze, Kill, Pause, Restart, Resume
from tasknet.model.kinds.slow import Slow

KINDS: dict[str, FaultKind] = {k.name: k for k in (
    Kill(), Pause(), Resume(), Restart(), Delay(), Heal(), Cut(), Partition(), Reconnect(), Freeze(), Slow())}
PLANNED: dict[str, FaultKind] = {k.name: k for k in KINDS.values() if k.part}   # (a part of the plan of its own)

__all__ = ["KINDS", "PLANNED", "FaultError", "FaultKind"]
