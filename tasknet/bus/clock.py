"""Deadlines of the two time modes (docs/architecture.md, "Time modes").

Lock-step: every wait is a watchdog of `deadline_s` seconds.  Realtime: tick t
spans [t0 + t P, t0 + (t + 1) P) of the wall clock (one host, or hosts with
synchronised clocks), t0 chosen by the center when it releases tick 0 and sent
in the start and tick messages.  Budgets inside one period:

    plant      publishes x(t), y(t) at t0 + t P; applies u(t) at t0 + (t + 1) P (held if late)
    center     waits for xhat_s(t) until t0 + (t + 1 - CENTER_MARGIN) P
               (lock-step: and, every PACE_TICKS, for every sensor in sync to be that far along)
    sensor     step t (y(t) -> xhat(t+1)): inputs until t0 + (t + 1) P,
               round l until t0 + (t + 1 + SENSOR_SPAN (l + 1) / L) P
"""

from __future__ import annotations

import time
import zlib

# ticks ahead of the one a role is at that a message may legitimately be (further on: counted late, or the
# role has fallen behind and resynchronises; agents/inbox.py, center/inbox.py, plant/process.py)
MESSAGE_WINDOW = 8
CENTER_MARGIN = 0.1
SENSOR_SPAN = 0.6
# Lock-step pace: model/pace.py (the engine sends the same beacons when it models lost finals, I30).
from tasknet.model.pace import PACE_TICKS, beacon_at  # noqa: E402, F401

# Realtime: tick 0 begins this long after the release, so that what every process does on the release
# (its first health report, the launcher's first membership report, N wake-ups) is over before the first
# period: with 0.1 s the first 10-20 ticks of the paper scenario at 15 ms ran late (2026-12-16).
REALTIME_LEAD_S = 0.5
REALTIME_LEAD_S_PER_SENSOR = 0.005
# ... and the center announces t0 to the sensors as it releases tick 0, so that every role rehearses its
# tick's work WARM_UP_S before t0: after the lead's sleep the first ticks otherwise run on cold caches (a
# process woken after a long sleep on this VM takes 3x the CPU for the same work; y(0) reached the 30
# sensors over 15 ms, and s(1)'s estimate came late at the center in 2 of 3 runs at 15 ms)
WARM_UP_S = 0.01


def stagger(name: str) -> float:
    """A fraction in [0, 1) fixed per process: where in its period its periodic work (records, health)
    falls.  Phases from tick 0 on would line 32 processes' flushes and reports up at one instant, a
    burst that made every ~68th tick of a 15 ms realtime run late (and its first ones)."""
    return (zlib.crc32(name.encode()) % 1000) / 1000


def realtime_lead(n_sensors: int) -> float:
    """Seconds from the release of tick 0 to its wall-clock start t0 (realtime mode)."""
    return REALTIME_LEAD_S + REALTIME_LEAD_S_PER_SENSOR * n_sensors


class Clock:
    def __init__(self, period_s: float | None, watchdog_s: float) -> None:
        self.period_s = period_s
        self.watchdog_s = watchdog_s
        self.t0: float | None = None

    @property
    def realtime(self) -> bool:
        return self.period_s is not None

    @property
    def started(self) -> bool:
        return self.t0 is not None

    def start(self, t0: float) -> None:
        if self.realtime and t0 > 0 and self.t0 is None:
            self.t0 = t0

    def at(self, ticks: float) -> float:
        """Wall time at which `ticks` (fractional) periods have passed since t0."""
        return self.t0 + ticks * self.period_s

    def timeout(self, ticks: float, scale: float = 1.0) -> float:
        """Seconds to wait: until tick `ticks` in realtime, else the watchdog (times scale)."""
        if self.realtime and self.t0 is not None:
            return max(0.0, self.at(ticks) - time.time())
        return self.watchdog_s * scale

    def current_tick(self) -> int:
        return int((time.time() - self.t0) // self.period_s) if self.realtime and self.t0 is not None else -1
