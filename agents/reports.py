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

from tasknet.bus import codec
from tasknet.bus.runtime import RoleRuntime

CONE_TICKS = 64
UNKNOWN = object()   # the structure before a step that must be reported whatever it is (after a rejoin)


class StepReports:
    def __init__(self, rt: RoleRuntime, sensor_id: int, nbrs: list[int], rounds: int) -> None:
        self.rt, self.i, self.nbrs, self.rounds = rt, sensor_id, nbrs, max(rounds, 1)
        self.sent = 0                                # reports so far (q of the newest)
        self.cone: dict[int, tuple[int, int]] = {}   # sensor -> (q, step) of its newest report in this past
        self._prev: object = (None, True, None)      # (P per round or None, m, tick) of the step before
        self._cur: list = [None, True, None]
        self._step = -1
        self._changed = False

    # ---------------------------------------------------------------- a step

    def begin(self, t: int, y_used: bool, tick: list[int] | None) -> None:
        """Step t starts: y_i(t) used or not, stepped on `tick` ([eta, t_eta]) if not the center's fresh one."""
        if self.cone and t % 16 == 0:
            self.cone = {j: e for j, e in self.cone.items() if e[1] >= t - CONE_TICKS}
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
            self._send(codec.dev_msg(self.i, self.sent + 1, self._step, summed, y_used, tick))
            self._prev = (None if summed is None else [list(p) for p in summed], y_used, tick)

    def _mark(self) -> None:
        if not self._changed:
            self._changed = True
            self.cone[self.i] = (self.sent + 1, self._step)

    def _send(self, payload: bytes) -> None:
        self.sent += 1
        self.rt.node.put(self.rt.keys.dev(self.i, self.sent), payload)
        self.rt.counters.reports += 1

    # ---------------------------------------------------------------- rejoins and skips

    def seeded(self, tau: int, seed: list[int] | str, cones: list[list[int] | None]) -> None:
        """xhat(tau) was seeded (step tau - 1): the mean of these neighbours' round-0 iterates, or "initial"."""
        self.cone = {}
        for c in cones:
            if c:
                self.merge(c)
        self.cone[self.i] = (self.sent + 1, tau - 1)
        self._send(codec.dev_msg(self.i, self.sent + 1, tau - 1, None, True, None, seed=seed))
        self._prev = UNKNOWN

    def predicted(self, first: int, to: int, tick: list[int]) -> None:
        """Steps first..to-1 were predicted without y and without neighbours, on `tick` (a skip, or seeding
        from its own estimate)."""
        self.cone[self.i] = (self.sent + 1, to - 1)   # (its estimate rests on its own past: the cone stays)
        self._send(codec.dev_msg(self.i, self.sent + 1, first, [[] for _ in range(self.rounds)], False, tick))
        self._prev = UNKNOWN

    # ---------------------------------------------------------------- cones

    def merge(self, cone: list[int]) -> None:
        mine = self.cone
        for k in range(0, len(cone), 3):
            j, q = cone[k], cone[k + 1]
            have = mine.get(j)
            if have is None or q > have[0]:
                mine[j] = (q, cone[k + 2])

    def wire(self) -> list[int] | None:
        """The cone as it travels: [sensor, q, step, ...], None when empty."""
        if not self.cone:
            return None
        out: list[int] = []
        for j, (q, step) in self.cone.items():
            out += (j, q, step)
        return out
