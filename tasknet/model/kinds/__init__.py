"""Fault kinds as classes, one module each (model/kinds/base.py says what a kind holds).  `KINDS` is the
registry model/faults.py reads and checks entries through, model/plan.py carries the parts of to the nodes, the
engine and the sensors apply; adding a kind is its module, its entry here and its test.

The kinds that came before this registry (kill, pause, resume, restart, delay, heal, cut, partition, reconnect,
freeze) still have their parts in model/faults.py, model/schedule.py, model/plan.py, the engine and the launcher.
"""

from __future__ import annotations

from tasknet.model.kinds.base import FaultError, FaultKind
from tasknet.model.kinds.slow import Slow

KINDS: dict[str, FaultKind] = {k.name: k for k in (Slow(),)}

__all__ = ["KINDS", "FaultError", "FaultKind"]
