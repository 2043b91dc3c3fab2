"""When a peer's token going counts: a frozen role only costs time (deploy/launch/freezes.py).

A node that was frozen (a wait that overran, or SIGCONT) saw its session lapse and come back: every remote
token it knew went and returned meanwhile, so a going is applied only if it still holds after a grace.  In
lock-step a peer's going may be that peer's freeze: it is parked for the peer's grace unless the launcher said
the peer is gone (its process ended, or was paused on purpose).  bus/session.BusNode asks this part what to do
with each going and each return from a wait; the session wiring stays there."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from tasknet.bus.keys import Keys

log = logging.getLogger("tasknet.bus")

FROZEN_S = 1.0   # a wait that overran its timeout by this much, or SIGCONT: this process was frozen
READY_SETTLE_S = 0.3   # lock-step: a `ready` going alone waits this long for its `alive` to go too (a freeze)

OnChange = Callable[[str, bool], None]


class Goings:
    def __init__(self, keys: Keys, role: str, lease_ms: int) -> None:
        self.keys, self.role = keys, role
        self.grace_s = 2 * lease_ms / 1000 + 2.0   # this node's own freeze: its session lapsed and comes back
        self.peer_grace_s = 0.0   # lock-step: a peer's going is a freeze until this long (RoleRuntime sets it)
        self.continued_at: Callable[[], float] = lambda: -1e9   # SIGCONT time (RoleRuntime sets it)
        self.frozen_s = 0.0       # time spent frozen, not yet claimed by a waiter (pop_frozen)
        self.freezes = 0          # how often this process found itself frozen (what it was sent meanwhile may be lost)
        self.returned_at = time.monotonic()   # when the last wait returned (BusNode._take)
        self.continue_seen = -1e9             # the last SIGCONT noted
        self._grace_until = -1e9
        # tokens gone and not applied yet: key -> (its watcher, when it is applied unless it comes back)
        self.parked: dict[str, tuple[OnChange, float]] = {}
        self._gone: set[str] = set()   # roles the launcher said are gone (their goings apply at once)
        self._up: set[str] = set()     # roles whose alive token is up: a `ready` going alone is on purpose
        self._alive_prefix, self._ready_prefix = keys.alive(""), keys.ready("")

    def is_parked(self, role: str) -> bool:
        """Whether a going of `role`'s tokens is being waited out (a freeze, maybe)."""
        suffix = "/" + role
        return any(k.endswith(suffix) for k in self.parked)

    def declare_gone(self, role: str) -> None:
        """The launcher saw `role`'s process end (or paused it on purpose): its goings apply now, not after a grace."""
        self._gone.add(role)
        suffix = "/" + role
        for key in [k for k in self.parked if k.endswith(suffix)]:
            on_change, _ = self.parked.pop(key)
            on_change(key, False)

    def pop_frozen(self) -> float:
        """Seconds this process was frozen since the last call (a lock-step wait does not count them)."""
        frozen, self.frozen_s = self.frozen_s, 0.0
        return frozen

    def first_due(self) -> float:
        """When the first parked going is applied (parked: non-empty)."""
        return min(until for _, until in self.parked.values())

    def apply_due(self, now: float) -> bool:
        """Apply the parked goings whose grace is over; whether any was."""
        due = [key for key, (_, until) in self.parked.items() if until <= now]
        for key in due:   # gone for good
            on_change, _ = self.parked.pop(key)
            on_change(key, False)
        return bool(due)

    def changed(self, key: str, alive: bool, on_change: OnChange, now: float) -> None:
        """A liveliness sample for its watcher: told now, or (a going that may be a freeze) parked."""
        role = self.keys.role_of_token(key)
        is_alive_key = key.startswith(self._alive_prefix)
        if alive and is_alive_key:
            self._gone.discard(role)   # (back: a restart, a resume)
            self._up.add(role)
        if not alive:
            until = self._grace(role, is_alive_key, now)
            if until > now:
                held = self.parked.get(key)
                self.parked[key] = (on_change, max(until, held[1] if held else until))
                return
        if self.parked.pop(key, None) is not None and alive:
            return   # (its going was never applied: nothing to tell)
        on_change(key, alive)

    def _grace(self, role: str, is_alive_key: bool, now: float) -> float:
        """Until when a going of `role`'s token is held: this process's own freeze's grace at least; in lock-step
        the peer's grace (a freeze only costs time) unless the launcher said it is gone; a `ready` going while its
        `alive` token is up is a resynchronisation on purpose, held READY_SETTLE_S only (if `alive` goes too
        meanwhile, it was a freeze)."""
        if role in self._gone or self.peer_grace_s <= 0:
            return self._grace_until
        if not is_alive_key:
            return max(self._grace_until, now + (READY_SETTLE_S if role in self._up else self.peer_grace_s))
        self._up.discard(role)
        until = now + self.peer_grace_s
        ready = self._ready_prefix + role
        if ready in self.parked:   # (its ready went first: the same freeze)
            self.parked[ready] = (self.parked[ready][0], max(self.parked[ready][1], until))
        return max(self._grace_until, until)

    def was_frozen(self, entered: float, now: float, timeout: float) -> None:
        """A wait of `timeout` entered at `entered` overran at `now`, or SIGCONT came: this process was frozen
        (paused on purpose maybe outside a wait: the gap since the last return counts too).  BusNode._take calls it
        only then (the test is inlined there: it runs at every wake-up)."""
        overrun = now - entered - timeout
        continued = self.continued_at()
        if continued > self.continue_seen:
            self.continue_seen = continued
            overrun = max(overrun, entered - self.returned_at)
        self.frozen_s += max(overrun, 0.0)
        self._grace_until = now + self.grace_s
        self.freezes += 1
        (log.info if overrun > FROZEN_S else log.debug)(
            "%s: frozen for %.1f s: tokens that went meanwhile get %.1f s to come back",
            self.role, max(overrun, 0.0), self.grace_s)
