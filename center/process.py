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
from tasknet.bus.clock import CENTER_MARGIN, PACE_TICKS, beacon_at, realtime_lead
from tasknet.bus.keys import HELLO, role_name
from tasknet.bus.records import RecordWriter
from tasknet.bus.runtime import RoleOptions, RoleRuntime, start_timeout, wait_until
from tasknet.center.certificate import REPORT_WAIT_S, CenterCertificate
from tasknet.model.control import CenterLaw, open_loop
from tasknet.model.failover import backup_sensor, detectable_sensors, hop_matrix
from tasknet.model.realised import CHAIN
from tasknet.model.switching import CAUSES, NO_SWITCH
from tasknet.model.system import Scenario

ROLE = "center"
WINDOW = 8
LOCKSTEP_RESTARTS = 5   # a final-estimate watchdog starts over at most this often for a frozen plant
RESYNC_WAIT_S = 3.0     # lock-step: how long a resynchronising s(t) (or backup) is waited for


def next_sensor(sc: Scenario, eta: int) -> int:
    """The sensor that becomes s(t+1) if stage eta switches now (0-based)."""
    return int(sc.schedule[min(eta + 1, sc.n_stages - 1)])


def live_sensors(sc: Scenario, alive: set[str]) -> set[int]:
    """The sensors (0-based) whose liveliness tokens are alive."""
    return {i for i in range(sc.n_sensors) if role_name("sensor", i + 1) in alive}


def run_center(sc: Scenario, opts: RoleOptions, expect: set[str]) -> int:
    """expect: the roles whose `ready/<role>` tokens release tick 0 (plant, every sensor, recorder)."""
    rt = RoleRuntime(sc, opts, ROLE)
    keys = rt.keys
    reports = None
    try:
        law = CenterLaw(sc, 1, bound=opts.bound)
        # --bound tight: chi, phi sound for the network the run had, as the center knows it (I24, I25)
        reports = RecordWriter(rt.records.directory / "reports", batch_rows=1) if rt.records is not None else None
        cert = CenterCertificate(sc, law.table, reports.append if reports else None) if opts.bound == "tight" else None
        rt.node.subscribe(keys.finals(sc.L))
        if cert is not None:
            rt.node.subscribe(keys.devs())
        # x(t) only as the plant's clock, never its value: lock-step open loop must not run ahead of the plant
        rt.node.subscribe(keys.x_all())
        plant_at = [-1]
        clock = [0]
        ready: set[str] = set()
        progress: dict[int, int] = {}   # sensor (0-based) -> the newest tick it has reported (PACE_TICKS)
        came_late = LateEstimate()
        read_from: set[int] = set()     # (0-based) the sensors whose late estimates it keeps

        def on_ready(key: str, is_ready: bool) -> None:
            role = keys.role_of_token(key)
            if is_ready:
                ready.add(role)
            else:
                ready.discard(role)
            if is_ready and role in sensor_of:   # in sync (again): it reports from the tick under way on
                i = sensor_of[role]
                progress[i] = max(progress.get(i, -1), clock[0])

        sensor_of = {role_name("sensor", i + 1): i for i in range(sc.n_sensors)}
        rt.node.watch(keys.ready_all(), on_ready)
        hello_keys = [keys.u(HELLO), keys.tick(HELLO), keys.status(HELLO)]
        rt.start_handshake(hello_keys, {role_name("sensor", i + 1) for i in range(sc.n_sensors)})

        finals = Finals(ready)
        # a frozen plant holds the estimates back: its token's going makes a lock-step wait start over
        rt.node.watch(keys.alive("plant"), lambda _key, is_alive: finals.plant_went() if not is_alive else None)
        alive = rt.watch_alive({role_name("sensor", i + 1) for i in range(sc.n_sensors)})

        unready_since: dict[int, float] = {}   # alive sensors seen resynchronising, since when

        beaconing = [[(role, i) for role, i in sensor_of.items() if beacon_at(i + 1, k)] for k in range(PACE_TICKS)]

        def lagging(tau: int) -> list[int]:
            """Sensors (0-based) whose beacon falls on tau that the pace waits for: in sync (alive, `ready`) and
            not at tau yet, or alive and resynchronising for less than RESYNC_WAIT_S (it rejoins at the tick
            the run waits at, not behind a run that raced on without it)."""
            now, late = time.monotonic(), []
            for role, i in beaconing[tau % PACE_TICKS]:
                if role not in alive:
                    continue
                if role in ready:
                    unready_since.pop(i, None)
                    if progress.get(i, -1) < tau:
                        late.append(i)
                elif now - unready_since.setdefault(i, now) < RESYNC_WAIT_S:
                    late.append(i)
            return late

        def on_message(msg: codec.Message) -> None:
            if msg.kind == "x":
                plant_at[0] = max(plant_at[0], msg.t)
                if cert is not None:
                    cert.on_x(msg)
            elif msg.kind == "dev":
                if cert is not None:
                    cert.on_report(msg)
            elif msg.kind == "est" and msg.l == sc.L:
                if cert is not None and ("c" in msg.body or "q" in msg.body):
                    cert.on_final(msg)
                if msg.t > progress.get(msg.i - 1, -1):   # (a null message is progress too)
                    progress[msg.i - 1] = msg.t
                key = (msg.t, msg.i - 1)
                if msg.t < clock[0]:
                    rt.counters.ignored += 1   # s_next's spare estimate for a tick already done, or a late one
                    if not msg.lost and msg.i - 1 in read_from:
                        came_late.offer(msg.t, msg.body["x"], msg.i - 1)
                elif msg.t > clock[0] + WINDOW:
                    rt.counters.late += 1
                elif key in finals:
                    rt.counters.duplicate += 1
                else:
                    finals[key] = None if msg.lost else msg.body["x"]   # None: lost (a null message)

        everyone = expect | {ROLE}
        if not wait_until(rt, lambda: everyone <= ready, on_message, timeout=start_timeout(sc.n_sensors)):
            return rt.stopped(f"roles not ready: {sorted(everyone - ready)}")
        rt.release()

        backup = [next_sensor(sc, 0)]   # s_next of the last decision sent: its final estimate is always sent
        read_from = {int(law.sensor()[0]), backup[0]}
        hops = hop_matrix(sc.adjacency)   # asked every tick of the last stage (s_next = s there)
        # realtime: tick t begins at t0 + t P
        t0 = time.time() + realtime_lead(sc.n_sensors) if opts.period_s else 0.0
        rt.clock.start(t0)

        chosen: dict[tuple[int, int, int], int] = {}   # (eta, s, token changes) -> s_next

        def decision() -> tuple[int, int, int, int]:
            """{eta, t_eta, s, s_next} (1-based sensors) valid at the next tick: the sensors' tick message."""
            eta, s_then = int(law.state.eta[0]), int(law.sensor()[0])
            nxt = next_sensor(sc, eta)
            if role_name("sensor", nxt + 1) not in alive or nxt == s_then:
                memo = (eta, s_then, rt.token_changes, graph_changes())   # (the last stage asks every tick)
                if memo not in chosen:
                    chosen.clear()
                    other = backup_sensor(sc, eta, s_then, live_sensors(sc, alive), hops, realised_graph())
                    chosen[memo] = s_then if other is None else other
                nxt = chosen[memo]
            backup[0] = nxt
            return eta, int(law.state.t_eta[0]), s_then + 1, nxt + 1

        parts_seen = [None]   # (token changes, reports) when the live graph's parts were last looked at

        def graph_changes() -> int:
            return cert.changes if cert is not None else 0

        def realised_graph():
            """The graph as the sensors' reports have it (--bound tight), cut links left out; else the scenario's."""
            return cert.realised_adjacency() if cert is not None and cert.realised.deviating else None

        def leave_undetectable_part(t: int) -> None:
            """I22 (model/failover.py): a live s(t+1) in a part of the live graph that cannot estimate the
            state alone is left, from tick t+1, for the sensor of a part that can (looked at on token changes and,
            with --bound tight, on the sensors' reports: a cut link is seen there, not in the tokens)."""
            if parts_seen[0] == (rt.token_changes, graph_changes()):
                return
            parts_seen[0] = (rt.token_changes, graph_changes())
            live, s_then = live_sensors(sc, alive), int(law.sensor()[0])
            if s_then not in live:
                return   # gone: _fail_over's business when its estimate does not come
            adj = realised_graph()
            good = detectable_sensors(sc, live, adj)
            if s_then in good or not good:
                return
            other = backup_sensor(sc, int(law.state.eta[0]), s_then, live, hops, adj)
            if other is not None and other in good:
                law.reassign(other, t + 1)
                rt.counters.failovers += 1
                rt.event(t, f"sensor {s_then + 1}'s part of the {'realised' if adj is not None else 'live'} graph is "
                            f"not collectively detectable; reading sensor {other + 1} from tick {t + 1}", "WARN")

        first = decision()
        rt.send(keys.u("start"), codec.start(t0, first))   # (the plant relays tick 0 with y(0))
        if t0:   # realtime: t0 to the sensors now, for their warm-up before it (bus/clock.WARM_UP_S)
            rt.send(keys.tick(0), codec.tick_msg(0, *first, False, t0))
        rt.log.info("center: tick 0 released")
        t = 0
        xhat_s = np.array(sc.initial_estimate, dtype=float)
        u_prev = np.zeros(sc.p)
        mode = previous_mode = "normal"
        while True:
            rt.tick = t
            s = int(law.sensor()[0])
            if t > 0:
                if not rt.clock.realtime:
                    # s(t)'s estimate needs y(t): a plant that is slow (or paused) is not a late sensor
                    wait_until(rt, lambda t=t: plant_at[0] >= t, on_message, rt.clock.timeout(t, scale=6),
                               recover=lambda t=t: [keys.x(t)])
                    tau = t - PACE_TICKS   # every sensor in sync at most 2 PACE_TICKS behind (bus/clock.py)
                    if tau >= 0 and lagging(tau):
                        wait_until(rt, lambda tau=tau: not lagging(tau), on_message, rt.clock.timeout(t, scale=6),
                                   recover=lambda tau=tau: [keys.est(i + 1, tau, sc.L) for i in lagging(tau)])
                got, s, mode = _estimate_for(rt, law, sc, t, s, finals, alive, backup[0], on_message)
                if got is None and rt.stop.is_set():
                    return rt.stopped(f"no estimate for tick {t}")
                if got is None and not rt.clock.realtime and not wait_until(
                        rt, lambda t=t: plant_at[0] >= t, on_message, rt.clock.timeout(t)):
                    # open loop paces on nothing but the plant: never compute u(t) before the plant is at t
                    return rt.stopped(f"the plant at tick {t} (it is at {plant_at[0]})")
                if got is not None:
                    xhat_s = came_late.read(t, got, s)
                else:   # no estimate in time: predict open loop, from the newest that came (I23)
                    xhat_s = came_late.predict(rt, sc, t, xhat_s, u_prev)
                if _missed(mode) and not _missed(previous_mode):
                    rt.event(t, f"{mode} (counted each tick until its estimates come in time again)", "WARN")
                elif _missed(previous_mode) and not _missed(mode):
                    rt.event(t, f"estimates from sensor {s + 1} come in time again")
                previous_mode = mode
            for key in [k for k in finals if k[0] < t]:
                del finals[key]
            eta = int(law.state.eta[0])
            src = came_late.source if t > 0 else (s, 0)   # what xhat_s rests on (model/realised.CenterTick)
            given = None if cert is None else _certify(rt, cert, law, t, src, plant_at[0], on_message)
            d = law.tick(t, xhat_s[None, :], given)
            if cert is not None:
                cert.sent_u(t, d.u[0])
            done = bool(law.complete[0])
            cause = int(d.cause[0])
            u_prev = d.u[0]
            came_late.sent(t, u_prev)
            if not done:
                leave_undetectable_part(t)
            rt.send(keys.u(t), codec.u_msg(t, d.u[0], done, None if done else decision()),
                    None if done else ("u", t))
            read_from = {s, int(law.sensor()[0]), backup[0]}   # (at t + 1: s(t)'s late estimate counts too)
            rt.send(keys.status(t), codec.status_msg(t, eta, s + 1, xhat_s, d.r[0], d.u[0], float(d.f[0]),
                                                     float(d.chi[0]), float(d.phi[0]), cause, done))
            if done:   # (after the status: the recorder learns of the end before the sensors leave)
                end = decision()
                rt.send(keys.tick(t + 1), codec.tick_msg(t + 1, *end, True, t0))
            rt.record({"t": t, "wall": time.time(), "eta": eta, "s": s + 1, "t_eta": int(law.state.t_eta[0]),
                       "src": [src[0] + 1, src[1]], "xhat_s": xhat_s.tolist(),
                       "r": d.r[0].tolist(), "u_r": d.u_r[0].tolist(), "u": d.u[0].tolist(), "f": float(d.f[0]),
                       "chi": float(d.chi[0]), "phi": float(d.phi[0]), "cause": cause, "mode": mode})
            _telemetry(rt, sc, t, eta, xhat_s, d)
            rt.health.update(eta=eta, s=s + 1, mode=mode)
            if cause != NO_SWITCH:
                rt.log.info("center: t=%d switch to eta %d by %s (f = %.4g)", t, eta + 1, CAUSES[cause], d.f[0])
            if done:
                rt.log.info("center: complete at tick %d", t)
                return 0
            t += 1
            clock[0] = t
    finally:
        if reports is not None:
            reports.close()
        rt.close()


def _certify(rt: RoleRuntime, cert: CenterCertificate, law: CenterLaw, t: int, src: tuple[int, int], plant_at: int,
             on_message) -> tuple[float, float] | None:
    """chi(t), phi(t) sound for what the center knows (center/certificate.py); None: no fault has reached the
    estimates yet, the law's own (nominal) bound is that.  Lock-step waits briefly for a report the estimate rests
    on; a tick still lacking one is uncertified (inf: only a timeout switches there), with an event."""
    eta, t_eta, s_law = int(law.state.eta[0]), int(law.state.t_eta[0]), int(law.sensor()[0])
    cert.read(t, src)
    if cert.wanted() and not rt.clock.realtime:
        wait_until(rt, lambda: not cert.wanted(), on_message, REPORT_WAIT_S,
                   recover=lambda: [rt.keys.dev(i, q) for i, q in cert.asks()])
        if cert.wanted():
            cert.give_up()
    if src != (s_law, t):
        cert.sources_faulted = True
    chi, phi = cert.bound(t, eta, t_eta, src, plant_at)
    if not cert.faulted():
        return None
    missing = cert.missing()
    if missing and cert.uncertified_since is None:
        cert.uncertified_since = t
        rt.event(t, f"certificate: tick {t} uncertified (only a timeout can switch): the estimate rests on report(s) "
                    f"{', '.join(f'{seq} of sensor {i} (stream {stream})' for i, stream, seq in missing[:4])} that "
                    "have not come", "WARN")
    elif not missing and cert.uncertified_since is not None:
        rt.event(t, f"certificate: certified again from tick {t} (uncertified since {cert.uncertified_since})")
        cert.uncertified_since = None
    return chi, phi


def _estimate_for(rt: RoleRuntime, law: CenterLaw, sc: Scenario, t: int, s: int, finals: Finals, alive: set[str],
                  backup: int, on_message) -> tuple[np.ndarray | None, int, str]:
    """xhat_{s(t)}(t), failing over when s(t) is gone: (estimate or None, the sensor used, what happened)."""
    role = role_name("sensor", s + 1)

    def timeout() -> float:   # lock-step: the watchdog; realtime: u(t) must reach the plant by t0 + (t+1) P
        return rt.clock.timeout(t + 1 - CENTER_MARGIN)

    resynchronising = _wait_final(rt, sc, t, s, finals, alive, on_message, timeout())
    if finals.get((t, s)) is not None:
        return finals.pop((t, s)), s, "normal"
    if role not in alive and (t, s) not in finals:
        return _fail_over(rt, law, sc, t, s, finals, alive, backup, on_message, timeout)
    # s(t) is alive but late, or its estimate was lost (lock-step: its null message came), or it is
    # resynchronising (no `ready` token, agents/process.py _rejoin): read the backup for this tick only
    # (a late or lost estimate is no reason to change s(t))
    why = "lost" if finals.pop((t, s), 0) is None else "resynchronising" if resynchronising else "late"
    if backup != s:
        if why != "late":   # the backup's estimate is on its way: wait for it as for s(t)'s
            _wait_final(rt, sc, t, backup, finals, alive, on_message, timeout())
        if finals.get((t, backup)) is not None:
            rt.counters.failovers += 1
            return finals.pop((t, backup)), backup, f"sensor {s + 1} {why}, read sensor {backup + 1}"
    rt.counters.open_loop += 1
    return None, s, f"sensor {s + 1} {why}, open loop"


class LateEstimate:
    """Interpretation I23: with no estimate in time (realtime overload, say) the center predicts open loop from
    the newest estimate it has, even one that came after its tick was done, through the u it sent since:
    xhat(t) = open_loop(xhat_s(t'), u(t'), ..., u(t-1)).  Predicting from its own last prediction instead
    drifts with every u the plant held and every w, and on an overloaded machine, where every estimate
    comes a little late, nothing ever corrects it: the plant diverged (2026-12-18)."""

    KEEP = 2 * WINDOW   # ticks of u kept: an estimate older than that is not worth predicting from

    def __init__(self) -> None:
        self.newest = -1                    # the tick of the newest estimate the center's xhat_s rests on
        self.late: tuple[int, np.ndarray, int] | None = None
        self.inputs: dict[int, np.ndarray] = {}
        # (sensor 0-based, tick) of the estimate xhat_s rests on; (CHAIN, tick): predicted from the tick before
        self.source: tuple[int, int] = (CHAIN, -1)

    def offer(self, t: int, x: np.ndarray, sensor: int) -> None:
        """An estimate of a sensor the center reads, for tick t, which came after t was done."""
        if t > self.newest and (self.late is None or t > self.late[0]):
            self.late = (t, x, sensor)

    def sent(self, t: int, u: np.ndarray) -> None:
        self.inputs[t] = u
        self.inputs.pop(t - self.KEEP, None)

    def read(self, t: int, x: np.ndarray, sensor: int) -> np.ndarray:
        """xhat_s(t) came in time (from `sensor`, 0-based)."""
        self.newest, self.late = t, None
        self.source = (sensor, t)
        return x

    def predict(self, rt: RoleRuntime, sc: Scenario, t: int, xhat_prev: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """xhat(t) open loop: from the estimate that came late if it is newer, else xhat(t) = A xhat(t-1) + B u(t-1)."""
        if self.late is not None and all(k in self.inputs for k in range(self.late[0], t)):
            t_late, x, sensor = self.late
            self.newest, self.late = t_late, None
            self.source = (sensor, t_late)
            rt.counters.reseeded += 1
            return open_loop(x, [self.inputs[k] for k in range(t_late, t)], sc.A, sc.B)
        self.source = (CHAIN, self.newest)
        return open_loop(xhat_prev, [u_prev], sc.A, sc.B)


class Finals(dict):
    """The final estimates received, by (tick, sensor 0-based); which roles hold `ready` (a sensor without
    it resynchronises and sends none); and whether the plant's token went lately."""

    def __init__(self, ready: set[str]) -> None:
        super().__init__()
        self.ready = ready
        self.plant_gone = False

    def plant_went(self) -> None:
        self.plant_gone = True


def _wait_final(rt: RoleRuntime, sc: Scenario, t: int, sensor: int, finals: Finals, alive: set[str], on_message,
                timeout: float) -> bool:
    """Until sensor's (0-based) final estimate for tick t is here or the sensor is gone; True if the sensor
    was resynchronising meanwhile (no `ready` token: its final for t will not come).

    Realtime: a resynchronising sensor is not waited for.  Lock-step: it is, until it holds `ready`
    again (a restart takes a second or two; not waiting would let the center race on open loop while
    nothing paces it), for RESYNC_WAIT_S at most; and a watchdog during which the plant's token went
    (frozen, or reconnecting) starts over, up to LOCKSTEP_RESTARTS times: the estimate waits for
    y(t), and y(t) for the plant."""
    role = role_name("sensor", sensor + 1)
    realtime = rt.clock.realtime
    unready: list[float] = []   # when it was first seen resynchronising

    def done() -> bool:
        if (t, sensor) in finals or role not in alive:
            return True
        if role not in finals.ready:
            if not unready:
                unready.append(time.monotonic())
            return realtime or time.monotonic() - unready[0] > RESYNC_WAIT_S
        return bool(unready)   # resynchronised meanwhile: it starts from a later tick

    for _ in range(1 if realtime else LOCKSTEP_RESTARTS + 1):
        finals.plant_gone = False
        if wait_until(rt, done, on_message, timeout, recover=lambda: [rt.keys.est(sensor + 1, t, sc.L)]) \
                or not (finals.plant_gone or rt.node.is_parked(role)):   # (the plant or this sensor frozen: again)
            break
    return bool(unready) and (t, sensor) not in finals


def _missed(mode: str) -> bool:
    """s(t) alive but its estimate did not come (late, or lost): the modes reported on change only."""
    return mode.startswith("sensor ") and any(f" {why}" in mode for why in ("late", "lost", "resynchronising"))


def _fail_over(rt: RoleRuntime, law: CenterLaw, sc: Scenario, t: int, s: int, finals: Finals, alive: set[str],
               backup: int, on_message, timeout) -> tuple[np.ndarray | None, int, str]:
    """s(t) is gone: the backup takes over for the rest of the stage (model/failover.py)."""
    live = live_sensors(sc, alive)
    if backup in live and backup != s:
        # the backup (s_next of the last tick) sent its final estimate for this very tick
        _wait_final(rt, sc, t, backup, finals, alive, on_message, timeout())
        if finals.get((t, backup)) is not None:
            law.reassign(backup, t)
            rt.counters.failovers += 1
            rt.event(t, f"failover: sensor {s + 1} is gone; reading sensor {backup + 1}", "WARN")
            return finals.pop((t, backup)), backup, f"failover from sensor {s + 1} to {backup + 1}"
    nxt = backup_sensor(sc, int(law.state.eta[0]), s, live)
    if nxt is not None:
        law.reassign(nxt, t + 1)   # its estimate comes from the next tick on
    rt.counters.open_loop += 1
    rt.event(t, f"open loop: no estimate from sensor {s + 1} (gone); predicting open loop"
             + (f", reading sensor {nxt + 1} next" if nxt is not None else ", no live sensor"), "WARN")
    return None, s, "open loop" + (f", then sensor {nxt + 1}" if nxt is not None else ", no live sensor")


def _telemetry(rt: RoleRuntime, sc: Scenario, t: int, eta: int, xhat_s: np.ndarray, d) -> None:
    tel = rt.telemetry
    if not tel.enabled:
        tel.end_tick()
        return
    target = min(eta + 1, sc.n_stages)
    tel.points(entities.XHAT_S, t, xhat_s)
    tel.points(entities.R, t, d.r[0])
    if np.isfinite(d.chi[0]):   # (an uncertified tick has no controlled ball)
        tel.ellipse(entities.CONTROLLED_BALL, t, xhat_s, float(d.chi[0]))
    tel.scalar(entities.bound("f"), t, d.f[0])
    tel.scalar(entities.bound("g"), t, d.phi[0] + np.linalg.norm(d.r[0] - sc.ball_centers[target]))
    tel.scalar(entities.bound("chi"), t, float(d.chi[0]))
    tel.scalar(entities.bound("phi"), t, d.phi[0])
    tel.scalar(entities.bound("target_radius"), t, sc.ball_radii[target])
    cause = int(d.cause[0])
    if cause != NO_SWITCH:
        tel.text(entities.EVENTS, t, f"switch to stage {eta + 1} by {CAUSES[cause]} (f = {d.f[0]:.4g})")
    tel.end_tick()
