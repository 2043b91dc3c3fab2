"""One progress line on stderr, redrawn in place, shown only on a terminal."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    def __init__(self, enabled: bool | None = None, min_interval_s: float = 0.2) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.min_interval_s = min_interval_s
        self._last = 0.0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < self.min_interval_s):
            return
        self._last = now
        sys.stderr.write(f"\r{text}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            self.enabled = False
