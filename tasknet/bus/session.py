"""Zenoh sessions: config, lifecycle, one inbox per process, liveliness, and the start-up handshake.

Lifecycle rules (measured; docs/architecture.md, "Start-up and shutdown"):
signal handlers only set an Event; subscriber callbacks only append to one
queue; on the way out subscribers are undeclared first (so nothing blocks),
the last puts get DRAIN_S to leave, then tokens go, then the session is
closed.  Processes are fresh interpreters, never forked after a session is
open.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from pathlib import Path

# Zenoh's receive, accept and network work handed over to its app runtime: fewer threads and thread
# wake-ups per message (lock-step messages arrive one at a time); measured on the paper cluster in one
# sitting: 94-101 ticks/s against 80 with tx handed over too.  tx keeps its own runtime: the direct
# callbacks wait for the GIL on the receiving thread, and keep-alives must not wait with them (with tx
# handed over, one `make demo` saw a sensor's 1 s lease lapse while 32 processes imported rerun).
# Alternated afterwards: 70 (this) against 66 (tx handed over) and 60 (defaults) ticks/s.
# Read by Zenoh when the first session opens.
ZENOH_RUNTIME = "(rx:(handover:app),acc:(handover:app),net:(handover:app))"
os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)

import zenoh  # noqa: E402

from tasknet.bus.goings import FROZEN_S, Goings  # noqa: E402
from tasknet.bus.keys import Keys  # noqa: E402
from tasknet.bus.recovery import RECOVER_QUERY_TIMEOUT_S, Recent  # noqa: E402
from tasknet.bus.security import SCHEME, Credentials  # noqa: E402

log = logging.getLogger("tasknet.bus")

LEASE_MS = 1000       # a frozen node's token vanishes in ~1 s (default lease: 10 s)
ROUTER_LEASE_MS = 10_000   # the router's own: its death is seen by the launcher at once, not by its silence
LEASE_MS_PER_SENSOR = 20   # large clusters: 300 processes on 2 slow cores missed 1 s, and at times 3 s, keep-alives


def lease_ms(n_sensors: int) -> int:
    """A node's lease: 1 s up to 50 sensors, then 20 ms per sensor (6 s at N = 300)."""
    return max(LEASE_MS, LEASE_MS_PER_SENSOR * n_sensors)
KEEP_ALIVE = 4
HELLO_PERIOD_S = 0.05      # first hello period; it doubles up to hello_period_max(N)
HELLO_PERIOD_MAX_S = 0.4
HELLO_S_PER_SENSOR = 0.005   # large clusters: N processes each saying hello on 2 cores cost more than start-up


def hello_period_max(n_sensors: int) -> float:
    """The longest wait between two hellos: 0.4 s up to 80 sensors, then 5 ms per sensor (1.5 s at N = 300)."""
    return max(HELLO_PERIOD_MAX_S, HELLO_S_PER_SENSOR * n_sensors)
CONNECT_TIMEOUT_MS = 60_000
ACCEPT_PENDING = 1000
ACCEPT_TIMEOUT_MS = 30_000
DRAIN_S = 0.1   # on the way out, the last puts get this long to leave before the tokens go
WAKE = ""   # inbox key of a membership change: wakes the main loop so it re-checks what it waits for
ASKED_MAX = 10_000


def zenoh_config(mode: str, listen: Iterable[str] = (), connect: Iterable[str] = (),
                 links_only: bool = False, patient: bool = False, lease: int | None = None,
                 credentials: Credentials | None = None) -> zenoh.Config:
    """Loopback endpoints only, multicast scouting off, short lease so a frozen node is noticed.

    links_only: no gossip either, so a peer links only to `connect` and to whoever connects to it
    (the graph topology, deploy/launch/topology.py).  patient: a client keeps trying to connect for
    CONNECT_TIMEOUT_MS (a role joining a run), else it gives up at once (`tasknet status`).
    credentials: login, mutual TLS and access control (bus/security.py); None: an insecure run."""
    listen, connect = list(listen), list(connect)
    conf: dict = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": mode != "client" and not links_only},
                     "delay": 0},
        "transport": {"link": {"tx": {"lease": lease or (ROUTER_LEASE_MS if mode == "router" else LEASE_MS),
                                      "keep_alive": KEEP_ALIVE}}},
    }
    if credentials is not None and credentials.tls and mode == "peer" and not listen:
        listen = [f"{SCHEME}/127.0.0.1:0"]   # a peer listens anyway (default: TCP on every interface)
    if listen:
        conf["listen"] = {"endpoints": listen}
        # a launcher's 300 nodes connect at once on 2 busy cores: let them queue (defaults: 100 pending, 10 s)
        conf["transport"]["unicast"] = {"accept_pending": ACCEPT_PENDING, "accept_timeout": ACCEPT_TIMEOUT_MS}
    if connect:
        # retried every 0.1-1 s: peers start in any order, and 300 clients starting at once keep a router
        # busy for seconds (a client otherwise gives up at the first refusal)
        conf["connect"] = {"endpoints": connect,
                           "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}}
        if mode == "client" and patient:
            conf["connect"]["timeout_ms"] = CONNECT_TIMEOUT_MS
    if credentials is not None:
        credentials.apply(conf, mode, accepts_links=mode != "client")
    return zenoh.Config.from_json5(json.dumps(conf))


class OpenInterrupted(Exception):
    """SIGINT or SIGTERM came while a session was still opening (a connect that cannot succeed yet)."""


def open_session(conf: zenoh.Config, stopped: Callable[[], bool] | None = None) -> zenoh.Session:
    """zenoh.open, waited for in slices so that SIGINT / SIGTERM end the wait (OpenInterrupted): the open
    blocks in native code, where no Python signal handler runs.  The open itself cannot be cancelled; its
    thread is a daemon, and the caller leaves with os._exit."""
    done: list = []

    def opener() -> None:
        try:
            done.append(zenoh.open(conf))
        except BaseException as exc:   # (handed to the caller's thread)
            done.append(exc)

    thread = threading.Thread(target=opener, name="zenoh-open", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(0.1)
        if stopped is not None and stopped() and not done:
            raise OpenInterrupted("stopped while its session was opening")
    if isinstance(done[0], BaseException):
        raise done[0]
    return done[0]


class StopFlag:
    """Set by SIGTERM / SIGINT; the main loop watches it (handlers do nothing else).

    No lock is taken in the handler: a signal that comes while the main thread is inside the first
    handler's lock runs the handler again there, and a second acquire deadlocks.  (With a
    threading.Event, a router killed with its launcher was found stuck for good in three nested
    Event.set() calls.)  SimpleQueue.put may be called from a signal handler."""

    def __init__(self, install: bool = True) -> None:
        self._set = False
        self._wake: queue.SimpleQueue[None] = queue.SimpleQueue()
        self.is_set: Callable[[], bool] = self._is_set   # (an attribute: a caller may put its own condition)
        self.signal: int | None = None
        self.wakers: list[Callable[[], None]] = []   # called in the handler: a sleeping main loop wakes at once
        self.continued_at = -1e9   # when SIGCONT last came: this process was paused (`tasknet pause`)
        self.on_continue: list[Callable[[], None]] = []
        if install:
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, self._handle)
            signal.signal(signal.SIGCONT, self._continued)

    def _is_set(self) -> bool:
        return self._set

    def set(self) -> None:
        self._set = True
        self._wake.put(None)

    def wait(self, timeout: float) -> bool:
        """Sleep until set or `timeout` seconds have passed; whether it is set."""
        if not self._set:
            try:
                self._wake.get(timeout=timeout)
            except queue.Empty:
                pass
        return self._set

    def _handle(self, signum: int, _frame: object) -> None:
        self.signal = signum
        self.set()
        for wake in self.wakers:
            wake()

    def _continued(self, _signum: int, _frame: object) -> None:
        self.continued_at = time.monotonic()
        for hook in self.on_continue + self.wakers:
            hook()


class Mailbox:
    """A process's received samples, in arrival order, and a wake-up armed for a number of them.

    Zenoh calls `deliver` (data) or `alert` (liveliness) on its receiving thread.  The main loop
    sleeps in `take(timeout, need)` until `need` more samples have come (or a liveliness change, or
    the timeout): a sensor that waits for its three neighbours' iterates wakes once, not three
    times (in lock-step every message arrives alone, and each wake-up is a thread switch).  `need`
    must not exceed the samples that will come before the caller's wait can end; if it does, the
    caller wakes at its timeout instead (wait_until wakes at least every 0.5 s).  A wake-up may be
    spurious (take returns None with nothing new): callers loop anyway.
    """

    def __init__(self) -> None:
        self.samples: deque[zenoh.Sample] = deque()
        self._wake: queue.SimpleQueue[None] = queue.SimpleQueue()
        self._need = 1

    def deliver(self, sample: zenoh.Sample) -> None:
        self.samples.append(sample)
        self._need -= 1
        if self._need == 0:
            self._wake.put(None)

    def alert(self, sample: zenoh.Sample) -> None:
        self.samples.append(_Token(sample))
        if self._need > 0:
            self._need = 0
            self._wake.put(None)

    def wake(self) -> None:
        """Wake the main loop now (a signal); SimpleQueue.put may be called from a signal handler."""
        self._wake.put(None)

    def take(self, timeout: float, need: int = 1) -> zenoh.Sample | None:
        if not self.samples:
            self._need = max(1, need)
            if not self.samples:   # one came before the wake-up was armed: no sleep
                try:
                    self._wake.get(timeout=timeout)
                except queue.Empty:
                    pass
        return self.samples.popleft() if self.samples else None


class BusNode:
    """One process's Zenoh session: subscriptions feed one mailbox of samples, read by the main loop."""

    def __init__(self, keys: Keys, role: str, mode: str = "client", connect: Iterable[str] = (),
                 listen: Iterable[str] = (), links_only: bool = False, lease: int = LEASE_MS,
                 credentials: Path | None = None, link_roles: Iterable[str] | None = None,
                 stopped: Callable[[], bool] | None = None) -> None:
        self.keys = keys
        self.role = role
        self.goings = Goings(keys, role, lease)   # when a token's going counts (a freeze only costs time)
        listen, connect = list(listen), list(connect)
        creds = Credentials.for_node(credentials, role, mode, [*listen, *connect],
                                     link_roles=link_roles) if credentials else None
        self.session = open_session(zenoh_config(mode, listen=listen, connect=connect, links_only=links_only,
                                                 patient=True, lease=lease, credentials=creds), stopped)
        # every subscriber's samples, data and liveliness, in arrival order, run on Zenoh's receiving
        # thread (indirect=False): no Python thread per subscriber; the main loop reads key and payload
        self.mailbox = Mailbox()
        self._direct = zenoh.handlers.Callback(self.mailbox.deliver, indirect=False)
        self._alert = zenoh.handlers.Callback(self.mailbox.alert, indirect=False)
        # (token key or prefix, whether it is a prefix, on_change)
        self._watchers: list[tuple[str, bool, Callable[[str, bool], None]]] = []
        self._subscribers: list = []
        self._data_subs: dict[str, object] = {}   # pattern -> its data subscriber (resubscribe)
        self.resubscribed = 0
        self._tokens: dict[str, object] = {}
        self._closed = False
        self._last_put = -1e9
        self.block = zenoh.CongestionControl.BLOCK
        self.recent = Recent()          # this node's recent puts, for whoever missed them (bus/recovery.py)
        self._reply = zenoh.handlers.Callback(self._on_reply, indirect=False)
        self.recovered = 0              # samples that came as replies to `ask` and were still missing
        self.recovered_spare = 0        # replies whose original had come meanwhile (dropped, not late)
        self._asked: set[str] = set()   # keys asked for whose original has not come yet

    # ----------------------------------------------------------- wiring

    def subscribe(self, pattern: str) -> None:
        """Deliver every sample matching `pattern` to the inbox."""
        sub = self.session.declare_subscriber(pattern, self._direct)
        self._subscribers.append(sub)
        self._data_subs[pattern] = sub

    def resubscribe(self) -> None:
        """Declare every data subscription anew: after a host's partition and return, a far router was seen not to
        route to some of a node's subscriptions any more (it got its inputs only by asking, bus/runtime.py)."""
        for pattern, old in list(self._data_subs.items()):
            _quietly(old.undeclare)
            self._subscribers.remove(old)
            self.subscribe(pattern)
        self.resubscribed += 1

    def watch(self, pattern: str, on_change: Callable[[str, bool], None]) -> None:
        """Liveliness: on_change(key, alive) for each token matching pattern, current ones included.

        on_change runs in the main loop, from get(), in arrival order with the data: a node's last
        messages before its token went are handled before its going (else a neighbour that sent its
        final iterate and exited could be left out of the round that iterate belongs to)."""
        prefix = pattern.removesuffix("**")
        if "*" in prefix:
            raise ValueError(f"watch pattern {pattern!r} must be one key, or a prefix followed by **")
        self._watchers.append((prefix, prefix != pattern, on_change))
        self._subscribers.append(self.session.liveliness().declare_subscriber(pattern, self._alert, history=True))

    def links(self) -> tuple[str, list[str]]:
        """(this session's Zenoh id, the ids of the peers it has a link to) -- as Zenoh itself says."""
        info = self.session.info
        return str(info.zid()), sorted(str(z) for z in info.peers_zid())

    def token(self, key: str) -> None:
        if key not in self._tokens:
            self._tokens[key] = self.session.liveliness().declare_token(key)

    def untoken(self, key: str) -> None:
        """Withdraw the liveliness token `key` (declared by token())."""
        tok = self._tokens.pop(key, None)
        if tok is not None:
            _quietly(tok.undeclare)

    def serve(self, pattern: str) -> None:
        """Answer queries on `pattern` (this node's output keys) from its recent puts."""
        self._subscribers.append(self.session.declare_queryable(
            pattern, zenoh.handlers.Callback(self.recent.answer, indirect=False)))

    def answer(self, key: str, payload_of: Callable[[], bytes]) -> None:
        """Answer queries on `key` with payload_of() at the time of the query (on a Zenoh thread: it must only
        read what the main loop keeps, e.g. a sensor's newest report number)."""
        def reply(query: zenoh.Query) -> None:
            try:
                query.reply(key, payload_of())
            except zenoh.ZError as exc:   # the asker is gone: nothing to do
                log.debug("reply to %s: %s", key, exc)
        self._subscribers.append(self.session.declare_queryable(key, zenoh.handlers.Callback(reply, indirect=False)))

    def ask(self, selector: str) -> None:
        """Ask the sender of `selector` for it again; replies enter the mailbox like samples."""
        if len(self._asked) > ASKED_MAX:   # asked of nodes that never answered: forget them
            self._asked.clear()
        self._asked.add(selector)
        try:
            self.session.get(selector, self._reply, timeout=RECOVER_QUERY_TIMEOUT_S)
        except zenoh.ZError as exc:   # no link right now: the next ask may find one
            log.debug("ask %s: %s", selector, exc)

    def _on_reply(self, reply: zenoh.Reply) -> None:
        sample = reply.ok
        if sample is not None:
            self.mailbox.deliver(_Replied(sample))

    def put(self, key: str, payload: bytes) -> None:
        # BLOCK: lock-step must not lose messages under load (put's default is DROP)
        self.session.put(key, payload, congestion_control=self.block)
        self.recent.add(key, payload)
        self._last_put = time.monotonic()

    def parked(self) -> bool:
        """A token going waits out a freeze's grace: get() may have to apply it before the next sample."""
        return bool(self.goings.parked)

    def declare_gone(self, role: str) -> None:
        """The launcher saw `role`'s process end (or paused it on purpose): its goings apply now, not after a grace."""
        self.goings.declare_gone(role)
        self.mailbox.wake()

    def get(self, timeout: float, need: int = 1) -> tuple[str, bytes] | None:
        """The next (key, payload); a liveliness change is applied here and comes out as (WAKE, b"").

        need: with nothing received yet, sleep until that many samples have come (Mailbox.take)."""
        goings = self.goings
        if goings.parked:
            timeout = max(0.0, min(timeout, goings.first_due() - time.monotonic()))
        sample, now = self._take(timeout, need)
        if goings.parked and goings.apply_due(now):
            if sample is not None:
                self.mailbox.samples.appendleft(sample)
            return WAKE, b""
        if sample is None:
            return None
        key = str(sample.key_expr)
        kind = type(sample)
        if kind is _Token:
            self._asked.discard(key)
            return self._token_changed(key, sample.kind == zenoh.SampleKind.PUT, now)
        if kind is _Replied:
            if key not in self._asked:   # the original came first: this copy is spare, not late
                self.recovered_spare += 1
                return None
            self.recovered += 1
            self._asked.discard(key)
        elif self._asked:
            self._asked.discard(key)
        return key, sample.payload.to_bytes()

    def take_expected(self, want: dict[str, object], need: int, timeout: float) -> list[tuple[str, bytes]]:
        """The express lane of a wait: (key, payload) of the data samples at the head of the mailbox whose keys
        are in `want`, taken in arrival order until `need` came, anything else reached the head (left there
        for get()), or `timeout` passed.  Only while no token going is parked: then get() would do nothing
        to such a sample but read it (the caller checks, RoleRuntime.express)."""
        taken: list[tuple[str, bytes]] = []
        samples = self.mailbox.samples
        deadline = time.monotonic() + timeout
        left = timeout
        while len(taken) < need:
            sample, now = self._take(left, need - len(taken))
            left = max(0.0, deadline - now)
            if sample is None:
                break
            kind = type(sample)
            if kind is _Token or kind is _Replied or (key := str(sample.key_expr)) not in want:
                samples.appendleft(sample)
                break
            if self._asked:   # (as get() does: the original came)
                self._asked.discard(key)
            taken.append((key, sample.payload.to_bytes()))
        return taken

    def _take(self, timeout: float, need: int) -> tuple[zenoh.Sample | None, float]:
        """Mailbox.take, noting a freeze (a wait that overran, or SIGCONT); the sample and the time it returned."""
        entered = time.monotonic()
        sample = self.mailbox.take(timeout, need)
        now = time.monotonic()
        goings = self.goings
        if now - entered - timeout > FROZEN_S or goings.continued_at() > goings.continue_seen:
            goings.was_frozen(entered, now, timeout)
        goings.returned_at = now
        return sample, now

    def _token_changed(self, key: str, alive: bool, now: float) -> tuple[str, bytes]:
        """A liveliness sample: its watcher told, or its going parked (bus/goings.py)."""
        for prefix, is_prefix, on_change in self._watchers:
            if key.startswith(prefix) if is_prefix else key == prefix:
                self.goings.changed(key, alive, on_change, now)
                break
        return WAKE, b""

    # ----------------------------------------------------------- shutdown

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sub in self._subscribers:
            _quietly(sub.undeclare)
        # Zenoh sends declarations at control priority, ahead of queued data (FIFO holds per priority
        # only): without this wait a receiver can see this node's going before its last messages
        left = DRAIN_S - (time.monotonic() - self._last_put)
        if self._tokens and left > 0:
            time.sleep(left)
        for tok in self._tokens.values():
            _quietly(tok.undeclare)
        _quietly(self.session.close)

    def __enter__(self) -> BusNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Token:
    """A liveliness sample (Mailbox.alert): only these are matched against the watchers."""

    __slots__ = ("key_expr", "kind")

    def __init__(self, sample: zenoh.Sample) -> None:
        self.key_expr, self.kind = sample.key_expr, sample.kind


class _Replied:
    """A sample that came as a reply to `BusNode.ask` (the mailbox tells it from the original)."""

    __slots__ = ("key_expr", "payload", "kind")

    def __init__(self, sample: zenoh.Sample) -> None:
        self.key_expr, self.payload, self.kind = sample.key_expr, sample.payload, sample.kind


def _quietly(fn: Callable[[], object]) -> None:
    try:
        fn()
    except Exception as exc:  # closing must go on whatever one entity says
        log.debug("close: %s", exc)


class Handshake:
    """Start-up: publish hellos on every output key until released; declare `ready/<role>` once
    a hello has arrived from every sender this process reads (so no data put is lost at tick 0).
    """

    def __init__(self, node: BusNode, hello_keys: list[str], expect: set[str], payload: bytes,
                 period_max_s: float = HELLO_PERIOD_MAX_S) -> None:
        self.node = node
        self.hello_keys = hello_keys
        self.missing = set(expect)
        self.payload = payload
        self.ready = False
        self.released = False   # set by the role once tick 0 (or start) has arrived
        self._last = 0.0
        self._period = HELLO_PERIOD_S
        self._period_max = period_max_s

    def heard(self, role: str) -> None:
        self.missing.discard(role)
        self._declare_if_complete()

    def _declare_if_complete(self) -> None:
        if not self.missing and not self.ready:
            self.ready = True
            self.node.token(self.node.keys.ready(self.node.role))

    def tick(self) -> None:
        now = time.monotonic()
        if now - self._last >= self._period:
            self._last = now
            self._period = min(2 * self._period, self._period_max)
            for key in self.hello_keys:
                self.node.put(key, self.payload)
        self._declare_if_complete()   # a process that reads no one is ready at once

    def due_in(self) -> float:
        """Seconds until the next hello is due (inf once released)."""
        return float("inf") if self.released else self._last + self._period - time.monotonic()
