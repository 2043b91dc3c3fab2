"""The launcher's side of a lock-step hold (bus/hold.py): every node told to hold at tick T, or to go on, and
where the run is (the plant's health report says HELD at its tick).

    hold T   refused in realtime, past the run, or at a tick the plant has published already; else every node
             is told (a hold while held moves it on: the plant goes on and holds again at T)
    go       every node told to go on
A node that missed it (not subscribed yet, or its message lost) is told again until its health report has it.
"""

from __future__ import annotations

import time
from typing import Any

from tasknet.bus import codec
from tasknet.bus.health import Phase
from tasknet.model.faults import FaultError

HOLD, GO = "hold", "go"
RETELL_S = 0.5   # how often a node whose report lacks the hold (or the go) is told again
JOIN_WAIT_S = 10.0   # going on, a sensor restarted at the hold is waited for this long to wait there (told its backs)


class RunHold:
    def __init__(self, cluster: Any, recorder: Any) -> None:
        self.cluster, self.rec = cluster, recorder
        self.at: int | None = cluster.opts.hold_at   # the tick asked for (None: no hold)
        self.joining: set[str] = set()   # sensors restarted at this hold: they rejoin once it goes on
        self.backs: dict[str, list[bytes]] = {}   # a joining one -> the `back`s it is told until the hold goes on
        self._told = 0.0

    def request(self, action: str, tick: object) -> str:
        return self.hold(tick) if action == HOLD else self.go()

    def hold(self, tick: object) -> str:
        if self.cluster.opts.period_s is not None:
            raise FaultError("hold: lock-step only (in realtime the wall clock paces the run)")
        last = self.cluster.sc.horizon - 1
        if isinstance(tick, bool) or not isinstance(tick, int) or not 0 <= tick <= last:
            raise FaultError(f"hold: tick must be a tick of the run (0..{last}), got {tick!r}")
        held = self.held_at()
        if held is not None and tick <= held:
            raise FaultError(f"hold: the run is held at tick {held}; a hold moves it on to a later tick, got {tick}")
        if held is None and tick <= self.rec.plant_tick:
            raise FaultError(f"hold: tick {tick} has passed (the plant has published tick {self.rec.plant_tick})")
        self._release(held)
        self._tell(codec.ctl_msg(HOLD, tick=tick))
        self.at = self.cluster.opts.hold_at = tick   # (a sensor restarted meanwhile is told it as it starts)
        moved = f" (going on from tick {held})" if held is not None else ""
        return f"holding the run at tick {tick}{moved}: the plant publishes nothing of it until go"

    def go(self) -> str:
        if self.at is None:
            raise FaultError("go: the run is not held (hold TICK first)")
        held = self.held_at()
        self._release(held)
        self._tell(codec.ctl_msg(GO))
        self.at = self.cluster.opts.hold_at = None
        return f"going on from tick {held}" if held is not None else "the hold is off (it had not been reached)"

    def tell_back(self, receiver: str, payload: bytes) -> None:
        """A `back` for a sensor restarted at this hold: sent now and again until the hold goes on, and once more
        when it waits at the hold (a process just started may not hear it yet)."""
        self.backs.setdefault(receiver, []).append(payload)
        self._tell(payload, [c for c in self.cluster.children if c.name == receiver])

    def _release(self, held: int | None) -> None:
        """Before the run goes on from `held`: each sensor restarted there waits at the hold (JOIN_WAIT_S at most)
        and has been told, since, every `back` meant for it; then none is joining."""
        if held is not None and self.backs:
            deadline = time.monotonic() + JOIN_WAIT_S
            while time.monotonic() < deadline and any(
                    c.alive() and self.rec.stats_of(c.name).get("at_hold") != held
                    for c in self.cluster.children if c.name in self.backs):
                self.rec.pump(0.05)
            self._tell_backs()
        self.joining.clear()
        self.backs.clear()

    def held_at(self) -> int | None:
        """The tick the plant holds at now, as its last health report says (None: not held)."""
        stats = self.rec.stats_of("plant")
        return int(stats["held_at"]) if stats.get("phase") == Phase.HELD and "held_at" in stats else None

    def quiet(self, held: int, out: set[str]) -> list[str]:
        """The running nodes not yet waiting at the hold at `held` (their health reports say so), but those in `out`
        (paused) and those restarted at it."""
        return [c.name for c in self.cluster.children if c.alive() and c.name not in out | self.joining
                and self.rec.stats_of(c.name).get("at_hold") != held]

    def status(self) -> dict:
        return {"hold": {"at": self.at, "held_at": self.held_at(), "plant_tick": self.rec.plant_tick}}

    def retell(self) -> None:
        """Tell again each running node whose last health report does not have the hold (or the go) yet."""
        now = time.monotonic()
        if now - self._told < RETELL_S:
            return
        want = -1 if self.at is None else self.at
        behind = [c for c in self.cluster.children
                  if c.alive() and self.rec.stats_of(c.name).get("hold_at", -1) != want]
        if behind:
            self._tell(codec.ctl_msg(GO) if self.at is None else codec.ctl_msg(HOLD, tick=self.at), behind)
        self._tell_backs()

    def _tell_backs(self) -> None:
        for receiver, payloads in self.backs.items():
            for payload in payloads:
                self._tell(payload, [c for c in self.cluster.children if c.name == receiver])

    def _tell(self, payload: bytes, children: list | None = None) -> None:
        ctl = self.cluster.keys.ctl
        self._told = time.monotonic()
        for child in self.cluster.children if children is None else children:
            if child.alive():
                self.rec.node.put(ctl(child.name), payload)
