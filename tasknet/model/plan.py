"""A run's fault plan: what the roles are told of its scripted faults, by step, as one object (issue 43).

The launcher makes it once from the run's `[[faults]]` (`FaultPlan.of`), writes it into the run folder as
`plan.json`, and every node reads its part from there (`tasknet node ... --plan FILE`): the sensors their cuts,
link losses, kills and outages, the center the kills (its failover, I31), every role the nodes' own losses.  Each
part is a schedule of model/schedule.py (when each fault acts, by step); its text form is that module's.  A plan
read from a file is checked against the scenario (its sensors exist, its links are edges, its ticks fall within
the run): a FaultPlanError naming the part.  Pure: no I/O but the JSON text handed in and out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from tasknet.model.kinds import PLANNED, FaultKind
from tasknet.model.kinds.process import kills_of
from tasknet.model.schedule import (
    Edge,
    LinkLoss,
    OwnLoss,
    Received,
    Steps,
    computes,
    cuts_of,
    format_cuts,
    format_kills,
    format_losses,
    format_outages,
    format_own_losses,
    loss_schedule,
    losses_into,
    own_loss_schedule,
    parse_cuts,
    parse_kills,
    parse_losses,
    parse_outages,
    parse_own_losses,
    scripted_cuts,
    scripted_outages,
)

KIND_OF_PART: dict[str, FaultKind] = {k.part: k for k in PLANNED.values()}   # (the parts of model/kinds/)
PARTS = ("cuts", "losses", "kills", "own_losses", "outages", *KIND_OF_PART)
VERSION = 1


class FaultPlanError(ValueError):
    """A plan that is not one of this scenario's (one line naming the part)."""


@dataclass(frozen=True)
class FaultPlan:
    """Sensors 0-based, as everywhere in model/ (1-based only in the text of plan.json and in a sensor's script,
    which is keyed as the bus names sensors).  cuts: edge -> its cut steps (I26); losses: the link losses (I27);
    kills: sensor -> the tick it is killed at for good (I29); own_losses: each node's own loss (I30); outages:
    sensor -> (down, back), those in `paused` a pause (I32, I33); parts: the parts of the kinds of model/kinds/, by name
    (each its kind's rules)."""
    cuts: dict[Edge, Steps] = field(default_factory=dict)
    losses: tuple[LinkLoss, ...] = ()
    kills: dict[int, int] = field(default_factory=dict)
    own_losses: tuple[OwnLoss, ...] = ()
    outages: dict[int, tuple[int, int]] = field(default_factory=dict)
    paused: frozenset[int] = frozenset()
    parts: dict[str, tuple] = field(default_factory=dict)

    @classmethod
    def of(cls, faults: Sequence, sc: Any, exact_outages: bool = True, where: dict[str, str] | None = None
           ) -> FaultPlan:
        """The plan of these scripted faults: outages exact (I32) where `exact_outages` (lock-step), the nodes
        placed on hosts by `where` (a host's partition is its sensors' outage, I33)."""
        outages, paused = scripted_outages(faults, {int(s) for s in sc.schedule}, sc.adjacency, exact_outages, where)
        return cls(cuts=scripted_cuts(faults, sc.adjacency, outages), losses=tuple(loss_schedule(faults)),
                   kills=kills_of(faults), own_losses=tuple(own_loss_schedule(faults)),
                   outages=dict(outages), paused=frozenset(paused),
                   parts={part: rules for part, kind in KIND_OF_PART.items() if (rules := kind.schedule(faults))})

    def amended(self, faults: Sequence) -> FaultPlan:
        """This plan with the parts of model/kinds/ made anew from `faults` (the scripted ones and those applied live
        since): a live fault of a kind with a part of its own (I36)."""
        return replace(self, parts={part: rules for part, kind in KIND_OF_PART.items()
                                    if (rules := kind.schedule(faults))})

    @property
    def empty(self) -> bool:
        return not (self.cuts or self.losses or self.kills or self.own_losses or self.outages or self.parts)

    def sensor_script(self, sensor: int, nbrs: Sequence[int], seed: int, run: int, restarted: bool) -> SensorScript:
        """What this plan tells sensor `sensor` (1-based; its neighbours `nbrs` 1-based) of its own steps and of
        the links into it; `restarted`: the process a restart started."""
        i = sensor - 1
        own = self.outages.get(i)
        rejoin_at = own[1] if restarted and own else None
        return SensorScript(
            stop_at=None if restarted else own[0] if own else self.kills.get(i),
            pauses=i in self.paused, back_at_tick=own[1] if own else None, rejoin_at=rejoin_at,
            cut_steps=cuts_of(self.cuts, i, without=own if rejoin_at is not None else None),
            cut_steps_rejoined=cuts_of(self.cuts, i, without=own),
            losses=losses_into(list(self.losses), i, [j - 1 for j in nbrs], seed, run),
            neighbours_back_at={j + 1: r for j, (_, r) in self.outages.items() if j + 1 in nbrs},
            kills={j + 1: k for j, k in self.kills.items()}, outages={j + 1: kr for j, kr in self.outages.items()},
            parts=tuple((KIND_OF_PART[part], rules) for part, rules in self.parts.items()))

    def to_json(self) -> dict[str, Any]:
        """plan.json's content: each part in model/schedule.py's text form."""
        return {"v": VERSION, "cuts": format_cuts(self.cuts), "losses": format_losses(self.losses),
                "kills": format_kills(self.kills),
                "own_losses": format_own_losses(self.own_losses),
                "outages": format_outages(self.outages, set(self.paused)),
                **{part: KIND_OF_PART[part].text(rules) for part, rules in self.parts.items()}}

    @classmethod
    def from_json(cls, data: Any, sc: Any) -> FaultPlan:
        """A plan as plan.json holds it, checked against the scenario `sc`."""
        if not isinstance(data, dict) or data.get("v") != VERSION:
            raise FaultPlanError(f"not a fault plan (an object with v = {VERSION})")
        unknown = sorted(set(data) - {"v", *PARTS})
        if unknown:
            raise FaultPlanError(f"{unknown[0]}: not a part of a fault plan ({', '.join(PARTS)})")
        text = {}
        for part in PARTS:
            value = data.get(part, "")
            if not isinstance(value, str) or len(value) > 1_000_000:
                raise FaultPlanError(f"{part}: must be the schedule's text, got {type(value).__name__}")
            text[part] = value
        paused: set[int] = set()
        try:
            plan = cls(cuts=parse_cuts(text["cuts"]), losses=tuple(parse_losses(text["losses"])),
                       kills=parse_kills(text["kills"]), own_losses=tuple(parse_own_losses(text["own_losses"])),
                       outages=parse_outages(text["outages"], paused), paused=frozenset(paused),
                       parts={part: rules for part, kind in KIND_OF_PART.items() if (rules := kind.parse(text[part]))})
        except ValueError as exc:
            raise FaultPlanError(str(exc)) from None
        plan.check(sc)
        return plan

    def check(self, sc: Any) -> None:
        """Every part names the scenario's sensors and edges, at ticks within the run (FaultPlanError)."""
        n, last = sc.n_sensors, sc.horizon + 1
        adjacent = sc.adjacency.astype(bool)

        def sensor(part: str, j: int) -> None:
            if not 0 <= j < n:
                raise FaultPlanError(f"{part}: sensor {j + 1} is not one of the scenario's 1..{n}")

        def ticks(part: str, *values: int | None) -> None:
            for v in values:
                if v is not None and v > last:
                    raise FaultPlanError(f"{part}: tick {v} is past the run's end ({last})")

        def link(part: str, i: int, j: int, sep: str) -> None:
            sensor(part, i)
            sensor(part, j)
            if not adjacent[i, j]:
                raise FaultPlanError(f"{part}: {i + 1}{sep}{j + 1} is no link of the graph")

        for (i, j), steps in self.cuts.items():
            link("cuts", i, j, "-")
            for start, end in steps:
                ticks("cuts", start, end)
        for rule in self.losses:
            link("losses", rule.sender, rule.receiver, ">")
            ticks("losses", rule.start, rule.end)
        for j, k in self.kills.items():
            sensor("kills", j)
            ticks("kills", k)
        for rule in self.own_losses:
            if rule.node.startswith("sensor/"):
                sensor("own_losses", int(rule.node.split("/")[1]) - 1)
            ticks("own_losses", rule.start, rule.end)
        for j, (down, back) in self.outages.items():
            sensor("outages", j)
            ticks("outages", down, back)
        for part, rules in self.parts.items():
            try:
                KIND_OF_PART[part].check_part(rules, n, last)
            except ValueError as exc:
                raise FaultPlanError(str(exc)) from None


EMPTY = FaultPlan()


@dataclass(frozen=True)
class SensorScript:
    """A sensor's part of the plan, as data its loop and its inbox read (never write).

    stop_at: the step it stops before, killed or paused by script (I29, I32), None if it never does; pauses: that
    stop is a pause (it idles and rejoins by itself at back_at_tick; a killed one's restart is a new process);
    rejoin_at: this process was started by a scripted restart and rejoins at exactly that step; cut_steps:
    neighbour -> the steps its iterates are cut (I26), and cut_steps_rejoined the same once its own outage is over;
    losses: neighbour -> the losses on the link from it (I27); neighbours_back_at: neighbour -> the step it is
    waited for again after its scripted outage (I32); parts: the parts of the kinds of model/kinds/, whose
    rules say what it steps on (`steps_on`)."""
    stop_at: int | None
    pauses: bool
    back_at_tick: int | None
    rejoin_at: int | None
    cut_steps: dict[int, Steps]
    cut_steps_rejoined: dict[int, Steps]
    losses: dict[int, Received]
    neighbours_back_at: dict[int, int]
    kills: dict[int, int]
    outages: dict[int, tuple[int, int]]
    parts: tuple[tuple[FaultKind, tuple], ...] = ()

    def steps_on(self, sensor: int, t: int, eta: int, t_eta: int) -> tuple[int, int]:
        """The decision sensor `sensor` (0-based) steps on in step t, given the one it has (model/kinds/)."""
        for kind, rules in self.parts:
            eta, t_eta = kind.decision(rules, sensor, t, eta, t_eta)
        return eta, t_eta

    def amended(self, part: str, rules: tuple) -> SensorScript:
        """This script with `part`'s rules replaced (a live amendment of the plan, deploy/launch/controller.py)."""
        kind = KIND_OF_PART[part]
        return replace(self, parts=(*((k, r) for k, r in self.parts if k is not kind), *(((kind, rules),) if rules
                                                                                            else ())))

    def computes(self, j: int, t: int) -> bool:
        """Whether sensor j (1-based) computes step t by the script (model/schedule.computes)."""
        return computes(self.kills, self.outages, j, t)

    @classmethod
    def none(cls) -> SensorScript:
        """No scripted fault at all."""
        return cls(None, False, None, None, {}, {}, {}, {}, {}, {})
