"""Did a realtime run keep up with its period?  Counted from every node's counters (or live health reports).

Kept up means: under KEEP_UP_LATE of the messages came after their deadline, the
center never predicted open loop, the plant never held a late u(t), no sensor
skipped a tick to catch up with the wall clock, and no node was lost.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

KEEP_UP_LATE = 0.01


@dataclass
class KeepUp:
    period_ms: float
    received: int
    late: int
    missed: int
    open_loop: int
    held_inputs: int
    skipped: int
    lost_nodes: int

    @property
    def late_fraction(self) -> float:
        return self.late / self.received if self.received else 0.0

    @property
    def kept_up(self) -> bool:
        return self.late_fraction < KEEP_UP_LATE and not (self.open_loop or self.held_inputs or self.skipped
                                                           or self.lost_nodes)

    def line(self) -> str:
        verdict = "kept up" if self.kept_up else "did NOT keep up"
        return (f"period {self.period_ms:g} ms: {verdict} ({100 * self.late_fraction:.1f} % of messages late, "
                f"{self.missed} iterates missed, {self.open_loop} open-loop ticks, {self.held_inputs} u held, "
                f"{self.skipped} sensor ticks skipped)")

    def as_dict(self) -> dict:
        return {**asdict(self), "late_fraction": self.late_fraction, "kept_up": self.kept_up}


def keep_up(counters: dict[str, dict | None], period_ms: float, lost_nodes: int = 0) -> KeepUp:
    """counters: per process (plant, center, sensor/<i>), the Counters fields (counters.json or health stats)."""
    def total(field: str) -> int:
        return sum(int((c or {}).get(field, 0) or 0) for c in counters.values())

    return KeepUp(period_ms=period_ms, received=total("received"), late=total("late"), missed=total("missed"),
                  open_loop=total("open_loop"), held_inputs=total("held_inputs"), skipped=total("skipped"),
                  lost_nodes=lost_nodes)
