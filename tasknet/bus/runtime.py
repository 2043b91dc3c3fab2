"""What every role process shares: its session, codec, inbound links and outgoing impairment, and what it
keeps (records, events, telemetry).

A role's main loop stays a transcription of its algorithm box; this module holds the transport: receiving
(decoding with drop counting, the express lane, waits with a deadline), sending, the start-up handshake and an
orderly shutdown that keeps every record.  Beside it, each in its own module: the counters (bus/counters.py),
the health reports (bus/health.py), the peers' tokens (bus/tokens.py) and the launcher's control actions
(bus/control_actions.py).
"""

from __future__ import annotations

import json
import logging
import os
import time
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from tasknet.bus import codec, entities
from tasknet.bus.clock import Clock
from tasknet.bus.codec import BadMessage, Codec, Message
from tasknet.bus.control_actions import ControlActions
from tasknet.bus.counters import Counters
from tasknet.bus.health import Health
from tasknet.bus.hold import Hold
from tasknet.bus.impair import Impairment
from tasknet.bus.keys import Keys
from tasknet.bus.links import HOSTS_ENV, InboundLinks, read_host_rules
from tasknet.bus.records import RecordWriter
from tasknet.bus.recovery import AskDelay
from tasknet.bus.session import WAKE, BusNode, Handshake, StopFlag, hello_period_max, lease_ms
from tasknet.bus.telemetry import RelayedTelemetry, Rows, Telemetry
from tasknet.bus.tokens import Tokens
from tasknet.model import loss
from tasknet.model.plan import EMPTY, FaultPlan
from tasknet.model.schedule import own_losses_of
from tasknet.model.system import Scenario

__all__ = ["Counters", "RoleOptions", "RoleRuntime", "log_event", "scenario_codec", "start_timeout", "wait_for",
           "wait_until"]

DROP_LOG_EVERY = 100
EXIT_DEADLINE = 3
EXIT_KILLED_AS_SCRIPTED = 9   # a sensor that stopped itself at its scripted kill for good (I29)
IDLE_POLL_S = 0.5   # the longest sleep in wait_until: a safety net, every wake-up has its own cause
EXPRESS_S = 0.25    # the longest an express lane waits (RoleRuntime.take_expected) before wait_until takes over
RESUBSCRIBE_AFTER = 5   # lock-step waits in a row that only asking again ended: declare the subscriptions anew


@dataclass
class RoleOptions:
    run_id: str
    connect: list[str]
    mode: str = "client"
    listen: list[str] | None = None
    links_only: bool = False       # graph topology: links only to `connect` (deploy/launch/topology.py)
    rerun_url: str | None = None
    records: Path | None = None
    deadline_s: float = 10.0     # lock-step watchdog per wait
    grace_s: float = 15.0        # lock-step: a peer's token going is waited out this long (a freeze: launch/freezes.py)
    run: int = 0
    seed: int | None = None
    period_s: float | None = None  # realtime mode: the plant's tick period; None: lock-step
    rejoin: bool = False           # a restarted sensor: resynchronise with the running cluster
    bound: str = "theorem"         # center: the bound behind f(t), "theorem" (eq. 6) or "tight"
    credentials: Path | None = None   # the run's credentials folder (bus/security.py); None: insecure
    link_roles: frozenset[str] | None = None   # graph: the only roles it links with (deploy/launch/topology.py)
    relay_telemetry: bool = False  # a sensor's Rerun rows go to the launcher over the bus (bus/telemetry.py)
    plan: FaultPlan = EMPTY        # the run's scripted faults as each role applies them, by step (model/plan.py)
    hold_at: int | None = None     # lock-step: the run holds at this tick until go (bus/hold.py; --hold-at)
    rejoin_at: int | None = None   # a sensor restarted (or resumed) at a hold: it rejoins at this tick, as scripted
    left_out: Mapping[int, int | None] = field(default_factory=dict)   # ... and these neighbours (1-based) were
    #   down there by live faults, each until the tick it is back at (None: not known yet; it is told, ctl back)


START_TIMEOUT_S = 120.0
START_S_PER_SENSOR = 0.5   # large clusters: 300 interpreters start on 2 cores in about two minutes


def start_timeout(n_sensors: int) -> float:
    """How long any process waits for tick 0 (and the launcher for the run to reach it)."""
    return max(START_TIMEOUT_S, START_S_PER_SENSOR * n_sensors)


def scenario_codec(keys: Keys, sc: Scenario) -> Codec:
    return Codec(keys, sc.n, sc.p, [int(m) for m in sc.output_dims], sc.horizon, sc.L, sc.n_stages)


class RoleRuntime:
    def __init__(self, sc: Scenario, opts: RoleOptions, role: str, send_properties: bool = False) -> None:
        self.sc = sc
        self.opts = opts
        self.role = role
        self.log = logging.getLogger(f"tasknet.{role}")
        self.stop = StopFlag()
        self.keys = Keys(opts.run_id)
        self.node = BusNode(self.keys, role, mode=opts.mode, connect=opts.connect, listen=opts.listen or (),
                         links_only=opts.links_only, lease=lease_ms(sc.n_sensors), credentials=opts.credentials,
                         link_roles=opts.link_roles, stopped=self.stop.is_set)
        self.stop.wakers.append(self.node.mailbox.wake)
        # lock-step: a frozen peer is waited for (its going parked for the grace) unless the launcher says it is gone;
        # realtime: a frozen peer costs ticks, and is left out at once
        self.node.goings.peer_grace_s = opts.grace_s if opts.period_s is None else 0.0
        self.node.goings.continued_at = lambda: self.stop.continued_at
        self.node.serve(self.keys.outputs(role))
        self.codec = scenario_codec(self.keys, sc)
        self.counters = Counters()
        self.count_iterate = self.counters.iterate_from   # the iterates it received, per sender
        directory = opts.records / role.replace("/", "-") if opts.records else None
        self.records = RecordWriter(directory) if directory else None
        self.events = RecordWriter(directory / "events", batch_rows=1) if directory else None
        if opts.relay_telemetry:
            tel_key = self.keys.tel(role)
            self.telemetry: Rows = RelayedTelemetry(lambda payload: self.node.put(tel_key, payload), role)
        else:
            self.telemetry = Telemetry(opts.rerun_url, opts.run_id, send_properties=send_properties)
        self.handshake: Handshake | None = None
        self.clock = Clock(opts.period_s, opts.deadline_s)
        # stable seeds (str hashes change per process); a loss loses the same messages each run as the engine's
        # (model/loss.py, I27)
        self.seed = seed = sc.seed if opts.seed is None else opts.seed   # the run's (--seed, else the scenario's)
        self.impairment = Impairment(self.node.put, seed=zlib.crc32(f"{seed}/{role}".encode()),
                                     null_messages=opts.period_s is None, salt=loss.salt(seed, opts.run, role, "out"))
        if opts.plan.own_losses:   # what this node sends is lost from the scripted steps on, as in the engine (I30)
            self.impairment.script(own_losses_of(list(opts.plan.own_losses), role))
        # the links into this node: emulated hosts' delays and live edge faults (bus/links.py)
        self.links = InboundLinks(zlib.crc32(f"{seed}/{role}/in".encode()), null_messages=opts.period_s is None,
                                  base=read_host_rules(os.environ.get(HOSTS_ENV), role),
                                  salt=loss.salt(seed, opts.run, role, "in"))
        self.tokens = Tokens(self.node, self.keys, role, self.links, self.log)
        self.hold = Hold(opts.hold_at, lockstep=opts.period_s is None)
        self.health = Health(self.node, self.keys, role, sc.n_sensors, self.counters, self.impairment, self.links,
                             self.hold)
        self.control = ControlActions(self.links, self.impairment, self.node, self.tokens, self._note, self.hold)
        self.tick = -1
        self.ask_delay = AskDelay()   # lock-step: when a wait asks again for what it misses (bus/recovery.py)
        self._asked_waits = 0         # lock-step waits in a row that ended only by asking (note_asked)
        self.node.subscribe(self.keys.ctl(role))
        self.node.token(self.keys.alive(role))

    # ------------------------------------------------------------ messages

    def send(self, key: str, payload: bytes, lossy: tuple | None = None) -> None:
        """Publish through this node's impairment; lossy: (kind, t, i, l) if a loss fault may lose it."""
        self.impairment.send(key, payload, lossy)
        self.counters.sent += 1

    def send_all(self, messages: Iterable[tuple[str, bytes, tuple | None]]) -> None:
        """send() of each (key, payload, lossy); without an impairment straight to the session (the plant's
        y_i(t) for every sensor, each tick)."""
        impairment = self.impairment
        if impairment.active or impairment.pending:
            for key, payload, lossy in messages:
                self.send(key, payload, lossy)
            return
        put, sent = self.node.put, 0
        for key, payload, _ in messages:
            put(key, payload)
            sent += 1
        self.counters.sent += sent

    # -- what a role needs of its session, and nothing more (bus/session.BusNode holds the rest) ---------------
    def subscribe(self, pattern: str) -> None:
        self.node.subscribe(pattern)

    def watch(self, pattern: str, on_change: Callable[[str, bool], None]) -> None:
        """Liveliness tokens under `pattern`: on_change(key, alive) as they come and go."""
        self.node.watch(pattern, on_change)

    def ask(self, selector: str) -> None:
        """Ask the senders again for what `selector` names (their recent puts, bus/recovery.py)."""
        self.node.ask(selector)

    def answer(self, key: str, payload_of: Callable[[], bytes]) -> None:
        """Answer a query on `key` with payload_of() (a value that changes: asked when asked)."""
        self.node.answer(key, payload_of)

    def keep(self, key_prefix: str) -> None:
        """Every put under `key_prefix` kept for whoever asks later (not only the recent ones)."""
        self.node.recent.pin(key_prefix)

    def put_now(self, key: str, payload: bytes) -> None:
        """A put that no impairment delays or loses (a role's own bookkeeping, not the emulated network's)."""
        self.node.put(key, payload)

    @property
    def freezes(self) -> int:
        """How often this process found itself frozen (what it was sent meanwhile may be lost)."""
        return self.node.goings.freezes

    def waiting_out(self, role: str) -> bool:
        """Whether a going of `role`'s tokens is being waited out (a freeze, maybe)."""
        return self.node.goings.is_parked(role)

    def event(self, t: int, text: str, level: str = "INFO") -> None:
        log_event(self.log, self.events, self.telemetry, self.role, t, text, level)

    def _note(self, text: str, level: str = "INFO") -> None:
        self.event(self.tick, text, level)

    def heartbeat(self) -> None:
        """At every wake-up: the health report, if one is due (bus/health.py)."""
        self.health.beat(self.tick)

    def receive(self, timeout: float, need: int = 1) -> Message | None:
        """The next valid message, or None on timeout; invalid ones are counted, logged and dropped.

        need: how many messages the caller still waits for, at least (it sleeps until they came)."""
        links = self.links
        if links.holding:   # delayed on an impaired link (bus/links.py)
            held = links.due()
            if held is not None:
                return self._counted(held)
            item = self.node.get(links.wait_s(timeout), 1)
            if item is None:
                return self._counted(links.due())
        else:
            item = self.node.get(timeout, need)
            if item is None:
                return None
        key, payload = item
        if key == WAKE:
            return None
        self.counters.received += 1
        return self.admit(key, payload)

    def admit(self, key: str, payload: bytes) -> Message | None:
        """A received sample as the role sees it: decoded (invalid ones counted, logged and dropped), hellos
        and run control applied here, then through its inbound link (bus/links.py)."""
        try:
            msg = self.codec.decode(key, payload)
        except BadMessage as exc:
            self.counters.dropped_invalid += 1
            if self.counters.dropped_invalid % DROP_LOG_EVERY == 1:
                self.log.warning("dropped invalid message on %s: %s (%d dropped so far)", key[-60:], exc,
                                 self.counters.dropped_invalid)
            return None
        if msg.hello:
            if self.handshake is not None:
                self.handshake.heard(msg.body["role"])
            return None
        if msg.kind == "ctl":
            self.control.apply(msg.body)
            return None
        return self._counted(self.links.admit(msg))

    def express(self) -> bool:
        """Whether a wait may take what it expects by the express lane (take_expected): no link rule to apply,
        no token going parked, the handshake over.  Lock-step and realtime alike: the lane waits no longer
        than the wait's own deadline, and what comes after it takes the general path (late, counted)."""
        links, node = self.links, self.node
        return not (links.holding or links.faults or links.base or node.parked()
                    or (self.handshake is not None and not self.handshake.released))

    def take_expected(self, want: dict[str, object], need: int, timeout: float) -> list[tuple[str, bytes]]:
        """Up to `need` of the samples a wait expects, keyed by `want`, taken straight from the mailbox while they
        are the next ones there, for at most EXPRESS_S and the wait's `timeout` (bus/session.BusNode.take_expected);
        the wait's own loop (wait_until) takes the rest and everything else.  In a healthy tick this is every
        sample a sensor waits for, without the general path's decoding by kind and its deadline bookkeeping."""
        started = time.monotonic()
        taken = self.node.take_expected(want, need, max(0.0, min(EXPRESS_S, self.due_in(), timeout)))
        self.counters.received += len(taken)
        if len(taken) == need:   # what wait_until notes of a wait that ended in what it waited for
            self.ask_delay.waited(time.monotonic() - started)
        self.heartbeat()
        return taken

    def expect(self, want: dict[str, object], need: int, on_message: Callable[[Message], None],
               timeout: float) -> None:
        """Before a wait of `timeout` seconds: what it expects, by the express lane if it is open, through admit()
        to on_message (y(t) of a sensor, u(t) of the plant); whatever is still missing is the wait's."""
        if self.express():
            for key, payload in self.take_expected(want, need, timeout):
                msg = self.admit(key, payload)
                if msg is not None:
                    on_message(msg)

    def note_asked(self, asked: bool) -> None:
        """A lock-step wait ended, by asking again or not: one that keeps ending so only gets its inputs as replies
        (its subscriptions do not reach their publishers any more), so it declares them anew."""
        self._asked_waits = self._asked_waits + 1 if asked else 0
        if self._asked_waits >= RESUBSCRIBE_AFTER:
            self._asked_waits = 0
            self.node.resubscribe()
            self.log.info("%s: %d waits in a row ended only by asking again: subscriptions declared anew",
                          self.role, RESUBSCRIBE_AFTER)

    def _counted(self, msg: Message | None) -> Message | None:
        if msg is not None and msg.lost:
            self.counters.lost += 1
        return msg

    def stopped(self, why: str) -> int:
        """Exit code when a wait ended early: 0 if a signal asked us to stop, 3 if a deadline passed."""
        if self.stop.is_set():
            self.log.info("%s: stopped by signal (%s)", self.role, why)
            return 0
        self.log.error("%s: %s within the deadline", self.role, why)
        return EXIT_DEADLINE

    def release(self) -> None:
        """Tick 0 has come: stop the hellos and let telemetry connect (it waited to spare start-up CPU)."""
        if self.handshake is not None:
            self.handshake.released = True
        self.health.soon()
        self.telemetry.go.set()

    def start_handshake(self, hello_keys: Iterable[str], expect: Iterable[str]) -> None:
        self.handshake = Handshake(self.node, list(hello_keys), set(expect), codec.hello(self.role),
                                   hello_period_max(self.sc.n_sensors))

    def due_in(self) -> float:
        """Seconds until this process must act with no message: a hello, or its health report."""
        health = self.health.due_in()
        return min(health, self.handshake.due_in()) if self.handshake is not None else health

    # ------------------------------------------------------------ records

    def at_hold(self) -> None:
        """This node waits at the run's hold (its tick is the hold's, or later: a late hold): everything it has
        written out, and said at once, so the launcher applies faults to a quiet cluster."""
        self.keep_now()
        self.health.show(at_hold=self.tick)
        self.health.now(self.tick)

    def keep_now(self) -> None:
        """Write out what is buffered: its records and its Rerun rows (a held run has everything up to its hold, and
        a process killed at a hold loses nothing)."""
        if self.records is not None:
            self.records.flush()
        self.telemetry.send_now()

    def record(self, row: dict) -> None:
        if self.records is not None:
            self.records.append(row)

    def close(self) -> None:
        """Keep everything: records, counters, telemetry; then leave Zenoh in the safe order."""
        try:
            in_flight = self.impairment.close()
            self.counters.impaired_lost += self.impairment.dropped
            if in_flight:
                self.log.info("%s: %d delayed messages still in flight at exit", self.role, in_flight)
            self.counters.recovered = self.node.recovered
            self.counters.recovered_spare = self.node.recovered_spare
            self.counters.resubscribed = self.node.resubscribed
            if self.records is not None:
                self.records.close()
                self.events.close()
                (self.records.directory / "counters.json").write_text(json.dumps(self.counters.as_dict()))
            self.telemetry.close()
        finally:
            self.node.close()


def log_event(log: logging.Logger, events: RecordWriter | None, telemetry: Rows, node: str, t: int, text: str,
              level: str = "INFO", action: str | None = None, target: str | None = None) -> None:
    """A fault or a reaction to one: logged, in the node's event records and on the Rerun text log `events`.

    action / target: set for a fault the launcher applied (kill, pause, ... of node `target`)."""
    (log.warning if level == "WARN" else log.info)("%s: t=%d %s", node, t, text)
    if events is not None:
        events.append({"t": int(t), "wall": time.time(), "node": node, "level": level, "text": text,
                       "action": action or "", "target": target or ""})
    telemetry.text(entities.EVENTS, max(int(t), 0), f"{node}: {text}", level)


def wait_for(rt: RoleRuntime, pending: Callable[[], int], interrupted: Callable[[], bool],
             on_message: Callable[[Message], None], timeout: float,
             recover: Callable[[], Iterable[str]] | None = None) -> bool:
    """wait_until for a countable set of messages: pending() says how many are still to come (0: done);
    interrupted() ends the wait early too.  pending() is counted once per wake-up (it also arms it)."""
    countdown = _Countdown(pending, interrupted)
    return wait_until(rt, countdown.done, on_message, timeout, need=countdown.need, recover=recover)


class _Countdown:
    """wait_for's condition: pending() counted once per wake-up, its last count what the wait still needs."""

    def __init__(self, pending: Callable[[], int], interrupted: Callable[[], bool]) -> None:
        self.pending, self.interrupted, self.left = pending, interrupted, 1

    def done(self) -> bool:
        self.left = self.pending()
        return self.left == 0 or self.interrupted()

    def need(self) -> int:
        return self.left


def wait_until(rt: RoleRuntime, done: Callable[[], bool], on_message: Callable[[Message], None],
               timeout: float, need: Callable[[], int] | None = None,
               recover: Callable[[], Iterable[str]] | None = None) -> bool:
    """Pump messages into on_message until done() or the deadline; False on timeout or stop.

    need(): how many more messages must come at least before done() can hold, so the loop sleeps
    until then (bus/session.Mailbox); it must never count more than will come (default 1).  With
    nothing to receive it sleeps until its next hello or health report is due (N idle processes on
    2 cores: each wake-up counts), and a signal wakes it at once.

    recover(): in lock-step, the keys still missing; asked again from their senders after the node's
    ask delay, and as often again (bus/recovery.AskDelay).  Time this process spent frozen, and time
    the run spent at a hold (bus/hold.py), does not count against a lock-step deadline."""
    now = started = time.monotonic()
    deadline = now + timeout
    lockstep = not rt.clock.realtime
    ask_every = rt.ask_delay.seconds()
    ask_at = now + ask_every if recover is not None and lockstep else float("inf")
    asked = False
    rt.heartbeat()
    stopped, node = rt.stop.is_set, rt.node
    goings = node.goings
    queued = node.mailbox.samples
    hold, shown = rt.hold, False   # (looked at only when idle: a held run is idle, a running one is not)
    while not done():
        if stopped():
            return False
        now = time.monotonic()
        if lockstep and goings.frozen_s:
            deadline += goings.pop_frozen()
        if now >= ask_at:
            for selector in recover():
                rt.node.ask(selector)
                asked = True
            ask_at = now + ask_every
        left = deadline - now
        if left <= 0:
            if hold.at is None:
                return False
            deadline, left = now + timeout, timeout   # (lock-step, held: waited for; its wait starts over)
        msg = rt.receive(max(0.0, min(left, rt.due_in(), IDLE_POLL_S, ask_at - now)),
                         need() if need is not None else 1)
        if msg is None and hold.at is not None:
            deadline = max(deadline, time.monotonic() + timeout)   # (go finds the whole wait still to come)
            if not shown and rt.tick >= hold.at:   # waiting at the hold: quiet
                rt.at_hold()
                shown = True
        while msg is not None:
            on_message(msg)
            # a wake-up often finds several (it waits for `need`): take them without the round above
            if not queued or done():
                break
            msg = rt.receive(0.0)
        if rt.handshake is not None and not rt.handshake.released:
            rt.handshake.tick()
        rt.heartbeat()
    if recover is not None:
        if not asked:   # (a wait an ask ended says nothing of the usual wait: fed in, it grew 25 % a tick to 5 s)
            rt.ask_delay.waited(time.monotonic() - started)
        rt.note_asked(asked)
    return True
