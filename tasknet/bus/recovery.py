"""What a node missed across a pause or a reconnect, asked again from its sender.

A put that finds no subscriber is gone (a node frozen past its lease has no
subscriptions at the router until its session comes back; a node that just
reconnected may publish before it has learnt of its subscribers again).
Zenoh's AdvancedPublisher cache needs one fixed key per publisher, and the
wire keys carry the tick (`center/u/<t>`), so each node keeps its recent puts
itself (`Recent`) behind a queryable on its own output keys, and a lock-step
wait that has waited RECOVER_AFTER_S asks the senders for exactly the keys it
still misses (`wait_until(..., recover=...)`, bus/runtime.py).  The replies
enter the mailbox like any sample; one that is not needed any more is a
duplicate and counted as such.
"""

from __future__ import annotations

import logging
from itertools import islice

import zenoh

log = logging.getLogger("tasknet.bus")

RECOVER_AFTER_S = 0.5   # a lock-step wait this long asks again, and as often again (a normal one lasts ms) ...
RECOVER_WAITS = 6       # ... or this many times a usual wait, when the cluster is that slow (N = 300)
RECOVER_AFTER_MAX_S = 5.0
WAIT_EWMA = 0.05
RECOVER_QUERY_TIMEOUT_S = 2.0
KEEP_PUTS = 4096        # per node: the plant's 31 keys a tick for ~130 ticks at N = 30
KEEP_PINNED = 200_000   # per node: puts under a pinned prefix kept whole (the plant's x(t), ~100 B a tick)


class AskDelay:
    """How long a lock-step wait goes before it asks again: RECOVER_AFTER_S, or RECOVER_WAITS times the
    usual wait of this node (an EWMA of the waits that ended in what they waited for), up to
    RECOVER_AFTER_MAX_S.  At N = 300 on 2 cores a tick takes ~0.3-1 s: a fixed 0.5 s asked again for
    nearly every message, every reply a spare copy, and the extra queries slowed the cluster further
    until leases lapsed (docs/performance.md, "N = 300 gets a floor, and fails less in a slow hour")."""

    def __init__(self) -> None:
        self.usual_s = 0.0

    def waited(self, seconds: float) -> None:
        self.usual_s += WAIT_EWMA * (min(seconds, RECOVER_AFTER_MAX_S) - self.usual_s)

    def seconds(self) -> float:
        return min(max(RECOVER_AFTER_S, RECOVER_WAITS * self.usual_s), RECOVER_AFTER_MAX_S)


class Recent:
    """A node's last KEEP_PUTS puts by key (at least; up to twice as many), answered to queries.

    add() runs on the main loop, answer() on a Zenoh thread: no lock, every step is one dict
    operation or one list() of it, each atomic under the GIL (the plant adds 31 keys a tick)."""

    def __init__(self, keep: int = KEEP_PUTS) -> None:
        self.keep = keep
        self._payloads: dict[str, bytes] = {}   # in the order the keys were first put
        self._pinned: dict[str, bytes] = {}     # ... under self.pinned, kept up to KEEP_PINNED
        self.pinned: str | None = None
        self.answered = 0

    def pin(self, prefix: str) -> None:
        """Keep every put under `prefix` for the whole run (up to KEEP_PINNED), not only the recent ones: the
        plant's x(t), which the center's certificate must have for every tick (center/certificate.py)."""
        self.pinned = prefix

    def add(self, key: str, payload: bytes) -> None:
        if self.pinned is not None and key.startswith(self.pinned):
            pinned = self._pinned
            pinned[key] = payload
            if len(pinned) > KEEP_PINNED:
                del pinned[next(iter(pinned))]
            return
        payloads = self._payloads
        payloads[key] = payload
        if len(payloads) >= 2 * self.keep:   # forget the oldest half at once
            for old in list(islice(payloads, len(payloads) - self.keep)):
                del payloads[old]

    def answer(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        if "*" in key or "$" in key:
            wanted = zenoh.KeyExpr(key)
            found = [(k, p) for k, p in list(self._payloads.items()) + list(self._pinned.items())
                     if wanted.intersects(zenoh.KeyExpr(k))]
        else:
            payload = self._payloads.get(key) or self._pinned.get(key)
            found = [] if payload is None else [(key, payload)]
        for k, payload in found:
            try:
                query.reply(k, payload)
                self.answered += 1
            except zenoh.ZError as exc:   # the asker is gone: nothing to do
                log.debug("reply to %s: %s", key, exc)
