"""When a run has failed although no process has exited: the launcher's rules, checked every loop.

A run is `complete` only when the plant and the center ran every tick (the
center exits 0 after the last one).  It is `failed`, with a one-line reason,
as soon as one of these holds (docs/architecture.md, "Outcomes"):

    router     the Zenoh router process died: every link of the run went with it
    frozen     the plant's or the center's process has been stopped (SIGSTOP: not by a pause fault) for longer
               than the run's grace (`tasknet up --grace S`, deploy/launch/freezes.py); shorter freezes only cost time
    cut off    the plant's or the center's liveliness token has been gone for the grace while its process
               runs (not stopped) and no fault paused it: it cannot reach the run (or the run it); a session
               whose lease lapsed and came back within the grace is waited for
    stalled    lock-step: the plant has published no new x(t) for the watchdog plus STALL_MARGIN_S
               (not judged while the launcher's own queue is long: its view would be stale).  In
               realtime the wall clock drives the plant: a plant that stops is dead or frozen, which
               its exit code or `cut off` tell (an overloaded launcher sees x(t) late, not the plant stop)
    no sensor  no sensor's token has been alive for the grace (after tick 0, before the end)

Process exits (plant or center non-zero, tick 0 never reached) are handled by the supervisor itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

STALL_MARGIN_S = 5.0


@dataclass
class Watch:
    """What the rules look at, filled in by the supervisor from the cluster, the recorder and the controller."""

    router_exit: int | None          # the router's exit code once it has died (None: alive, or no router)
    gone_for: dict[str, float]       # plant / center: seconds since their token went
    running: set[str]                # names of the child processes still running
    paused: set[str]                 # nodes a fault has paused
    started: bool                    # tick 0 has been released
    complete: bool                   # the center has said the run is done
    plant_tick: int
    plant_still_s: float             # seconds since plant_tick last grew
    live_sensors: int
    sensors_gone_s: float            # seconds without any live sensor (0 while some is alive)
    deadline_s: float
    period_s: float | None
    grace_s: float = 15.0            # a frozen or cut-off role is waited for this long (deploy/launch/freezes.py)
    frozen: dict[str, float] = field(default_factory=dict)   # child -> seconds its process has been stopped


def stall_limit(deadline_s: float, period_s: float | None, grace_s: float = 0.0) -> float:
    """How long the plant may publish no new x(t) before the run counts as stalled (inf: realtime): the watchdog,
    or a frozen role's grace, and a margin."""
    return max(deadline_s, grace_s) + STALL_MARGIN_S if period_s is None else float("inf")


def plant_still(now: float, moved_at: float, released_at: float | None, backlog: int, backlog_limit: int) -> float:
    """Seconds the plant has published no new x(t), as the launcher sees it.

    Counted from the release of tick 0 at the earliest: the start-up before it (seconds at N = 300)
    is not the plant standing still.  0 while the launcher's own queue is longer than backlog_limit
    (overload): its view of the plant is stale then, not the plant."""
    if backlog > backlog_limit:
        return 0.0
    return now - max(moved_at, released_at if released_at is not None else now)


def failure(w: Watch) -> str | None:
    """The reason the run has failed, or None while it may go on."""
    if w.router_exit is not None:
        return f"the Zenoh router died (exit code {w.router_exit}): every node lost its links"
    if not w.started or w.complete:
        return None
    for role in ("plant", "center"):
        frozen = w.frozen.get(role)
        if frozen is not None and frozen > w.grace_s:
            return (f"{role} frozen past the grace: its process has been stopped {frozen:.1f} s, not by a fault "
                    f"(--grace {w.grace_s:g} s)")
        gone = w.gone_for.get(role)
        if gone is not None and gone >= w.grace_s and role in w.running and role not in w.paused and frozen is None:
            return f"{role} cut off: its liveliness token has been gone {gone:.1f} s while its process runs"
    if "plant" not in w.paused and "plant" not in w.frozen and \
            w.plant_still_s >= stall_limit(w.deadline_s, w.period_s, w.grace_s):
        return f"the plant stopped advancing: no new x(t) for {w.plant_still_s:.1f} s (at tick {w.plant_tick})"
    if w.live_sensors == 0 and w.sensors_gone_s >= w.grace_s:
        return f"every sensor is lost: none has been alive for {w.sensors_gone_s:.1f} s"
    return None


class SensorsGone:
    """Seconds without any live sensor (the clock starts when the last one goes)."""

    def __init__(self) -> None:
        self._since: float | None = None

    def seconds(self, live: int) -> float:
        if live:
            self._since = None
            return 0.0
        now = time.monotonic()
        self._since = self._since or now
        return now - self._since
