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


def delivered(put: Callable[[], None], get: Callable[[float], object], timeout: float = 10.0) -> bool:
    """A subscription in place end to end: put() a probe again and again until get() receives something (what it
    received is dropped), so what the test sends next is not lost to a declaration still on its way."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        put()
        if get(0.05) is not None:
            while get(0.05) is not None:   # (the other probes in flight)
                pass
            return True
    return False
