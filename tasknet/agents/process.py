"""Sensor i: Algorithm 2 (distributed filter with predicted control) over the bus.

    For t = 0, 1, ...
        receive y_i(t) from the plant and {eta, t_eta, s} valid at t from the center (relayed by the
            plant with y_i(t): the center's decision rides on u(t-1), plant/process.py)
        predicted control and estimation update -> xbar_{i,0}(t+1)    model.estimator.local_update (gathered)
        For l = 1..L
            send xbar_{i,l-1}(t+1) to the neighbours               net/<i>/est/<t+1>/<l-1>
            receive xbar_{j,l-1}(t+1) from every neighbour j
            xbar_{i,l} = xbar_{i,l-1} - alpha sum_j (xbar_{i,l-1} - xbar_{j,l-1})   consensus_step
        xhat_i(t+1) = xbar_{i,L}(t+1); if i may be s(t+1), send it to the center   net/<i>/est/<t+1>/<L>

Faults (docs/architecture.md, "Membership and failover"; interpretation I19): the sum runs over the
neighbours whose iterate arrived, alpha kept on the surviving edges (removing edges cannot raise
lambda_max(L) above 2/alpha, so the round stays stable); a neighbour whose token is gone is not waited for
(agents/inbox.py).  A missing y_i(t) at the deadline means predict without correction; a missing tick(t)
keeps the last one.  In lock-step a message lost by a loss fault comes as its null message (bus/impair.py)
and counts as missing at once.  A restarted sensor, or one that was paused while the run went on,
rejoins: it takes tick and eta from the tick(t) its y(t) carries and seeds its estimate with the mean of its
neighbours' latest iterates (agents/rejoin.py).

The loop (Sensor.run) feeds Algorithm 2's step (Sensor.step, its rounds in Sensor._consensus); beside it the named
parts: the start (Sensor._start), the scripted kill and pause (_killed_as_scripted, _paused_as_scripted), the
rejoins and the realtime skip (agents/rejoin.py), the inbox with its express lane and asking again
(agents/inbox.py) and the reports for the certificate (agents/reports.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tasknet.agents.inbox import Inbox
from tasknet.agents.rejoin import Predictor, Skips, record, rejoin, rejoin_as_scripted
from tasknet.agents.reports import StepReports
from tasknet.bus import codec, entities
from tasknet.bus.clock import SENSOR_SPAN, WARM_UP_S, beacon_at
from tasknet.bus.health import Phase
from tasknet.bus.keys import HELLO, role_name
from tasknet.bus.runtime import (
    EXIT_KILLED_AS_SCRIPTED,
    RoleOptions,
    RoleRuntime,
    start_timeout,
    wait_for,
    wait_until,
)
from tasknet.model.estimator import consensus_step, gathered_update, prediction
from tasknet.model.graph import neighbours
from tasknet.model.realised import step_record
from tasknet.model.reference import ReferenceTable
from tasknet.model.sensor_step import SensorModel, SensorStep
from tasknet.model.system import Scenario

SKIP_LAG = 2              # realtime: this many ticks behind the wall clock, skip to the present
OWN_SEED_MAX_TICKS = 50   # fell behind: seed from its own estimate if it is at most this many ticks old


class _Stop(Exception):
    """The run cannot go on for this sensor (the reason, for its log and exit code)."""


def run_sensor(sc: Scenario, opts: RoleOptions, sensor_id: int) -> int:
    rt = RoleRuntime(sc, opts, role_name("sensor", sensor_id))
    try:
        return Sensor(rt, sc, opts, sensor_id).run()
    finally:
        rt.close()


class Sensor:
    """Algorithm 2 at sensor `sensor_id` (1-based), fed by the bus."""

    def __init__(self, rt: RoleRuntime, sc: Scenario, opts: RoleOptions, sensor_id: int) -> None:
        self.rt, self.sc, self.id, self.i, keys = rt, sc, sensor_id, sensor_id - 1, rt.keys
        self.restarted = opts.rejoin
        self.nbrs = nbrs = [int(j) + 1 for j in neighbours(sc.adjacency)[self.i]]
        self.table = ReferenceTable.build(sc.references, sc.A, sc.B)
        self.model = SensorModel.of(sc, self.i, self.table)   # Algorithm 2's constants (model/sensor_step.py)
        self.update = self.model.update
        rt.subscribe(keys.y_of(sensor_id))
        rt.subscribe(keys.tick_all())   # the end of the run (tick(t) comes with y(t))
        for j in nbrs:
            rt.subscribe(keys.est_of(j, sc.L))
        if not opts.rejoin:
            # round 0 reaches the neighbours, round L the center (the same key when L = 0)
            rt.start_handshake(sorted({keys.est(sensor_id, HELLO, 0), keys.est(sensor_id, HELLO, sc.L)}),
                               {"plant", "center"} | {role_name("sensor", j) for j in nbrs})
        self.alive = rt.tokens.alive({role_name("sensor", j) for j in nbrs})
        self.synced = rt.tokens.ready({role_name("sensor", j) for j in nbrs})   # neighbours not resynchronising
        # what the run's scripted faults say of its steps and its links (model/plan.SensorScript): its inbox
        # drops and waits by the script's cuts, losses and neighbours' outages; the loop stops at its kill or pause
        self.script = opts.plan.sensor_script(sensor_id, nbrs, rt.seed, opts.run, restarted=opts.rejoin)
        if opts.rejoin_at is not None:   # restarted or resumed at a hold: it rejoins there as a scripted one does
            self.script = replace(self.script, rejoin_at=opts.rejoin_at)
        # neighbours down by live faults when it rejoined -> the step each is back at (None: until it is told)
        self.left_out: dict[int, int | None] = dict(opts.left_out)
        rt.control.on_back = self._neighbour_back
        rt.control.on_plan = self._plan_amended
        self.box = Inbox(rt, nbrs, self.alive, syncing=opts.rejoin, synced=self.synced, script=self.script)
        for j, back in self.left_out.items():   # (rejoining at the same hold: waited for from there)
            if back is not None:
                self.box.back_from(j, back)
        self.stop_at = self.script.stop_at   # (None once a scripted pause is over)
        self.reports = StepReports(rt, sensor_id, nbrs, sc.L)   # what the center's certificate needs (I24)
        # (its newest report number, for a center that may have lost some, and the step this process began at: I34)
        self.born = 0 if not opts.rejoin else sc.horizon + 1   # (a restarted one: once it has rejoined)
        reports = self.reports
        rt.answer(keys.head(sensor_id),
                  lambda: codec.head_msg(sensor_id, reports.newest, max(rt.tick, -1), self.born))
        self.degree_max = len(nbrs)
        self.last_tick: dict | None = None   # the newest decision known (a lost tick(t) steps on it)
        self.skips = Skips(rt)
        _rehearse(rt, sc, self.table, self.update, sensor_id, nbrs)

    def run(self) -> int:
        rt, box = self.rt, self.box
        try:
            t, xhat = self._start()
            self.born = min(self.born, t)
            rt.release()
            while not box.finished():
                rt.tick = t
                if t == self.stop_at and self.script.pauses:
                    t, xhat = self._paused_as_scripted(t)
                    continue
                if t == self.stop_at:
                    return self._killed_as_scripted(t)
                present = self._behind_the_clock(t)
                if present is not None:   # overloaded: predict up to the present, go on there
                    t, xhat = self.skips.skip(self.sc, self.table, box, t, xhat, self.last_tick, present,
                                              self.reports)
                elif box.behind():
                    t, xhat = self._fall_back(t, xhat)
                else:
                    inputs = self._inputs(t)
                    xbar = None if inputs is None else self.step(t, xhat, *inputs)
                    if xbar is not None:
                        t, xhat = t + 1, xbar
        except _Stop as stop:
            return 0 if box.finished() else rt.stopped(str(stop))
        self._leave()
        return 0

    # -- the start, the rejoin, the skip: where the loop is not Algorithm 2's next step ------------------
    def _start(self) -> tuple[int, np.ndarray]:
        """(0, the initial estimate) once tick 0 is here and every neighbour's tokens are seen (else it would count
        as dead in round 0); a restarted sensor rejoins the running cluster instead."""
        rt, clock, on_message = self.rt, self.rt.clock, self.box.on_message
        if self.script.rejoin_at is not None:
            return self._rejoin_as_scripted(self.script.rejoin_at, "restarted")
        if self.restarted:
            return self._rejoin("restarted")
        timeout = start_timeout(self.sc.n_sensors)
        if not wait_until(rt, lambda: self._started() or clock.started, on_message, timeout):
            raise _Stop("no tick 0")
        if not self._started():   # realtime: t0 was announced ahead; warm up just before it (bus/clock.py)
            wait_until(rt, self._started, on_message, max(0.0, clock.timeout(0) - WARM_UP_S))
            _rehearse(rt, self.sc, self.table, self.update, self.id, self.nbrs)
        if not wait_until(rt, self._started, on_message, timeout):
            raise _Stop("no tick 0")
        xhat = np.array(self.sc.initial_estimate, dtype=float)
        record(rt, 0, xhat)
        return 0, xhat

    def _killed_as_scripted(self, t: int) -> int:
        """Its scripted kill for good at tick t (I29): step t - 1 is done; once every live neighbour has moved on
        to step t (they leave it out from there, by the schedule) it stops, so no one waits for or asks it for
        anything again; the launcher counts it as lost."""
        self._until_neighbours_moved_on(t)
        self.rt.event(t, f"killed as scripted: stopped after step {t - 1}; its neighbours leave it out from step {t}",
                      "WARN")
        return EXIT_KILLED_AS_SCRIPTED

    def _until_neighbours_moved_on(self, t: int) -> None:
        """Until every live neighbour has sent an iterate of step t: none waits for or asks this one for anything
        of the steps before (a scripted kill or pause from step t)."""
        rt, box = self.rt, self.box
        if self.sc.L > 0:
            wait_until(rt, lambda: all(box.heard[j] >= (t + 1, 0) or not box.live(j) for j in self.nbrs),
                       box.on_message, rt.clock.timeout(t + 1, scale=6))

    def _paused_as_scripted(self, t: int) -> tuple[int, np.ndarray]:
        """Its scripted pause at tick t, resumed at r (I32): as a kill, step t - 1 is its last; it idles (process and
        tokens alive, not `ready`) until the plant is at r, then rejoins as a restarted sensor does."""
        rt, box = self.rt, self.box
        self._until_neighbours_moved_on(t)
        rt.tokens.set_ready(False)
        rt.health.show(Phase.PAUSED)
        r = self.script.back_at_tick
        rt.event(t, f"paused as scripted: stopped after step {t - 1}; rejoins at tick {r}", "WARN")
        self.stop_at = None
        if not wait_until(rt, lambda: box.newest >= r or box.finished(), box.on_message, float("inf"),
                          recover=lambda: [rt.keys.y(self.id, r)]) or box.finished():   # (after a partition: ask)
            raise _Stop(f"paused: the run ended before tick {r}")
        box.own_outage_over()
        return self._rejoin_as_scripted(r, "resumed")

    def _rejoin_as_scripted(self, tau: int, why: str) -> tuple[int, np.ndarray]:
        """Its scripted restart or resume at tick tau (I32, I33): agents/rejoin.rejoin_as_scripted."""
        start = rejoin_as_scripted(self.rt, self.sc, self.box, self.nbrs, self.reports, tau, why, self._computes)
        if start is None:
            raise _Stop(f"could not rejoin at tick {tau}")
        return start

    def _computes(self, j: int, t: int) -> bool:
        """Whether sensor j (1-based) computes step t by the run's script (model/schedule.computes), and is not
        down by a live fault at the hold this one rejoined at (until the step it is back at)."""
        if j in self.left_out and (self.left_out[j] is None or t < self.left_out[j]):
            return False
        return self.script.computes(j, t)

    def _neighbour_back(self, peer: str, tick: int) -> None:
        """The launcher says a sensor rejoins at `tick` (restarted or resumed at a hold): a neighbour is waited for
        from step `tick` on, as one back from a scripted outage is (I32, I36)."""
        j = int(peer.split("/")[1])
        if j in self.nbrs:
            if j in self.left_out:   # (it did not compute the steps before: no seed of this one's, nor waited for)
                self.left_out[j] = tick
            self.box.back_from(j, tick)

    def _plan_amended(self, part: str, rules: tuple) -> None:
        """A live fault of a kind with a part of the plan (a slow clock, or its heal): the part's rules from now on;
        they say by step what it steps on, so at a hold the change acts from exactly the hold's step (I36)."""
        self.script = self.script.amended(part, rules)

    def _started(self) -> bool:
        box, n = self.box, self.degree_max
        return box.finished() or (0 in box.ticks and len(self.alive) == len(self.synced) == n)

    def _rejoin(self, why: str, own: Predictor | None = None) -> tuple[int, np.ndarray]:
        start = rejoin(self.rt, self.sc, self.box, self.nbrs, why, self.reports, own)
        if start is None:
            raise _Stop("could not rejoin")
        return start

    def _fall_back(self, t: int, xhat: np.ndarray) -> tuple[int, np.ndarray]:
        """Fell behind (paused, or partitioned, while the run went on): rejoin, from its own estimate predicted
        forward if it is recent enough to seed from (a long pause: not)."""
        fresh = self.last_tick is not None and self.box.newest - t <= OWN_SEED_MAX_TICKS
        return self._rejoin("fell behind", Predictor(self.sc, self.table, t, xhat, self.last_tick) if fresh else None)

    def _behind_the_clock(self, t: int) -> int | None:
        """Realtime: the wall clock's tick when step t is past its deadline already (SKIP_LAG behind), else None."""
        clock, box = self.rt.clock, self.box
        if not (clock.realtime and clock.started and self.last_tick is not None):
            return None
        present = min(clock.current_tick(), self.sc.horizon - 1)   # (the wall clock runs on past the run)
        return present if present >= t + SKIP_LAG and not box.frozen and not box.behind() else None

    def _inputs(self, t: int) -> tuple[dict | None, np.ndarray | None] | None:
        """(tick(t), y_i(t)), either None where it did not come in time; None: the run ended or moved on."""
        rt, box, clock, keys = self.rt, self.box, self.rt.clock, self.rt.keys
        if box.inputs_missing(t):   # (in a healthy lock-step tick the next sample is y(t))
            rt.expect({keys.y(self.id, t): t}, 1, box.on_message, clock.timeout(t + 1, scale=6))
        have = not box.inputs_missing(t) or \
            wait_for(rt, lambda: box.inputs_missing(t), box.interrupted, box.on_message,
                     clock.timeout(t + 1, scale=6), recover=lambda: box.inputs_keys(t))
        if box.interrupted():
            return None
        if not have and not clock.realtime:
            raise _Stop(f"no y({t})")
        return box.ticks.pop(t, None), box.y.pop(t, None)

    def _leave(self) -> None:
        """Leave once the center has read the last final (it says done after that); else on a loaded machine this
        token's going, and 29 others', can overtake that final to the center (realtime: the center then read it
        late and the plant held the last u; at most until one tick later)."""
        rt, box, clock, sc = self.rt, self.box, self.rt.clock, self.sc
        if box.done_at is None:
            wait_until(rt, lambda: box.done_at is not None, box.on_message,
                       clock.timeout(sc.horizon + 1) if clock.realtime else clock.timeout(sc.horizon),
                       recover=lambda: [rt.keys.tick(sc.horizon)])
        rt.log.info("%s: done at tick %s", rt.role, box.done_at)

    # -- Algorithm 2 -----------------------------------------------------------------------------------------
    def step(self, t: int, xhat: np.ndarray, tick: dict | None, y_t: np.ndarray | None) -> np.ndarray | None:
        """xhat_i(t) -> xhat_i(t+1): the local update, L consensus rounds, the final to the center; None if the
        run ended or moved on during the rounds."""
        rt, sc, reports, box = self.rt, self.sc, self.reports, self.box
        # late (realtime) or lost (a null message came); or the plant held u(t-1), and tick(t) is the
        # last decision it had (its s and s_next read on, so no final in case: that would be 30 more)
        stale = tick is None or tick["held"]
        if stale or y_t is None:
            rt.counters.missing_inputs += 1
        last = self.last_tick or _opening_decision(sc)   # (tick(t) lost before any came: a lossy link)
        # on the last tick's eta and s; lock-step: send the final in case it is s(t) (the center waits for it).
        # Realtime: only as the s or s_next of that decision; the center waits for nobody past its deadline,
        # and every sensor's final in case, once y(t) came late to most, made s(t)'s late too (2026-12-18)
        guessing = tick is None and not rt.clock.realtime
        tick = self.last_tick = tick or last
        # Algorithm 2's step (model/sensor_step.py): what came in, what it did out (no y: predicted)
        decision = self.script.steps_on(self.id - 1, t, tick["eta"], tick["t_eta"])   # (model/kinds/: a slow clock)
        step = SensorStep(self.model, t, xhat, y_t, decision, stale or decision != (tick["eta"], tick["t_eta"]))
        reports.begin(t, step.y_used, None if step.tick is None else list(step.tick))
        # (lock-step: every PACE_TICKS a beacon for the center's pace too, bus/clock.py)
        may_be_s = guessing or self.id in (tick["s"], tick["s_next"]) or \
            (not rt.clock.realtime and beacon_at(self.id, t + 1))
        missed = self._consensus(t + 1, step, may_be_s)
        if missed is None:   # the run ended (or moved on) during this step
            reports.end()   # (what the step did so far may have left in its iterates)
            return None
        xbar, done = step.done()
        rt.counters.missed += missed
        box.advance(t + 1)
        received = [len(p) for p in step.summed]
        degree, rounds_done = (received[-1] if received else 0), sum(1 for k in received if k > 0)
        rt.health.show(Phase.RUNNING, degree=degree, rounds=rounds_done)
        record(rt, t + 1, xbar, received, missed, degree, rounds_done, step_record(done))
        if rt.telemetry.enabled:
            rt.telemetry.points(entities.sensor(self.id), t + 1, xbar)
        rt.telemetry.end_tick()
        return xbar

    def _consensus(self, t1: int, step: SensorStep, may_be_s: bool) -> int | None:
        """For l = 1..L: send xbar_{i,l-1}(t1), receive the neighbours', the step's round over what came; then
        xbar_{i,L}(t1) to the center if i may be s(t1).  The iterates missed; None if cut short."""
        rt, sc, box, reports, nbrs, keys = self.rt, self.sc, self.box, self.reports, self.nbrs, self.rt.keys
        missed = 0
        for l in range(sc.L + 1):
            if l == sc.L:
                reports.end()   # (before the final: the center reads the report first)
            if l < sc.L or may_be_s:
                count = reports.newest if l == sc.L else 0   # (the center's: finals only)
                payload = codec.est_msg(self.id, t1, l, step.xbar, reports.wire(), count)
                rt.send(keys.est(self.id, t1, l), payload, ("est", t1, self.id, l))
            if l == sc.L:
                break
            got = self._round(t1, l)
            if got is None:
                return None
            present = [j for j in nbrs if got.get(j) is not None]   # sorted by id: the sum order is fixed
            if len(present) < self.degree_max:
                left_out = [j for j in nbrs if j not in got and not box.expected(j, t1)]
                rt.counters.left_out_dead += len(left_out)
                lost = sum(1 for j in nbrs if j in got and got[j] is None)   # null messages: no deadline passed
                missed += self.degree_max - len(present) - len(left_out) - lost
            reports.summed(l, present, box.cones_of(t1, l, present))
            step.round([(j - 1, got[j]) for j in present])
            del box.iterates[(t1, l)]
        return missed

    def _round(self, t1: int, l: int) -> dict | None:
        """The neighbours' xbar_{j,l}(t1) by id (None: a null message), once each is here or not waited for any more
        (gone, overtaken, its deadline passed); None if the run ended or moved on meanwhile.  Lock-step: 6 watchdogs,
        as for y(t): a plant frozen while it published y(t) holds some neighbours back that long, and what was lost
        is asked again."""
        rt, box, clock, keys, n = self.rt, self.box, self.rt.clock, self.rt.keys, self.degree_max
        got = box.iterates.setdefault((t1, l), {})
        if len(got) < n:
            round_end = t1 + SENSOR_SPAN * (l + 1) / self.sc.L
            if rt.express():
                box.express_round(t1, l, got, self._missing(got, t1, l), clock.timeout(round_end, scale=6))
            if len(got) < n:   # (every neighbour's iterate here: nothing is missing, nothing to ask of the inbox)
                wait_for(rt, lambda: 0 if len(got) == n else len(self._missing(got, t1, l)), box.interrupted,
                         box.on_message, clock.timeout(round_end, scale=6),
                         recover=lambda: [keys.est(j, t1, l) for j in self._missing(got, t1, l)])
        return None if box.interrupted() else got

    def _missing(self, got: dict, t1: int, l: int) -> list[int]:
        """Waited-for neighbours whose iterate is neither here nor known not to come (agents/inbox.py)."""
        box = self.box
        return [j for j in self.nbrs if j not in got and box.expected(j, t1) and not box.overtaken(j, t1, l)]


def _rehearse(rt: RoleRuntime, sc: Scenario, table: ReferenceTable, update: dict[bool, np.ndarray],
              sensor_id: int, nbrs: list[int]) -> None:
    """One step's maths and messages on made-up data, thrown away, before tick 0: the first real ticks
    then run at their usual speed (30 sensors doing all of it for the first time at once made the
    first realtime ticks of the paper scenario ~20 ms late, enough at 15 ms to start a run late)."""
    i, keys, decode = sensor_id - 1, rt.keys, rt.codec.decode
    xhat = np.array(sc.initial_estimate, dtype=float)
    y = sc.C[i] @ xhat
    r, u_r = table.lookup_one(0, 0, 0)
    xbar = gathered_update(update[sc.T_u == 0], xhat, y, r, u_r)
    decode(keys.y(sensor_id, 1), codec.y_msg(sensor_id, 1, y, [0, 0, 1, 1]))
    got = [decode(keys.est(j, 1, 0), codec.est_msg(j, 1, 0, xbar)).body["x"] for j in nbrs]
    consensus_step(xbar, got, sc.alpha)
    prediction(xbar, r, u_r, False, sc.A, sc.B, sc.K)


def _opening_decision(sc: Scenario) -> dict:
    """Algorithm 1's decision before its first switch (stage 1 from T_u, its scheduled sensor): what a sensor
    steps on when every tick(t) so far was lost (its s and s_next unknown: it sends its finals in case)."""
    s = int(sc.schedule[0]) + 1
    return {"eta": 0, "t_eta": int(sc.T_u), "s": s, "s_next": s, "held": False}
