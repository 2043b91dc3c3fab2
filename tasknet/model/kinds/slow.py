"""`slow`: a sensor whose clock runs `by` ticks slow (issue 43's example of a small fault kind).

    action = "slow", node = "sensor/<i>", by = k        from its tick's step until a `heal` of the node, or its
                                                          next `slow` (which replaces it)

Interpretation I35 (docs/interpretations.md): sensor i's clock reads t - k, so in Algorithm 2's predicted
controller uhat_i(t) = K (xhat_i(t) - r(t)) + u_r(t) it looks the reference up k ticks behind,
r(t - k) and u_r(t - k).  The reference of stage eta depends on t - t_eta only (model/reference.ReferenceTable),
so that is the decision (eta, t_eta + k): a stale tick, which the realised error map and the center's sound
bound already take (model/realised.Step.tick).  Messages keep their tick labels (the transport's clock is not
the algorithm's), and the control phase (t >= T_u) is the run's.  Sensors only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tasknet.model.kinds.base import Arg, FaultError, FaultKind

MAX_BY = 10_000   # ticks: longer than any stage a scenario allows is no different


@dataclass(frozen=True)
class SlowRule:
    """Sensor (0-based) steps on its clock `by` ticks slow over steps [start, end) (end None: to the run's end)."""
    sensor: int
    by: int
    start: int
    end: int | None

    def covers(self, t: int) -> bool:
        return self.start <= t and (self.end is None or t < self.end)


class Slow(FaultKind):
    name = "slow"
    does = "a sensor's clock runs BY ticks slow: it predicts the center's control on the reference BY ticks behind"
    color = "tab:gray"
    fields = frozenset({"by"})
    part = "slow_clocks"
    command = True
    arguments = (Arg(("by",), "by", {"type": int, "help": f"the ticks its clock is behind (1..{MAX_BY})"}),)

    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        if not str(entry.get("node", "")).startswith("sensor/"):
            raise FaultError(f"{here}.node: slow is for sensors only (their clock is the algorithm's), got "
                             f"{entry.get('node')!r}")
        by = entry.get("by")
        if by is None:
            raise FaultError(f"{here}.by: missing field (slow needs by, the ticks its clock is behind)")
        if isinstance(by, bool) or not isinstance(by, int) or not 1 <= by <= MAX_BY:
            raise FaultError(f"{here}.by: must be an integer number of ticks in 1..{MAX_BY}, got {by!r}")
        return {"by": by}

    def toml(self, fault: Any) -> list[str]:
        return [f"by = {fault.by}"]

    def describe(self, fault: Any) -> str:
        return f"slow {fault.node} by {fault.by} ticks"

    def schedule(self, faults: Sequence[Any]) -> tuple[SlowRule, ...]:
        rules: list[SlowRule] = []
        running: dict[int, tuple[int, int]] = {}   # sensor -> (by, start)

        def end(i: int, t: int) -> None:
            by, start = running.pop(i)
            if t > start:
                rules.append(SlowRule(i, by, start, t))

        for f in sorted(faults, key=lambda f: f.tick):
            if not f.node.startswith("sensor/") or f.action not in ("slow", "heal") or f.peer:
                continue
            i = int(f.node.split("/")[1]) - 1
            if i in running:
                end(i, f.tick)
            if f.action == "slow":
                running[i] = (f.by, f.tick)
        rules += [SlowRule(i, by, start, None) for i, (by, start) in running.items()]
        return tuple(sorted(rules, key=lambda r: (r.sensor, r.start)))

    def text(self, rules: tuple[SlowRule, ...]) -> str:
        return ",".join(f"{r.sensor + 1}:{r.by}:{r.start}:{'' if r.end is None else r.end}" for r in rules)

    def parse(self, text: str) -> tuple[SlowRule, ...]:
        rules = []
        for item in filter(None, text.split(",")):
            parts = item.split(":")
            try:
                sensor, by, start = (int(v) for v in parts[:3])
                end = int(parts[3]) if parts[3] else None
            except (ValueError, IndexError):
                raise ValueError(f"{self.part}: {item!r} is not SENSOR:BY:FROM:TO") from None
            if len(parts) != 4 or sensor < 1 or by < 1 or start < 0 or (end is not None and end <= start):
                raise ValueError(f"{self.part}: {item!r} is not SENSOR:BY:FROM:TO (1-based sensor, by >= 1, "
                                 "FROM < TO)")
            rules.append(SlowRule(sensor - 1, by, start, end))
        return tuple(rules)

    def check_part(self, rules: tuple[SlowRule, ...], n_sensors: int, last_tick: int) -> None:
        for r in rules:
            if not 0 <= r.sensor < n_sensors:
                raise ValueError(f"{self.part}: sensor {r.sensor + 1} is not one of the scenario's 1..{n_sensors}")
            if max(r.start, r.end or 0) > last_tick:
                raise ValueError(f"{self.part}: tick {max(r.start, r.end or 0)} is past the run's end ({last_tick})")

    def decision(self, rules: tuple[SlowRule, ...], sensor: int, t: int, eta: int, t_eta: int) -> tuple[int, int]:
        for r in rules:
            if r.sensor == sensor and r.covers(t):
                return eta, t_eta + r.by
        return eta, t_eta

    def decisions(self, rules: tuple[SlowRule, ...], t: int, t_eta: np.ndarray) -> np.ndarray:
        behind = np.zeros(t_eta.shape[-1], dtype=t_eta.dtype)
        for r in rules:
            if r.covers(t):
                behind[r.sensor] = r.by
        return t_eta + behind if behind.any() else t_eta
