"""Roles frozen from outside: a process stopped (SIGSTOP, a debugger, a stalled VM) that no pause fault stopped.

A frozen role only costs time: in lock-step everyone waits for it, up to the run's grace (`tasknet up
--grace S`), and it recovers what it missed when it continues (bus/recovery.py).  The launcher tells frozen
from gone where it sees the process: a child's state in /proc is T while it is stopped.  Each freeze is an
event ("plant frozen: ...", "plant continued after 5.0 s frozen") and `tasknet status` says "frozen 4.8 s";
past the grace the plant or the center fails the run (deploy/launch/verdict.py) and a sensor is lost (its neighbours
leave it out, and it rejoins if it continues).  Across hosts the launcher sees no process: the grace alone.
"""

from __future__ import annotations

import time

GRACE_S = 15.0          # the default grace: a frozen role is waited for this long (a 10 s freeze survives)
CHECK_EVERY_S = 0.25    # the children's states are read this often (~33 small reads)


def stopped(pid: int) -> bool:
    """Whether the process is stopped: its state in /proc/<pid>/stat is T (stopped) or t (traced)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            text = f.read()
    except OSError:
        return False
    end = text.rfind(b")")
    return end > 0 and text[end + 2:end + 3] in (b"T", b"t")


class Freezes:
    """The launcher's children that are stopped without a pause fault, since when; events when they freeze,
    continue, or pass the grace."""

    def __init__(self, grace_s: float, event) -> None:
        self.grace_s = grace_s
        self.event = event                       # event(text, level)
        self.since: dict[str, float] = {}        # child name -> when it was first seen stopped
        self.lost: set[str] = set()              # ... frozen past the grace (reported once)
        self._checked = 0.0

    def check(self, children, paused: set[str]) -> None:
        """Read the children's states (at most every CHECK_EVERY_S)."""
        now = time.monotonic()
        if now - self._checked < CHECK_EVERY_S:
            return
        self._checked = now
        for child in children:
            name = child.name
            frozen = name not in paused and child.alive() and stopped(child.proc.pid)
            if frozen and name not in self.since:
                self.since[name] = now
                self.event(f"{name} frozen: its process is stopped (not paused by a fault); waited for up to the "
                           f"grace ({self.grace_s:g} s)", "WARN")
            elif frozen and name not in self.lost and now - self.since[name] > self.grace_s:
                self.lost.add(name)
                self.event(f"{name} frozen past the grace ({self.grace_s:g} s): lost", "WARN")
            elif not frozen and name in self.since:
                held = now - self.since.pop(name)
                self.lost.discard(name)
                if child.alive():
                    self.event(f"{name} continued after {held:.1f} s frozen")

    def frozen_for(self, name: str) -> float | None:
        """Seconds `name` has been frozen, or None."""
        since = self.since.get(name)
        return None if since is None else time.monotonic() - since
