"""What a fault kind is, as a class (issue 43): everything about one kind in one place.

    name, does, color, fields    its action's name, its help, its colour in the figures, the fields an entry of it
                                 carries beyond tick, action and node
    check / toml / describe      a faults file's entry of it checked (FaultError naming the field), written back,
                                 told in one line
    schedule / text / parse      its part of the run's fault plan (model/plan.py, plan.json): when it acts, by step,
    / check_part                 in a text form each node reads back, checked against the scenario
    decision / decisions         what its part gives each role per step: a sensor's view of the decision it steps
                                 on (the sensor process and replay), and the same for every sensor and run at
                                 once (the engine, model/engine_delivery.py) -- one rule in two forms, side by side

A kind with a part of its own (`part`) is scripted: its part travels in plan.json and the nodes apply it by step,
exactly in lock-step, and the launcher only says that it acted.  The kinds from before this class (model/kinds/
process.py, links.py, hosts.py) hold their entry's side here, the process and host kinds their outages too
(process.kills_of, outages_of; hosts.partition_outages); the links' schedules are still the plan's fixed parts
(model/schedule.py), and their live actions the launcher's.  A live request is read as an entry is
(model/faults.live_fault), `arguments` are its command's, and a live fault of a kind with a part amends the
plan (model/plan.FaultPlan.amended).  Sensors are 0-based in a part's rules, 1-based in
its text.  Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class FaultError(ValueError):
    """A fault entry or a node name is malformed (the message names the field)."""


@dataclass(frozen=True)
class Arg:
    """One argument of a kind's live command (`tasknet NAME NODE ...`, deploy/cli/cli_cluster.py): its flags (a
    positional one's name is its field), the fault field it fills, argparse's keywords."""
    flags: tuple[str, ...]
    field: str
    options: Mapping[str, Any] = field(default_factory=dict)


class FaultKind:
    """A kind of scripted fault; subclasses fill in each part (model/kinds/slow.py is one)."""

    name: str = ""
    on: str = "node"             # what its entries name: "node" (plant, center, sensor/<i>) or "host"
    does: str = ""
    color: str = "tab:gray"
    fields: frozenset[str] = frozenset()   # beyond tick, action and node
    command: bool = False        # a live command of its own (`tasknet NAME`) ...
    arguments: tuple[Arg, ...] = ()   # ... taking these beyond its node
    needs_peer: bool = False     # an entry names the link's other end (peer), not only may
    timing_only: bool = False    # it only costs time in lock-step: the engine applies nothing
    part: str = ""               # its part's name in plan.json, if it has a part of its own (else "")

    # -- a faults file's entry -------------------------------------------------------------------------------
    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        """Its own fields of `entry` (a [[faults]] table whose tick, action and node are checked), as Fault's
        keyword arguments; FaultError naming `here.field`."""
        return {}

    def check_live(self, fault: Any, grace_s: float) -> None:
        """What a live request of it must meet beyond a faults file's entry (the run's grace `grace_s`)."""

    def toml(self, fault: Any) -> list[str]:
        """Its own fields' lines in a faults file (model/faults.faults_toml)."""
        return []

    def describe(self, fault: Any) -> str:
        return f"{self.name} {fault.node}"

    # -- its part of the fault plan -------------------------------------------------------------------------
    def schedule(self, faults: Sequence[Any]) -> tuple:
        """Its rules, from a run's scripted faults (of every kind: another kind may end one of its own)."""
        raise NotImplementedError

    def text(self, rules: tuple) -> str:
        raise NotImplementedError

    def parse(self, text: str) -> tuple:
        """Rules from `text`; ValueError naming the part."""
        raise NotImplementedError

    def check_part(self, rules: tuple, n_sensors: int, last_tick: int) -> None:
        """Its rules name the scenario's sensors at ticks within the run; ValueError naming the part."""

    # -- what it gives each role per step -----------------------------------------------------------------
    def decision(self, rules: tuple, sensor: int, t: int, eta: int, t_eta: int) -> tuple[int, int]:
        """The decision (eta, t_eta) sensor `sensor` steps on in step t, given the one it has."""
        return eta, t_eta

    def decisions(self, rules: tuple, t: int, t_eta: np.ndarray) -> np.ndarray:
        """decision() for every run and sensor at once: t_eta (R, N) -> the t_eta each steps on."""
        return t_eta
