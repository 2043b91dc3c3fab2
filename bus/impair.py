"""Impaired outgoing messages: added delay, jitter and loss (`tasknet delay NODE MS --jitter MS --loss P`).

Delayed messages wait in a heap served by one worker thread, so the role's
loop never blocks on them; with jitter they may overtake each other, as on a
real network.  The worker is a non-daemon thread joined before the session
closes (a daemon thread inside put() at exit aborts the process).
"""

from __future__ import annotations

import heapq
import random
import threading
import time
from collections.abc import Callable


class Impairment:
    def __init__(self, put: Callable[[str, bytes], None], seed: int = 0) -> None:
        self._put = put
        self._rng = random.Random(seed)
        self.ms = self.jitter_ms = self.loss = 0.0
        self.dropped = 0          # lost on purpose (loss)
        self.delayed = 0
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    @property
    def active(self) -> bool:
        return self.ms > 0 or self.jitter_ms > 0 or self.loss > 0

    def set(self, ms: float, jitter_ms: float, loss: float) -> None:
        self.ms, self.jitter_ms, self.loss = ms, jitter_ms, loss

    def heal(self) -> None:
        """Back to a perfect link; messages already in flight still arrive when due."""
        self.set(0.0, 0.0, 0.0)

    def send(self, key: str, payload: bytes) -> None:
        if not self.active:
            self._put(key, payload)
            return
        if self.loss and self._rng.random() < self.loss:
            self.dropped += 1
            return
        delay_s = max(0.0, self.ms + self._rng.uniform(-self.jitter_ms, self.jitter_ms)) / 1000.0
        if delay_s == 0:
            self._put(key, payload)
            return
        with self._cv:
            self._seq += 1
            heapq.heappush(self._heap, (time.monotonic() + delay_s, self._seq, key, payload))
            self.delayed += 1
            if self._thread is None:
                self._thread = threading.Thread(target=self._serve, name="impairment", daemon=False)
                self._thread.start()
            self._cv.notify()

    def _serve(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    self._cv.wait(None if not self._heap else max(0.0, self._heap[0][0] - time.monotonic()))
                if self._closed:
                    return
                _, _, key, payload = heapq.heappop(self._heap)
            self._put(key, payload)

    def close(self) -> int:
        """Stop the worker (joined); returns how many delayed messages were still in flight."""
        with self._cv:
            self._closed = True
            pending = len(self._heap)
            self._heap.clear()
            self._cv.notify()
        if self._thread is not None:
            self._thread.join()
        return pending
