"""The control center: Algorithm 1 (event-triggered task switching) over the bus.

    start:  when every role is ready, release tick 0 (center/u/start, center/tick/0)
    For t = T_u, T_u + 1, ...   (before T_u: u = 0, no switching)
        receive xhat_{s(t)}(t) from sensor s(t)          net/<s>/est/<t>/<L>
            (s(t) gone, late or its estimate lost: read the backup s_next instead, or predict open loop
             from the newest estimate that came, I23; model/failover.py)
        u(t) by (5); f(t) with chi(t), phi(t) of (6); switch?   model.control.CenterLaw
        send u(t) to the plant, with {eta, t_eta, s, s_next} valid at t+1    center/u/<t>
            (the plant relays that decision to each sensor with y(t+1): the sensors' tick(t+1))
    end:    broadcast tick(t+1) done                     center/tick/<t+1>
"""

from __future__ import annotations

import time

import numpy as np

from tasknet.bus import codec, entities
from tasknet.bus.clock import CENTER_MARGIN, realtime_lead
from tasknet.bus.keys import HELLO, role_name
from tasknet.bus.records import RecordWriter
from tasknet.bus.runtime import RoleOptions, RoleRuntime, start_timeout, wait_until
from tasknet.center.certificate import REPORT_WAIT_S, CenterCertificate
from tasknet.center.failover import Failover
from tasknet.center.inbox import CenterInbox
from tasknet.center.late import LateEstimate
from tasknet.center.pace import Pace
from tasknet.model.center_read import NORMAL
from tasknet.model.law import CenterLaw, OneDecision, OneRun
from tasknet.model.switching import CAUSES, NO_SWITCH
from tasknet.model.system import Scenario

ROLE = "center"


def run_center(sc: Scenario, opts: RoleOptions, expect: set[str]) -> int:
    """expect: the roles whose `ready/<role>` tokens release tick 0 (plant, every sensor, recorder)."""
    rt = RoleRuntime(sc, opts, ROLE)
    center = None
    try:
        center = Center(rt, sc, opts)
        return center.run(expect)
    finally:
        if center is not None:
            center.close()
        rt.close()


class Center:
    """Algorithm 1 at one center: the law (model/control.CenterLaw) fed by the bus, with its named parts beside
    it: the inbox, the pace, failover (I22) and late estimates (I23), and the certificate (I24, I25)."""

    def __init__(self, rt: RoleRuntime, sc: Scenario, opts: RoleOptions) -> None:
        self.rt, self.sc, keys = rt, sc, rt.keys
        self.law = OneRun(CenterLaw(sc, 1, bound=opts.bound))
        # --bound tight: chi, phi sound for the network the run had, as the center knows it (I24, I25)
        self.reports = RecordWriter(rt.records.directory / "reports", batch_rows=1) if rt.records is not None \
            else None
        self.cert = CenterCertificate(sc, self.law.table, keys, self.reports.append if self.reports else None) \
            if opts.bound == "tight" else None
        rt.subscribe(keys.finals(sc.L))
        if self.cert is not None:
            rt.subscribe(keys.devs())
        rt.subscribe(keys.x_all())   # (x(t) as the plant's clock)
        self.late = LateEstimate()
        self.inbox = CenterInbox(rt, sc, self.cert, self.late)
        sensors = {role_name("sensor", i + 1) for i in range(sc.n_sensors)}
        rt.start_handshake([keys.u(HELLO), keys.tick(HELLO), keys.status(HELLO)], sensors)
        self.inbox.watch_plant()
        self.alive = rt.tokens.alive(sensors)
        self.pace = Pace(rt, self.inbox, self.alive)
        self.failover = Failover(rt, sc, self.law, self.inbox, self.alive, self.cert)
        if self.cert is not None:   # (who is asked for its newest report after a loss, and who must answer)
            self.cert.live = lambda: self.failover.live_now()
        self._freezes = 0
        self.t0 = 0.0
        self.s = self.law.sensor
        self.xhat_s = np.array(sc.initial_estimate, dtype=float)
        self.u_prev = np.zeros(sc.p)
        self.reading = NORMAL

    def close(self) -> None:
        if self.reports is not None:
            self.reports.close()

    def run(self, expect: set[str]) -> int:
        """Release tick 0 when every role is ready, then Algorithm 1's loop until the last stage is done."""
        rt, sc, inbox = self.rt, self.sc, self.inbox
        everyone = expect | {ROLE}
        if not wait_until(rt, lambda: everyone <= inbox.ready, inbox.on_message, timeout=start_timeout(sc.n_sensors)):
            return rt.stopped(f"roles not ready: {sorted(everyone - inbox.ready)}")
        rt.release()
        inbox.read_from = {self.s, self.failover.backup}
        # realtime: tick t begins at t0 + t P
        self.t0 = time.time() + realtime_lead(sc.n_sensors) if rt.clock.period_s else 0.0
        rt.clock.start(self.t0)
        first = self.failover.decision()
        rt.send(rt.keys.u("start"), codec.start(self.t0, first))   # (the plant relays tick 0 with y(0))
        if self.t0:   # realtime: t0 to the sensors now, for their warm-up before it (bus/clock.WARM_UP_S)
            rt.send(rt.keys.tick(0), codec.tick_msg(0, *first, False, self.t0))
        rt.log.info("center: tick 0 released")
        t = 0
        while True:
            rt.tick = t
            if t > 0:
                stopped = self.receive(t)
                if stopped is not None:
                    return stopped
            if self.step(t):
                rt.log.info("center: complete at tick %d", t)
                return 0
            t += 1
            inbox.clock = t

    def receive(self, t: int) -> int | None:
        """xhat_{s(t)}(t) into self.xhat_s: s(t)'s, the backup's or predicted open loop; an exit code to stop."""
        rt, inbox = self.rt, self.inbox
        s = self.law.sensor
        if not rt.clock.realtime:
            # s(t)'s estimate needs y(t): a plant that is slow (or paused) is not a late sensor
            wait_until(rt, lambda: inbox.plant_at >= t, inbox.on_message, rt.clock.timeout(t, scale=6),
                       recover=lambda: [rt.keys.x(t)])
            self.pace.wait(t, rt.clock.timeout(t, scale=6))
        got, s, reading = self.failover.estimate_for(t, s)
        if got is None and rt.stop.is_set():
            return rt.stopped(f"no estimate for tick {t}")
        if got is None and not rt.clock.realtime and not wait_until(
                rt, lambda: inbox.plant_at >= t, inbox.on_message, rt.clock.timeout(t)):
            # open loop paces on nothing but the plant: never compute u(t) before the plant is at t
            return rt.stopped(f"the plant at tick {t} (it is at {inbox.plant_at})")
        if got is not None:
            self.xhat_s = self.late.read(t, got, s)
        else:   # no estimate in time: predict open loop, from the newest that came (I23)
            self.xhat_s = self.late.predict(rt.counters, self.sc, t, self.xhat_s, self.u_prev)
        if reading.missed and not self.reading.missed:
            rt.event(t, f"{reading.text} (counted each tick until its estimates come in time again)", "WARN")
        elif self.reading.missed and not reading.missed:
            rt.event(t, f"estimates from sensor {s + 1} come in time again")
        self.s, self.reading = s, reading
        return None

    def step(self, t: int) -> bool:
        """u(t) by (5), f(t) with chi(t), phi(t) of (6), the switch; u(t) and the decision for t+1 sent.  True: done."""
        rt, law, cert, keys = self.rt, self.law, self.cert, self.rt.keys
        self.inbox.drop_before(t)
        eta, s, xhat_s = law.eta, self.s, self.xhat_s
        src = self.late.source if t > 0 else (s, 0)   # what xhat_s rests on (model/realised.CenterTick)
        if cert is not None and rt.freezes != self._freezes:   # (frozen: what came meanwhile may be lost)
            self._freezes = rt.freezes
            cert.may_have_lost(t)
        given = None if cert is None else _certify(rt, cert, law, t, src, self.inbox.on_message)
        d = law.tick(t, xhat_s, given)
        if cert is not None:
            cert.sent_u(t, d.u)
        done = law.complete
        self.u_prev = d.u
        self.late.sent(t, self.u_prev)
        if not done:
            self.failover.leave_undetectable_part(t)
        rt.send(keys.u(t), codec.u_msg(t, d.u, done, None if done else self.failover.decision()),
                None if done else ("u", t))
        self.inbox.read_from = {s, law.sensor, self.failover.backup}   # (s(t)'s late estimate counts too)
        rt.send(keys.status(t), codec.status_msg(t, eta, s + 1, xhat_s, d.r, d.u, d.f, d.chi, d.phi, d.cause, done))
        if done:   # (after the status: the recorder learns of the end before the sensors leave)
            rt.send(keys.tick(t + 1), codec.tick_msg(t + 1, *self.failover.decision(), True, self.t0))
        rt.record({"t": t, "wall": time.time(), "eta": eta, "s": s + 1, "t_eta": law.t_eta,
                   "src": [src[0] + 1, src[1]], "xhat_s": xhat_s.tolist(),
                   "r": d.r.tolist(), "u_r": d.u_r.tolist(), "u": d.u.tolist(), "f": d.f,
                   "chi": d.chi, "phi": d.phi, "cause": d.cause, "mode": self.reading.text})
        _telemetry(rt, self.sc, t, eta, xhat_s, d)
        rt.health.show(eta=eta, s=s + 1, mode=self.reading.text)
        if d.cause != NO_SWITCH:
            rt.log.info("center: t=%d switch to eta %d by %s (f = %.4g)", t, eta + 1, CAUSES[d.cause], d.f)
        return done


def _certify(rt: RoleRuntime, cert: CenterCertificate, law: OneRun, t: int, src: tuple[int, int],
             on_message) -> tuple[float, float] | None:
    """chi(t), phi(t) sound for what the center knows (center/certificate.py); None: nothing known differs from
    the nominal map and nothing is lacking, so the law's own (nominal) bound is that.  What the tick lacks is asked
    again: lock-step waits briefly for it, realtime goes on (the replies come in later ticks); a tick still lacking
    something is uncertified (inf: only a timeout can switch there), with an event."""
    eta, t_eta, s_law = law.eta, law.t_eta, law.sensor
    cert.read(t, src)
    if rt.clock.realtime:
        if cert.x_seen.newest < t:   # x(t) says whether the plant applied u(t-1): it goes out at t0 + t P
            wait_until(rt, lambda: cert.x_seen.newest >= t, on_message, rt.clock.timeout(t + 1 - CENTER_MARGIN))
        for key in cert.asks_due(t, time.monotonic()):
            rt.ask(key)
    elif cert.wanted(t):
        wait_until(rt, lambda: not cert.wanted(t), on_message, REPORT_WAIT_S, recover=lambda: cert.asks(t))
        if cert.wanted(t):
            cert.give_up(t)
    if src != (s_law, t):
        cert.sources_faulted = True
    if cert.check_blind(t):
        rt.event(t, f"certificate: no tick certified from here on: sensor {cert.blind[0]} was restarted after the "
                    f"center may have lost messages (from tick {cert.blind[1]}); what it reported before is lost",
                 "WARN")
    chi, phi = cert.bound(t, eta, t_eta, src)
    lacking = cert.lacking(t) if cert.blind_since is None else [("blind",)]
    if lacking and cert.uncertified_since is None:
        cert.uncertified_since = t
        rt.event(t, f"certificate: tick {t} uncertified (only a timeout can switch): it lacks {_lacking(lacking)}",
                 "WARN")
    elif not lacking and cert.uncertified_since is not None:
        rt.event(t, f"certificate: certified again from tick {t} (uncertified since {cert.uncertified_since})")
        cert.uncertified_since = None
    if not lacking and not cert.faulted():
        return None
    return chi, phi


def _lacking(lacking: list[tuple]) -> str:
    """What a tick lacks, for its event: reports, x(t) and sensors' newest report numbers."""
    reports = [f"{seq} of sensor {i} (stream {stream})" for what, *rest in lacking if what == "dev"
               for i, stream, seq in [rest]]
    xs = [str(k) for what, *rest in lacking if what == "x" for k in rest]
    heads = [str(i) for what, *rest in lacking if what == "head" for i in rest]
    parts = ([f"report(s) {', '.join(reports[:4])}{' ...' if len(reports) > 4 else ''}"] if reports else []) + \
        ([f"x({', '.join(xs[:4])}{' ...' if len(xs) > 4 else ''})"] if xs else []) + \
        ([f"the newest report numbers of sensor(s) {', '.join(heads[:6])}{' ...' if len(heads) > 6 else ''}"]
         if heads else [])
    return "; ".join(parts) or "what a lost sensor reported"


def _telemetry(rt: RoleRuntime, sc: Scenario, t: int, eta: int, xhat_s: np.ndarray, d: OneDecision) -> None:
    tel = rt.telemetry
    if not tel.enabled:
        tel.end_tick()
        return
    target = min(eta + 1, sc.n_stages)
    tel.points(entities.XHAT_S, t, xhat_s)
    tel.points(entities.R, t, d.r)
    if np.isfinite(d.chi):   # (an uncertified tick has no controlled ball)
        tel.ellipse(entities.CONTROLLED_BALL, t, xhat_s, d.chi)
    tel.scalar(entities.bound("f"), t, d.f)
    tel.scalar(entities.bound("g"), t, d.phi + np.linalg.norm(d.r - sc.ball_centers[target]))
    tel.scalar(entities.bound("chi"), t, d.chi)
    tel.scalar(entities.bound("phi"), t, d.phi)
    tel.scalar(entities.bound("target_radius"), t, sc.ball_radii[target])
    if d.cause != NO_SWITCH:
        tel.text(entities.EVENTS, t, f"switch to stage {eta + 1} by {CAUSES[d.cause]} (f = {d.f:.4g})")
    tel.end_tick()
