"""The center's certificate: chi(t), phi(t) sound for the network the run actually had, as far as it knows it.

`--bound tight`.  Fault-free (no sensor has reported a step unlike Algorithm 2's, the plant held no u, the
center read s(t) fresh every tick) the realised map is the nominal one and this is model/tight.py's bound,
exactly: the law's own segments.  From the first deviation on it is the realised map's windowed bound
(model/realised.WindowedBound) over what the center knows:

    sensors' steps     their reports (agents/reports.py): a structure holds from its step until the next one
    the center's own   where each estimate came from (a sensor's final, an open-loop chain, a late estimate)
    the plant          which u it applied (x(t) names it when it held an earlier one)

A tick is *certified* when that knowledge is complete (I25, I34; CenterCertificate says exactly what that takes):
every x(k) up to t has come (each says whether the plant held an earlier u), every report named in the cones
of the finals the center has read is here (each incarnation of a sensor numbers its reports in a stream of its
own, so having report seq of a stream means having all before it), and after the center may have lost
messages (its link lapsed) every live sensor has said how many reports it has sent.  What is lacking is asked
again; lock-step waits briefly for it, realtime goes on.  A tick still incomplete is *uncertified*,
chi = phi = inf, so only Algorithm 1's timeout can switch there, with an event saying what it lacks -- the
nominal shortcut included: a fault whose report or x(t) has not come is a fault all the same.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable

import numpy as np

from tasknet.agents.reports import STREAM
from tasknet.bus import codec
from tasknet.bus.keys import Keys
from tasknet.model.realised import (
    CHAIN,
    NOMINAL,
    CenterTick,
    ErrorModel,
    Realised,
    Step,
    WindowedBound,
    seeded_of,
    step_of,
)
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario

REPORT_WAIT_S = 1.0    # lock-step: how long a tick waits for an input its bound rests on (once per input)
ASK_AGAIN_S = 0.5      # realtime: an input still lacking is asked again at most this often (the center goes on)
X_ASKS_MAX = 64        # missing x(t) asked for at once at most (a long outage is asked over several ticks)


class Reported(Realised):
    """A Realised whose sensor steps come from reports: each sensor's structure holds from a report's step on."""

    def __init__(self, n_sensors: int, rounds: int) -> None:
        super().__init__({}, [])
        self.rounds = max(rounds, 1)
        self._steps: list[list[int]] = [[] for _ in range(n_sensors)]    # report steps, sorted
        self._what: list[list[Step]] = [[] for _ in range(n_sensors)]
        self._seeds: list[dict[int, Step]] = [{} for _ in range(n_sensors)]
        self._devs: dict[int, tuple[tuple[int, Step], ...]] = {}
        self.deviating = False

    def report(self, i: int, step: int, st: Step, seed: Step | None) -> None:
        """Sensor i (0-based) from `step` on did `st` (a seed: only at `step`, then its next report)."""
        if seed is not None:
            self._seeds[i][step] = seed
        else:
            k = bisect.bisect_right(self._steps[i], step)
            if k and self._steps[i][k - 1] == step:
                self._what[i][k - 1] = st
            else:
                self._steps[i].insert(k, step)
                self._what[i].insert(k, st)
        self._devs = {t: v for t, v in self._devs.items() if t < step}
        self.deviating = True

    def step(self, k: int, i: int) -> Step:
        seed = self._seeds[i].get(k)
        if seed is not None:
            return seed
        steps = self._steps[i]
        if not steps or steps[0] > k:
            return NOMINAL
        return self._what[i][bisect.bisect_right(steps, k) - 1]

    def deviations_at(self, k: int) -> tuple[tuple[int, Step], ...]:
        got = self._devs.get(k)
        if got is None:
            got = tuple((i, st) for i in range(len(self._steps))
                        if (self._steps[i] or self._seeds[i]) and not (st := self.step(k, i)).nominal)
            self._devs[k] = got
        return got

    def latest(self, i: int) -> Step:
        return self._what[i][-1] if self._what[i] else NOMINAL

    @property
    def faulted(self) -> bool:
        return self.deviating or super().faulted


class Contiguous:
    """Numbers that may come out of order, and the newest below which every one has come (the reports of one
    stream, the ticks of x(t))."""

    def __init__(self, first: int = 1) -> None:
        self.through = first - 1
        self._early: set[int] = set()
        self.newest = first - 1

    def add(self, k: int) -> bool:
        """Whether k is new."""
        if k <= self.through or k in self._early:
            return False
        self._early.add(k)
        self.newest = max(self.newest, k)
        while self.through + 1 in self._early:
            self.through += 1
            self._early.discard(self.through)
        return True

    def missing(self, upto: int, at_most: int) -> list[int]:
        """The first (at most at_most) numbers up to `upto` that have not come."""
        out: list[int] = []
        k = self.through + 1
        while k <= upto and len(out) < at_most:
            if k not in self._early:
                out.append(k)
            k += 1
        return out


class CenterCertificate:
    """What the center knows of the realised network, and chi, phi sound for it (`--bound tight`).

    Tick t is certified only when the center has every input of the realised map up to t (I25, I34):
      x(k) for every k <= t, each saying whether the plant held an earlier u at k - 1 (asked of the plant's
        store of every x it published when one did not come, bus/recovery.Recent.pin);
      every report the estimate rests on (named in the cones of the finals it read, and every report before it
        in its stream);
      after the center may have lost messages (an x(t) that came with ticks before it missing, or the center
        found itself frozen), every live sensor's newest report number (`net/<i>/head`) and every report up to it:
        the cones name only the last CONE_TICKS steps, and a report lost then may describe a fault that persists.
    Otherwise chi = phi = inf (only Algorithm 1's timeout can switch), the nominal shortcut included."""

    def __init__(self, sc: Scenario, table: ReferenceTable, keys: Keys, keep=None) -> None:
        """keep(row): where each report received is recorded (the audit fills a killed sensor's lost rows from
        them, deploy/results/certify.py)."""
        self.sc, self.keys = sc, keys
        self.keep = keep
        self.realised = Reported(sc.n_sensors, sc.L)
        self.model = ErrorModel(sc, table)
        self.online = WindowedBound(self.model, self.realised)
        self.have: dict[tuple[int, int], Contiguous] = {}    # (sensor 1-based, stream) -> its reports that came
        self.required: dict[tuple[int, int], int] = {}      # -> the newest report an estimate used rests on
        self.cones: dict[tuple[int, int], list[int]] = {}   # (tick, sensor 0-based) -> the cone its final carried
        self.x_seen = Contiguous(first=0)          # the ticks whose x(t) came
        self.held: set[int] = set()                # ticks at which the plant applied an earlier u
        self._held: dict[int, int] = {}            # ... not yet entered: tick -> the tick of the u it applied
        self.heads_wanted: set[int] = set()        # sensors (1-based) whose newest report number is asked for
        self.live: Callable[[], set[int]] = lambda: set(range(sc.n_sensors))   # (0-based; the center sets it)
        self.losses = 0                            # how often the center may have lost messages
        self.lost_from: int | None = None          # ... from this tick on, until every head asked for has come
        self.blind: tuple[int, int] | None = None   # (a sensor restarted since, lost_from): its reports are lost
        self.blind_since: int | None = None        # ... noticed at this tick: no certificate from there on
        self.gave_up: set[tuple] = set()
        self.sources_faulted = False               # the center read another sensor than s(t), or none, once
        self.uncertified_since: int | None = None
        self.changes = 0                           # grows with every report (the realised graph may have changed)
        self._asked_at: dict[str, float] = {}

    # ---------------------------------------------------------------- what comes

    def on_report(self, msg: codec.Message) -> None:
        b = msg.body
        stream, seq = (msg.i, msg.t // STREAM), msg.t % STREAM
        if not self.have.setdefault(stream, Contiguous()).add(seq):
            return
        rounds = self.realised.rounds
        self.realised.report(msg.i - 1, b["s"], step_of(b, rounds), seeded_of(b))
        if self.keep is not None:
            self.keep({k: v for k, v in b.items() if k not in ("v", "k")})
        self.online.invalidate(b["s"])
        self.changes += 1

    def on_final(self, msg: codec.Message) -> None:
        """A final estimate carrying a cone (or a report count): kept until the center reads that final."""
        cone = list(msg.body.get("c") or ())
        q = msg.body.get("q", 0)
        if q:
            cone += (msg.i, q, msg.t)
        if cone:
            self.cones[(msg.t, msg.i - 1)] = cone

    def on_x(self, msg: codec.Message, tick: int) -> None:
        """x(t) came (tick: the one the center is at); one that jumps past ticks never seen says the center's link
        lost messages meanwhile (x(t) comes every tick, on the link the reports come on)."""
        jumped, first_unseen = msg.t > self.x_seen.newest + 1, self.x_seen.newest + 1
        if not self.x_seen.add(msg.t):
            return
        h = msg.body.get("h")
        if h is not None:
            self.held.add(msg.t - 1)
            self._held[msg.t - 1] = h
        if jumped:
            self.may_have_lost(min(tick, first_unseen))

    def on_head(self, msg: codec.Message) -> None:
        """Sensor i's newest report number: every report of its stream up to it is required.  A process that began
        after the loss is a restarted one: what the one before it reported meanwhile is lost for good."""
        if msg.i not in self.heads_wanted:
            return
        q = msg.body["q"]
        if q:
            self._require(msg.i, q)
        if self.lost_from is not None and msg.body["b"] > self.lost_from and self.blind is None:
            self.blind = (msg.i, self.lost_from)
        self.heads_wanted.discard(msg.i)
        if not self.heads_wanted:
            self.lost_from = None

    def may_have_lost(self, tick: int) -> None:
        """What was sent to the center from `tick` on may have been lost (its link lapsed: a freeze, an outage):
        every live sensor is asked for its newest report number (one gone meanwhile is asked until it answers)."""
        self.losses += 1
        self.lost_from = tick if self.lost_from is None else min(self.lost_from, tick)
        self.heads_wanted |= {i + 1 for i in self.live()}
        self.gave_up = {g for g in self.gave_up if g[0] != "head"}

    # ---------------------------------------------------------------- a tick

    def read(self, t: int, source: tuple[int, int]) -> None:
        """The center's estimate of tick t rests on (sensor 0-based or CHAIN, tick): its cone is required."""
        for (k, j) in [key for key in self.cones if key[0] < t - 64]:
            del self.cones[(k, j)]
        j, tp = source
        if j != CHAIN:
            cone = self.cones.get((tp, j))
            if cone:
                for k in range(0, len(cone), 3):
                    self._require(cone[k], cone[k + 1])

    def _require(self, i: int, q: int) -> None:
        stream, seq = (i, q // STREAM), q % STREAM
        if seq > self.required.get(stream, 0):
            self.required[stream] = seq

    def missing(self) -> list[tuple[int, int, int]]:
        """(sensor 1-based, stream, seq) of the reports the estimates used rest on that have not come."""
        return [(i, stream, seq) for (i, stream), seq in self.required.items() if self._have(i, stream) < seq]

    def _have(self, i: int, stream: int) -> int:
        got = self.have.get((i, stream))
        return got.through if got is not None else 0

    def lacking(self, t: int) -> list[tuple]:
        """Every input of tick t's bound the center does not have: ("dev", sensor, stream, seq), ("x", tick),
        ("head", sensor); empty: the tick can be certified."""
        out: list[tuple] = [("dev", *m) for m in self.missing()]
        out += [("x", k) for k in self.x_seen.missing(t, X_ASKS_MAX)]
        out += [("head", i) for i in sorted(self.heads_wanted)]
        return out

    def wanted(self, t: int) -> list[tuple]:
        """What tick t lacks and is still worth waiting for (not given up on)."""
        return [m for m in self.lacking(t) if m not in self.gave_up]

    def give_up(self, t: int) -> None:
        self.gave_up |= set(self.lacking(t))

    def asks(self, t: int) -> list[str]:
        """The keys to ask again for what tick t lacks: each missing report and the ones before it in its stream,
        each missing x(k), each sensor's head."""
        keys = self.keys
        out: list[str] = []
        for what in self.lacking(t):
            if what[0] == "dev":
                _, i, stream, want = what
                out += [keys.dev(i, stream * STREAM + s) for s in range(self._have(i, stream) + 1, want + 1)]
            elif what[0] == "x":
                out.append(keys.x(what[1]))
            else:
                out.append(keys.head(what[1]))
        return out

    def asks_due(self, t: int, now: float) -> list[str]:
        """asks(t) not asked within ASK_AGAIN_S (realtime: the center asks and goes on; the replies come later)."""
        due = [k for k in self.asks(t) if now - self._asked_at.get(k, -1e9) >= ASK_AGAIN_S]
        for k in due:
            self._asked_at[k] = now
        if len(self._asked_at) > 4 * X_ASKS_MAX + 1000:
            self._asked_at = {k: v for k, v in self._asked_at.items() if now - v < ASK_AGAIN_S}
        return due

    def check_blind(self, t: int) -> bool:
        """A sensor whose process began after a loss cannot say what the one before it reported: no certificate from
        t to the end (the lost reports may describe steps whose errors persist).  Whether that began now."""
        if self.blind is None or self.blind_since is not None:
            return False
        self.blind_since = t
        return True

    def faulted(self) -> bool:
        """Something the nominal map does not have has happened: a sensor's report, a held u, another source."""
        return self.realised.deviating or bool(self.held) or self.sources_faulted

    def bound(self, t: int, eta: int, t_eta: int, source: tuple[int, int]) -> tuple[float, float]:
        """(chi(t), phi(t)) sound for what the center knows; (inf, inf) where that is incomplete (checked first:
        a fault whose report has not come is still a fault); (nan, nan) where nothing is known to differ from
        the nominal map: the law's own bound is the sound one."""
        center = self.realised.center
        zero = np.zeros(self.sc.p)
        while len(center) <= t:
            center.append(CenterTick(eta, t_eta, source, zero, zero))
        if center[t].source != source or center[t].eta != eta or center[t].t_eta != t_eta:
            center[t] = CenterTick(eta, t_eta, source, zero, zero)
            self.online.invalidate(t - 1)   # (M(t-1) maps into the estimate the center uses at t)
        for k in [k for k in self._held if k < t]:   # x(k+1) said which u was applied at k
            h = self._held.pop(k)
            center[k].u_applied = np.zeros(self.sc.p) if h < 0 else center[h].u
            self.online.invalidate(k)
        if self.blind_since is not None or self.lacking(t):
            return float("inf"), float("inf")
        if not self.faulted():
            return float("nan"), float("nan")
        return self.online.bound(t)

    def sent_u(self, t: int, u: np.ndarray) -> None:
        """u(t) as the center sent it (applied too, unless x(t+1) says otherwise)."""
        c = self.realised.center[t]
        c.u = c.u_applied = u
        self.online.invalidate(t)

    # ---------------------------------------------------------------- the realised graph

    def realised_adjacency(self) -> np.ndarray:
        """The graph as the latest reports have it: an edge where both ends summed each other in every round."""
        adj = self.sc.adjacency.astype(bool).copy()
        for i in range(self.sc.n_sensors):
            st = self.realised.latest(i)
            if st.summed:
                kept = set.intersection(*(set(p) for p in st.summed)) if st.summed else set()
                for j in np.flatnonzero(self.sc.adjacency[i]):
                    if int(j) not in kept:
                        adj[i, j] = adj[j, i] = False
        return adj
