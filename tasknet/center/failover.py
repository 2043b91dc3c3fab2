"""Which sensor the center reads (model/failover.py, interpretations I22, I23): s(t); its backup s_next for a tick
when s(t)'s estimate is late, lost or withheld while it resynchronises; the backup for the rest of the stage when
s(t) is gone; a sensor of a detectable part when s(t)'s part of the live (or realised) graph is not; open loop when
no estimate comes."""

from __future__ import annotations

import time

import numpy as np

from tasknet.bus.clock import CENTER_MARGIN
from tasknet.bus.keys import role_name
from tasknet.bus.runtime import RoleRuntime, wait_until
from tasknet.center.certificate import CenterCertificate
from tasknet.center.inbox import CenterInbox
from tasknet.center.pace import RESYNC_WAIT_S
from tasknet.model.center_read import MISSING, FinalRead, Reading
from tasknet.model.failover import backup_sensor, detectable_sensors, hop_matrix
from tasknet.model.law import OneRun
from tasknet.model.schedule import computes
from tasknet.model.system import Scenario

LOCKSTEP_RESTARTS = 5   # a final-estimate watchdog starts over at most this often for a frozen plant


def next_sensor(sc: Scenario, eta: int) -> int:
    """The sensor that becomes s(t+1) if stage eta switches now (0-based)."""
    return int(sc.schedule[min(eta + 1, sc.n_stages - 1)])


def live_sensors(sc: Scenario, alive: set[str], killed: dict[int, int] | None = None, t: int = 0) -> set[int]:
    """The sensors (0-based) whose liveliness tokens are alive; a sensor killed for good by script (killed: 0-based
    -> its tick, I29) by the schedule instead: live while it computes step t (its token goes at wall time)."""
    killed = killed or {}
    return {i for i in range(sc.n_sensors)
            if (computes(killed, {}, i, t) if i in killed else role_name("sensor", i + 1) in alive)}


class Failover:
    def __init__(self, rt: RoleRuntime, sc: Scenario, law: OneRun, inbox: CenterInbox, alive: set[str],
                 cert: CenterCertificate | None) -> None:
        self.rt, self.sc, self.law, self.inbox, self.alive, self.cert = rt, sc, law, inbox, alive, cert
        # the sensors killed for good by script (0-based -> tick): gone from their tick by the schedule, not when their
        # tokens go, so the failover from one is at the same tick as in the engine (I31)
        self.killed = dict(rt.opts.plan.kills)
        self.backup = next_sensor(sc, 0)   # s_next of the last decision sent: its final estimate is always sent
        self.hops = hop_matrix(sc.adjacency)   # asked every tick of the last stage (s_next = s there)
        self._chosen: dict[tuple, int] = {}   # (eta, s, token changes, graph changes, killed so far) -> s_next
        self._parts_seen: tuple[int, int] | None = None   # (token changes, graph changes) last looked at

    # -- the decision sent with u(t): who is s(t+1), and who stands by -------------------------------------
    def decision(self) -> tuple[int, int, int, int]:
        """{eta, t_eta, s, s_next} (1-based sensors) valid at the next tick: the sensors' tick message."""
        law, sc = self.law, self.sc
        eta, s_then = law.eta, law.sensor
        nxt, clock = next_sensor(sc, eta), self.inbox.clock   # (read from the next tick)
        if nxt == s_then or not self._computes(nxt, clock):
            memo = (eta, s_then, self.rt.tokens.changes, self._graph_changes(),
                    sum(1 for k in self.killed.values() if k <= clock))   # (the last stage asks every tick)
            if memo not in self._chosen:
                self._chosen.clear()
                other = backup_sensor(sc, eta, s_then, self._live(clock), self.hops, self._realised_graph())
                self._chosen[memo] = s_then if other is None else other
            nxt = self._chosen[memo]
        self.backup = nxt
        return eta, law.t_eta, s_then + 1, nxt + 1

    def _computes(self, sensor: int, t: int) -> bool:
        """Whether `sensor` (0-based) computes step t: by its token, or by the schedule if killed by script."""
        return computes(self.killed, {}, sensor, t) if sensor in self.killed else \
            role_name("sensor", sensor + 1) in self.alive

    def _live(self, t: int) -> set[int]:
        """The sensors that compute step t (so have a final of tick t + 1): by their tokens, or by the schedule."""
        return live_sensors(self.sc, self.alive, self.killed, t)

    def live_now(self) -> set[int]:
        """The sensors (0-based) computing the step under way: by their tokens, or by the schedule."""
        return self._live(self.inbox.clock)

    def _gone(self, sensor: int, t: int) -> bool:
        """No final of tick t will come from `sensor` (0-based): its token went, or it was killed by script before."""
        return not self._computes(sensor, t - 1)

    def _graph_changes(self) -> int:
        return self.cert.changes if self.cert is not None else 0

    def _realised_graph(self) -> np.ndarray | None:
        """The graph as the sensors' reports have it (--bound tight), cut links left out; else the scenario's."""
        cert = self.cert
        return cert.realised_adjacency() if cert is not None and cert.realised.deviating else None

    def leave_undetectable_part(self, t: int) -> None:
        """I22 (model/failover.py): a live s(t+1) in a part of the live graph that cannot estimate the
        state alone is left, from tick t+1, for the sensor of a part that can (looked at on token changes and,
        with --bound tight, on the sensors' reports: a cut link is seen there, not in the tokens)."""
        seen = (self.rt.tokens.changes, self._graph_changes())
        if self._parts_seen == seen:
            return
        self._parts_seen = seen
        sc, law = self.sc, self.law
        live, s_then = self._live(t), law.sensor
        if s_then not in live:
            return   # gone: fail_over's business when its estimate does not come
        adj = self._realised_graph()
        good = detectable_sensors(sc, live, adj)
        if s_then in good or not good:
            return
        other = backup_sensor(sc, law.eta, s_then, live, self.hops, adj)
        if other is not None and other in good:
            law.reassign(other, t + 1)
            self.rt.counters.failovers += 1
            self.rt.event(t, f"sensor {s_then + 1}'s part of the {'realised' if adj is not None else 'live'} graph "
                             f"is not collectively detectable; reading sensor {other + 1} from tick {t + 1}", "WARN")

    # -- the estimate of tick t ------------------------------------------------------------------------------
    def estimate_for(self, t: int, s: int) -> tuple[np.ndarray | None, int, Reading]:
        """xhat_{s(t)}(t) by model/center_read.py's rule, waiting for the finals it names: (estimate or None, the
        sensor used, what happened); a failover from a gone s(t) reassigns it and is an event."""
        finals = self.inbox.finals
        resynchronising = self.wait_final(t, s)
        read = FinalRead(t, s, self.backup)
        wanted = read.of_s(finals.get((t, s), MISSING), lambda: self._gone(s, t), resynchronising,
                           lambda: self.backup in self._live(t - 1))
        if wanted is not None:
            backup, wait = wanted
            if wait:
                self.wait_final(t, backup)
            read.of_backup(finals.get((t, backup), MISSING))
        choice = read.choice(lambda: backup_sensor(self.sc, self.law.eta, s, self._live(t - 1)))
        finals.pop((t, choice.sensor), None)
        if choice.reassign is not None:
            self.law.reassign(*choice.reassign)
        if choice.open_loop:
            self.rt.counters.open_loop += 1
        elif choice.failed_over(s):
            self.rt.counters.failovers += 1
        if choice.event is not None:
            self.rt.event(t, choice.event, "WARN")
        return choice.xhat, choice.sensor, choice.reading

    def wait_final(self, t: int, sensor: int) -> bool:
        """Until sensor's (0-based) final estimate for tick t is here or the sensor is gone; True if the sensor
        was resynchronising meanwhile (no `ready` token: its final for t will not come).

        Realtime: a resynchronising sensor is not waited for.  Lock-step: it is, until it holds `ready`
        again (a restart takes a second or two; not waiting would let the center race on open loop while
        nothing paces it), for RESYNC_WAIT_S at most; and a watchdog during which the plant's token went
        (frozen, or reconnecting) starts over, up to LOCKSTEP_RESTARTS times: the estimate waits for
        y(t), and y(t) for the plant."""
        rt, inbox = self.rt, self.inbox
        role = role_name("sensor", sensor + 1)
        realtime = rt.clock.realtime
        # lock-step: the watchdog; realtime: u(t) must reach the plant by t0 + (t+1) P
        timeout = rt.clock.timeout(t + 1 - CENTER_MARGIN)
        unready_at: float | None = None   # when it was first seen resynchronising

        def done() -> bool:
            nonlocal unready_at
            if (t, sensor) in inbox.finals or self._gone(sensor, t):
                return True
            if role not in inbox.ready:
                if unready_at is None:
                    unready_at = time.monotonic()
                return realtime or time.monotonic() - unready_at > RESYNC_WAIT_S
            return unready_at is not None   # resynchronised meanwhile: it starts from a later tick

        keys, L = rt.keys, self.sc.L
        for _ in range(1 if realtime else LOCKSTEP_RESTARTS + 1):
            inbox.plant_gone = False
            if wait_until(rt, done, inbox.on_message, timeout, recover=lambda: [keys.est(sensor + 1, t, L)]) \
                    or not (inbox.plant_gone or rt.waiting_out(role)):   # (either frozen: again)
                break
        return unready_at is not None and (t, sensor) not in inbox.finals
