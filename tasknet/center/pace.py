"""The pace (lock-step): no sensor in sync falls more than 2 PACE_TICKS behind the center (bus/clock.py).

Every sensor sends its final estimate, as a beacon, on the ticks bus/clock.beacon_at gives it; at tick t the
center waits for the beacons of tick t - PACE_TICKS."""

from __future__ import annotations

import time

from tasknet.bus.clock import PACE_TICKS, beacon_at
from tasknet.bus.runtime import RoleRuntime, wait_until
from tasknet.center.inbox import CenterInbox

RESYNC_WAIT_S = 3.0     # lock-step: how long a resynchronising s(t) (or backup) is waited for


class Pace:
    def __init__(self, rt: RoleRuntime, inbox: CenterInbox, alive: set[str]) -> None:
        self.rt, self.inbox, self.alive = rt, inbox, alive
        self.unready_since: dict[int, float] = {}   # alive sensors seen resynchronising, since when
        self.beaconing = [[(role, i) for role, i in inbox.sensor_of.items() if beacon_at(i + 1, k)]
                          for k in range(PACE_TICKS)]

    def lagging(self, tau: int) -> list[int]:
        """Sensors (0-based) whose beacon falls on tau that the pace waits for: in sync (alive, `ready`) and
        not at tau yet, or alive and resynchronising for less than RESYNC_WAIT_S (it rejoins at the tick
        the run waits at, not behind a run that raced on without it)."""
        now, late = time.monotonic(), []
        ready, progress = self.inbox.ready, self.inbox.progress
        for role, i in self.beaconing[tau % PACE_TICKS]:
            if role not in self.alive:
                continue
            if role in ready:
                self.unready_since.pop(i, None)
                if progress.get(i, -1) < tau:
                    late.append(i)
            elif now - self.unready_since.setdefault(i, now) < RESYNC_WAIT_S:
                late.append(i)
        return late

    def wait(self, t: int, timeout: float) -> None:
        """At tick t: until every sensor whose beacon fell on t - PACE_TICKS has reported it (asking again)."""
        tau, rt = t - PACE_TICKS, self.rt
        if tau >= 0 and self.lagging(tau):
            wait_until(rt, lambda: not self.lagging(tau), self.inbox.on_message, timeout,
                       recover=lambda: [rt.keys.est(i + 1, tau, rt.sc.L) for i in self.lagging(tau)])
