"""Tests wait for what they name, with a deadline, never for a fixed sleep."""

from __future__ import annotations

import time
from collections.abc import Callable


def until(condition: Callable[[], object], timeout: float = 10.0, every: float = 0.005) -> bool:
    """Poll condition() until it holds (True) or timeout seconds pass (False)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(every)
    return True


def delivered(put: Callable[[bytes], None], get: Callable[[float], object], timeout: float = 10.0) -> bool:
    """A subscription in place end to end: put(payload) numbered probes until get() receives one, then take every
    later probe too (a link is FIFO, and the probes that arrive are all those from the first that did), so what
    the test sends next is not lost to a declaration still on its way, nor preceded by a stray probe."""
    deadline, sent = time.monotonic() + timeout, 0
    while time.monotonic() < deadline:
        put(str(sent).encode())
        sent += 1
        last = _probe(get(0.05))
        if last is not None:
            while last < sent - 1 and time.monotonic() < deadline:
                last = max(last, _probe(get(0.5)) or -1)
            return last == sent - 1
    return False


def _probe(item: object) -> int | None:
    """The number of a probe get() returned ((key, payload)); None for nothing, or anything else (a token's change)."""
    try:
        return int(item[1])   # type: ignore[index]
    except (TypeError, ValueError, IndexError):
        return None


def next_item(get: Callable[[float], object], timeout: float = 5.0) -> object:
    """The next item get() returns within timeout, past any spurious wake-up (None with nothing new)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        item = get(left)
        if item is not None:
            return item
    return None
