"""What sensor i tells the center about its steps, so the center can certify its bound (center/certificate.py).

A step's realised structure is what the sensor actually did: the neighbours whose iterate it summed in each
round, whether it used y_i(t), the tick it stepped on (model/realised.Step).  Fault-free every step is Algorithm
2 on the whole graph and nothing is sent.  A step that is not as the one before is *reported*, once, on
`net/<i>/dev/<q>` (its q-th report): the structure holds from that step on until the next report.  A rejoin
reports its seed, and the step after it is always reported.

The center must know when it has every report behind an estimate.  So each iterate carries its *cone*: for
every sensor whose reported step lies in the iterate's past (it was summed, directly or through others), the
number of that sensor's newest such report and its step.  Summing an iterate merges its cone into the sum's; a
step that changes puts the sensor's own next report in.  The final estimate the center reads then names every
report it rests on; the center waits for the ones it lacks (or leaves the tick uncertified, I25).  Entries
older than CONE_TICKS steps are dropped: by then their reports have reached the center (on its own link, sent
before the iterates that carry them).  Fault-free the cones are empty and the messages keep their fixed layout.
"""

from __future__ import annotations

import os
import random
import time

from tasknet.bus import codec
from tasknet.bus.runtime import RoleRuntime

CONE_TICKS = 64
# A report's number q = stream * STREAM + seq.  Each incarnation of a sensor numbers a stream of its own, drawn
# at random, from seq 1: a restarted sensor cannot know how many reports the one it replaces sent, and the
# center takes contiguity per (sensor, stream).  (A key's number has at most 9 digits: streams up to 99 999.)
STREAM = 10_000
UNKNOWN = object()   # the structure before a step that must be reported whatever it is (after a rejoin)


class StepReports:
    def __init__(self, rt: RoleRuntime, sensor_id: int, nbrs: list[int], rounds: int) -> None:
        self.rt, self.i, self.nbrs, self.rounds = rt, sensor_id, nbrs, max(rounds, 1)
        self.stream = random.Random(time.time_ns() ^ (os.getpid() << 20) ^ sensor_id).randrange(1, 100_000)
        self.sent = 0                                # reports of this stream so far (seq of the newest)
        # (sensor, stream) -> (seq, step) of the newest report of that stream in this past
        self.cone: dict[tuple[int, int], tuple[int, int]] = {}
        self._prev: object = (None, True, None)      # (P per round or None, m, tick) of the step before
        self._cur: list = [None, True, None]
        self._step = -1
        self._changed = False

    # ---------------------------------------------------------------- a step

    def begin(self, t: int, y_used: bool, tick: list[int] | None) -> None:
        """Step t starts: y_i(t) used or not, stepped on `tick` ([eta, t_eta]) if not the center's fresh one."""
        if self.cone and t % 16 == 0:
            self.cone = {key: e for key, e in self.cone.items() if e[1] >= t - CONE_TICKS}
        self._step, self._changed = t, False
        self._cur = [None, y_used, tick]
        prev = self._prev
        if prev is UNKNOWN or prev[1] != y_used or prev[2] != tick:
            self._mark()

    def summed(self, l: int, present: list[int], cones: list[list[int] | None]) -> None:
        """Round l (0-based) summed the iterates of `present`, which carried these cones."""
        for c in cones:
            if c:
                self.merge(c)
        full = len(present) == len(self.nbrs)
        if not full:
            if self._cur[0] is None:
                self._cur[0] = [list(self.nbrs) for _ in range(self.rounds)]
            self._cur[0][l] = list(present)
        prev = self._prev
        if prev is UNKNOWN or (prev[0] is None) != full or (prev[0] is not None and prev[0][l] != present):
            self._mark()

    def end(self) -> None:
        """The step is over (before its final estimate goes out): report it if it was not as the one before."""
        if self._changed:
            summed, y_used, tick = self._cur
            self._send(lambda q: codec.dev_msg(self.i, q, self._step, summed, y_used, tick))
            self._prev = (None if summed is None else [list(p) for p in summed], y_used, tick)

    @property
    def newest(self) -> int:
        """The number q of the newest report sent (0: none yet), as the final estimates carry it."""
        return self.stream * STREAM + self.sent if self.sent else 0

    def _next(self) -> int:
        if self.sent + 1 >= STREAM:   # (10 000 reports: go on in a fresh stream)
            self.stream, self.sent = self.stream % 99_999 + 1, 0
        return self.stream * STREAM + self.sent + 1

    def _mark(self) -> None:
        if not self._changed:
            self._changed = True
            q = self._next()
            self.cone[(self.i, q // STREAM)] = (q % STREAM, self._step)

    def _send(self, payload_of) -> None:
        q = self._next()
        self.sent += 1
        self.rt.put_now(self.rt.keys.dev(self.i, q), payload_of(q))
        self.rt.counters.reports += 1

    # ---------------------------------------------------------------- rejoins and skips

    def seeded(self, tau: int, seed: list[int] | str, cones: list[list[int] | None]) -> None:
        """xhat(tau) was seeded (step tau - 1): the mean of these neighbours' round-0 iterates, or "initial"."""
        self.cone = {key: e for key, e in self.cone.items() if key[0] == self.i}   # (its own reports stay named)
        for c in cones:
            if c:
                self.merge(c)
        q = self._next()
        self.cone[(self.i, q // STREAM)] = (q % STREAM, tau - 1)
        self._send(lambda q: codec.dev_msg(self.i, q, tau - 1, None, True, None, seed=seed))
        self._prev = UNKNOWN

    def predicted(self, first: int, to: int, tick: list[int]) -> None:
        """Steps first..to-1 were predicted without y and without neighbours, on `tick` (a skip, or seeding
        from its own estimate)."""
        q = self._next()
        self.cone[(self.i, q // STREAM)] = (q % STREAM, to - 1)   # (its estimate rests on its own past: it stays)
        self._send(lambda q: codec.dev_msg(self.i, q, first, [[] for _ in range(self.rounds)], False, tick))
        self._prev = UNKNOWN

    # ---------------------------------------------------------------- cones

    def merge(self, cone: list[int]) -> None:
        mine = self.cone
        for k in range(0, len(cone), 3):
            key, seq = (cone[k], cone[k + 1] // STREAM), cone[k + 1] % STREAM
            have = mine.get(key)
            if have is None or seq > have[0]:
                mine[key] = (seq, cone[k + 2])

    def wire(self) -> list[int] | None:
        """The cone as it travels: [sensor, q, step, ...], None when empty."""
        if not self.cone:
            return None
        out: list[int] = []
        for (j, stream), (seq, step) in self.cone.items():
            out += (j, stream * STREAM + seq, step)
        return out
