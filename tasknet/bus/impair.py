"""Impaired outgoing messages: added delay, jitter and loss (`tasknet delay NODE MS --jitter MS --loss P`).

Delayed messages wait in a queue served by one worker thread, so the role's
loop never blocks on them.  Jitter varies each message's delay but never lets
it overtake an earlier one: a Zenoh link is a TCP stream, which keeps its
order whatever its delay, and receivers rely on that (a later message from a
sender means an earlier one that has not come never will, agents/inbox.py).
The worker is a non-daemon thread joined before the session closes (a
daemon thread inside put() at exit aborts the process).

Loss in the two time modes: in realtime a lost message is simply not sent,
and the receiver's deadline passes without it.  In lock-step there is no
deadline but the watchdog, so a silently lost message would stall its
receivers for the whole watchdog (10 s): instead the sender publishes the
message's null message (bus/codec.lost_msg: its ids, no data) in its place, as
null messages let a conservative discrete-event simulation advance, and the
receiver goes on at once as if the message had missed its deadline.  Only
the emulated network's data can be lost (codec.LOSSY): a send without a
null message (observations, run control) is delayed but never lost.
"""

from __future__ import annotations

import random
import threading
import time
from collections import deque
from collections.abc import Callable

from tasknet.bus.codec import lost_msg
from tasknet.model.loss import is_lost
from tasknet.model.schedule import Sent, lost_as_sent


class Impairment:
    def __init__(self, put: Callable[[str, bytes], None], seed: int = 0, null_messages: bool = False,
                 salt: int = 0) -> None:
        self._put = put
        self.null_messages = null_messages   # lock-step: a lost message is replaced by its null message
        self._rng = random.Random(seed)   # jitter
        self._salt = salt   # which messages a loss loses: by their identity (model/loss.py, I27)
        self.ms = self.jitter_ms = self.loss = 0.0
        self.active = False
        self.scripted: Sent = []  # the node's scripted own losses by step (model/schedule.py, I30)
        self.dropped = 0          # lost on purpose (loss or the schedule), null message or not
        self.delayed = 0
        self._queue: deque[tuple[float, str, bytes]] = deque()   # (due, key, payload), due never decreasing
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    @property
    def pending(self) -> bool:
        """Delayed messages still in flight (a send must queue behind them)."""
        return bool(self._queue)

    def set(self, ms: float, jitter_ms: float, loss: float) -> None:
        self.ms, self.jitter_ms, self.loss = ms, jitter_ms, loss
        self.active = ms > 0 or jitter_ms > 0 or loss > 0 or bool(self.scripted)   # (read on every send)

    def script(self, rules: Sent) -> None:
        """Lose what the schedule says from its steps on, whatever the live impairment (I30)."""
        self.scripted = list(rules)
        self.set(self.ms, self.jitter_ms, self.loss)

    def heal(self) -> None:
        """Back to a perfect link; messages already in flight still arrive when due."""
        self.set(0.0, 0.0, 0.0)

    def send(self, key: str, payload: bytes, lossy: tuple | None = None) -> None:
        """Publish payload on key, impaired.  lossy: the message's identity, codec.lost_msg's arguments
        (kind, t, i, l), if it may be lost; None: it cannot be (observations, run control)."""
        if not self.active and not self._queue:
            self._put(key, payload)
            return
        if lossy is not None and self._loses(lossy):
            self.dropped += 1
            if not self.null_messages:
                return
            payload = lost_msg(*lossy)
        delay_s = max(0.0, self.ms + self._rng.uniform(-self.jitter_ms, self.jitter_ms)) / 1000.0 \
            if self.ms or self.jitter_ms else 0.0
        with self._cv:
            if delay_s == 0 and not self._queue:
                self._put(key, payload)
                return
            # FIFO: due no earlier than the message before it (healed: behind those still in flight)
            due = max(time.monotonic() + delay_s, self._queue[-1][0] if self._queue else 0.0)
            self._queue.append((due, key, payload))
            self.delayed += 1
            if self._thread is None:
                self._thread = threading.Thread(target=self._serve, name="impairment", daemon=False)
                self._thread.start()
            self._cv.notify()

    def _loses(self, lossy: tuple) -> bool:
        return bool(self.scripted) and lost_as_sent(self.scripted, self._salt, *lossy) or \
            bool(self.loss) and is_lost(self._salt, self.loss, *lossy)

    def _serve(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._queue or self._queue[0][0] > time.monotonic()):
                    self._cv.wait(None if not self._queue else max(0.0, self._queue[0][0] - time.monotonic()))
                if self._closed:
                    return
                _, key, payload = self._queue[0]
                self._put(key, payload)   # under the lock: a direct send cannot slip in ahead of it
                self._queue.popleft()

    def close(self) -> int:
        """Stop the worker (joined); returns how many delayed messages were still in flight."""
        with self._cv:
            self._closed = True
            pending = len(self._queue)
            self._queue.clear()
            self._cv.notify()
        if self._thread is not None:
            self._thread.join()
        return pending
