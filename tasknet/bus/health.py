"""A node's health report on `health/<role>`, about twice a second: its tick, its counters and what the role
adds (its phase, degree, stage, ...), for `tasknet status` and the launcher's graph colours."""

from __future__ import annotations

import time
from enum import StrEnum

import numpy as np

from tasknet.bus import codec
from tasknet.bus.clock import stagger
from tasknet.bus.counters import Counters
from tasknet.bus.hold import Hold
from tasknet.bus.impair import Impairment
from tasknet.bus.keys import Keys
from tasknet.bus.links import InboundLinks
from tasknet.bus.session import BusNode

HEALTH_PERIOD_S = 0.5
HEALTH_S_PER_SENSOR = 0.005   # past 100 sensors each report costs the machine N x: 1.5 s at N = 300


def health_period(n_sensors: int) -> float:
    """Seconds between two health reports of a node: 0.5 s up to 100 sensors, then 5 ms per sensor."""
    return max(HEALTH_PERIOD_S, HEALTH_S_PER_SENSOR * n_sensors)


class Phase(StrEnum):
    """A node's phase, as its health report says it (`stats.phase`; the launcher reads PAUSED and HELD)."""
    RUNNING = "running"
    PAUSED = "paused"          # a sensor idling through a scripted pause (I32)
    REJOINING = "rejoining"    # a sensor seeding its estimate after a restart, a resume or a fall-back
    HELD = "held"              # the plant at a hold, publishing nothing of its tick until go (bus/hold.py)


class Health:
    def __init__(self, node: BusNode, keys: Keys, role: str, n_sensors: int, counters: Counters,
                 impairment: Impairment, links: InboundLinks, hold: Hold | None = None) -> None:
        self.node, self.key, self.role = node, keys.health(role), role
        self.hold = hold or Hold()   # (its tick in every report: the launcher tells again whoever missed it)
        self.counters, self.impairment, self.links = counters, impairment, links
        self.period = health_period(n_sensors)
        self.details: dict[str, int | float | str] = {}   # what the role adds (phase, degree, eta, ...)
        self.estimate: tuple[int, np.ndarray] | None = None   # a sensor's newest (t, xhat_i(t))
        self._at = 0.0

    def show(self, phase: Phase | None = None, **details: int | float | str) -> None:
        """What the next reports say of the role beside its counters: its phase, its degree, its stage, ..."""
        if phase is not None:
            self.details["phase"] = phase.value
        self.details.update(details)

    def due_in(self) -> float:
        """Seconds until the next report is due."""
        return self._at + self.period - time.monotonic()

    def beat(self, tick: int) -> None:
        """Report if one is due (called at every wake-up)."""
        now = time.monotonic()
        if now - self._at < self.period:
            return
        self._at = now
        self._report(tick)

    def now(self, tick: int) -> None:
        """Report at once (a change the launcher waits for: a hold reached or ended)."""
        self._at = time.monotonic()
        self._report(tick)

    def soon(self) -> None:
        """Report soon (the launcher may have missed the last one), each process at its own phase."""
        self._at = time.monotonic() - self.period * (1 - 0.5 * stagger(self.role))

    def _report(self, tick: int) -> None:
        # (apart from beat: compiled, a function with a generator in it allocates its closure at every
        # call, and beat is called at every wake-up)
        c, impairment, links = self.counters, self.impairment, self.links
        zid, peers = self.node.links()
        stats = {"zid": zid, "peers": ",".join(peers),
                 "late": c.late, "missed": c.missed, "dropped_invalid": c.dropped_invalid, "sent": c.sent,
                 "received": c.received, "left_out_dead": c.left_out_dead, "failovers": c.failovers,
                 "open_loop": c.open_loop, "reseeded": c.reseeded, "rejoins": c.rejoins, "skipped": c.skipped,
                 "missing_inputs": c.missing_inputs, "lost": c.lost, "recovered": self.node.recovered,
                 "held_inputs": c.held_inputs, "impaired_lost": c.impaired_lost + impairment.dropped,
                 "delay_ms": impairment.ms, "jitter_ms": impairment.jitter_ms,
                 "loss": impairment.loss, "cut_from": ",".join(s for s in links.faults if links.is_cut(s)),
                 "link_lost": links.lost, "link_delayed": links.delayed,
                 "link_cut_dropped": links.cut_dropped,
                 "hold_at": -1 if self.hold.at is None else self.hold.at, **self.details}
        if self.estimate is not None:   # the launcher colours the graph by each sensor's own error
            stats["xhat_t"], stats["xhat"] = self.estimate[0], ",".join(f"{v:.9g}" for v in self.estimate[1])
        self.node.put(self.key, codec.health_msg(self.role, tick, stats))
