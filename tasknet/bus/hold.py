"""A lock-step hold: the whole run stopped between two ticks until it is told to go on (issue 43).

The plant is the run's pace in lock-step: it publishes x(t) and every y_i(t) only once u(t - 1) has come.  Held
at tick T it has applied u(T - 1) and publishes nothing of T until `go`; every sensor has done its step T - 1 and
the center its tick T - 1, so a fault applied meanwhile reaches a quiet cluster and acts from step T on.  While
a hold is set no lock-step wait of any role expires (the watchdog would take a held run for a stalled one).
Set by `tasknet up --hold-at T`, `tasknet hold RUN T` or the Python API's `until(tick=T)`; ended by `go`.
"""

from __future__ import annotations


class Hold:
    """The hold this node was told of: `at`, the tick the run holds at (None: no hold); `held`, the plant is
    holding there now."""

    def __init__(self, at: int | None = None, lockstep: bool = True) -> None:
        self.lockstep = lockstep   # (realtime: the wall clock paces the run, nothing holds it)
        self.at = at if lockstep else None
        self.held = False

    @property
    def on(self) -> bool:
        """A hold is set (reached or not): lock-step waits do not expire."""
        return self.at is not None

    def due(self, t: int) -> bool:
        """The plant, about to publish tick t, holds here: the hold's tick, or the first tick after it (a hold that
        came too late holds where it can, and says so)."""
        return self.at is not None and self.at <= t

    def set(self, at: int) -> None:
        if self.lockstep and at != self.at:   # (told again: the launcher repeats it until every report has it)
            self.at, self.held = at, False

    def go(self) -> None:
        self.at, self.held = None, False
