"""The center's certificate: chi(t), phi(t) sound for the network the run actually had, as far as it knows it.

`--bound tight`.  Fault-free (no sensor has reported a step unlike Algorithm 2's, the plant held no u, the
center read s(t) fresh every tick) the realised map is the nominal one and this is model/tight.py's bound,
exactly: the law's own segments.  From the first deviation on it is the realised map's windowed bound
(model/realised.WindowedBound) over what the center knows:

    sensors' steps     their reports (agents/reports.py): a structure holds from its step until the next one
    the center's own   where each estimate came from (a sensor's final, an open-loop chain, a late estimate)
    the plant          which u it applied (x(t) names it when it held an earlier one)

A tick is *certified* when that knowledge is complete for the estimate used: every report named in the cones
of the finals the center has read is here (each incarnation of a sensor numbers its reports in a stream of its
own, so having report seq of a stream means having all before it), and the plant's x(t) is here.  In
lock-step the center waits briefly for a report that is missing (asking its sender again); a tick still
incomplete is left *uncertified*, chi = phi = inf, so only Algorithm 1's timeout can switch there (I25), with
an event saying which report it lacks.
"""

from __future__ import annotations

import bisect

import numpy as np

from tasknet.agents.reports import STREAM
from tasknet.bus import codec
from tasknet.model.realised import CHAIN, NOMINAL, CenterTick, ErrorModel, Realised, Step, WindowedBound
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario

REPORT_WAIT_S = 1.0    # lock-step: how long a tick waits for a report its estimate rests on (once per report)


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


class CenterCertificate:
    """What the center knows of the realised network, and chi, phi sound for it (`--bound tight`)."""

    def __init__(self, sc: Scenario, table: ReferenceTable, keep=None) -> None:
        """keep(row): where each report received is recorded (the audit fills a killed sensor's lost rows from
        them, deploy/certify.py)."""
        self.sc = sc
        self.keep = keep
        self.realised = Reported(sc.n_sensors, sc.L)
        self.model = ErrorModel(sc, table)
        self.online = WindowedBound(self.model, self.realised)
        # (sensor 1-based, stream) -> every report of that stream up to this seq is here
        self.have: dict[tuple[int, int], int] = {}
        self._early: dict[tuple[int, int], set[int]] = {}   # reports that came before an earlier one of the stream
        self.required: dict[tuple[int, int], int] = {}      # -> the newest report an estimate used rests on
        self.cones: dict[tuple[int, int], list[int]] = {}   # (tick, sensor 0-based) -> the cone its final carried
        self.held: set[int] = set()                # ticks at which the plant applied an earlier u
        self._held: dict[int, int] = {}            # ... not yet entered: tick -> the tick of the u it applied
        self.gave_up: set[tuple[int, int]] = set()
        self.sources_faulted = False               # the center read another sensor than s(t), or none, once
        self.uncertified_since: int | None = None
        self.changes = 0                           # grows with every report (the realised graph may have changed)

    # ---------------------------------------------------------------- what comes

    def on_report(self, msg: codec.Message) -> None:
        b = msg.body
        stream, seq = (msg.i, msg.t // STREAM), msg.t % STREAM
        have = self.have.get(stream, 0)
        if seq <= have or seq in self._early.get(stream, ()):
            return
        rounds = self.realised.rounds
        summed = tuple(tuple(j - 1 for j in p) for p in b["P"]) if b.get("P") is not None else ()
        tick = tuple(b["tk"]) if b.get("tk") is not None else None
        seed = b.get("seed")
        st = Step(summed=summed if len(summed) == rounds else (), y=b["m"], tick=tick)
        seed_step = None if seed is None else Step(seed="initial" if seed == "initial" else
                                                   tuple(j - 1 for j in seed))
        self.realised.report(msg.i - 1, b["s"], st, seed_step)
        if self.keep is not None:
            self.keep({k: v for k, v in b.items() if k not in ("v", "k")})
        self.online.invalidate(b["s"])
        early = self._early.setdefault(stream, set())
        early.add(seq)
        while have + 1 in early:
            have += 1
            early.discard(have)
        self.have[stream] = have
        self.changes += 1

    def on_final(self, msg: codec.Message) -> None:
        """A final estimate carrying a cone (or a report count): kept until the center reads that final."""
        cone = list(msg.body.get("c") or ())
        q = msg.body.get("q", 0)
        if q:
            cone += (msg.i, q, msg.t)
        if cone:
            self.cones[(msg.t, msg.i - 1)] = cone

    def on_x(self, msg: codec.Message) -> None:
        h = msg.body.get("h")
        if h is not None:
            self.held.add(msg.t - 1)
            self._held[msg.t - 1] = h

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
                    stream, seq = (cone[k], cone[k + 1] // STREAM), cone[k + 1] % STREAM
                    if seq > self.required.get(stream, 0):
                        self.required[stream] = seq

    def missing(self) -> list[tuple[int, int, int]]:
        """(sensor 1-based, stream, seq) of the reports the estimates used rest on that have not come."""
        return [(i, stream, seq) for (i, stream), seq in self.required.items() if self.have.get((i, stream), 0) < seq]

    def asks(self) -> list[tuple[int, int]]:
        """(sensor, q) of every report still wanted: each missing one and the ones before it in its stream."""
        return [(i, stream * STREAM + s) for i, stream, want in self.wanted()
                for s in range(self.have.get((i, stream), 0) + 1, want + 1)]

    def wanted(self) -> list[tuple[int, int, int]]:
        """The missing reports still worth waiting for (not given up on)."""
        return [m for m in self.missing() if m not in self.gave_up]

    def give_up(self) -> None:
        self.gave_up |= set(self.missing())

    def faulted(self) -> bool:
        """Something the nominal map does not have has happened: a sensor's report, a held u, another source."""
        return self.realised.deviating or bool(self.held) or self.sources_faulted

    def bound(self, t: int, eta: int, t_eta: int, source: tuple[int, int], plant_at: int) -> tuple[float, float]:
        """(chi(t), phi(t)) sound for what the center knows; (inf, inf) where that is incomplete."""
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
        if not self.faulted():
            return float("nan"), float("nan")   # (the law's own bound is the sound one: nothing is known to differ)
        if self.missing() or plant_at < t:
            return float("inf"), float("inf")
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
