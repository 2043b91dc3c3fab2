"""Ctrl-C as one line and exit 130, also while Python still imports: a SIGINT that lands inside a compiled
module's import surfaces as an ImportError (numpy's: "PyCapsule_Import could not import module"), which only
the handler's note tells from a real one."""

from __future__ import annotations

import os
import signal
import sys

pressed = False


def _on_sigint(signum, frame) -> None:
    global pressed
    pressed = True
    raise KeyboardInterrupt


def arm() -> None:
    """Python's own SIGINT behaviour (KeyboardInterrupt), noting that it came."""
    signal.signal(signal.SIGINT, _on_sigint)


def is_interrupt(exc: BaseException) -> bool:
    """A Ctrl-C: KeyboardInterrupt, or an import it broke."""
    return isinstance(exc, KeyboardInterrupt) or (pressed and isinstance(exc, ImportError))


def refuse_unless_interrupt(exc: BaseException) -> int:
    """130 after one line if `exc` is a Ctrl-C (is_interrupt); otherwise `exc` is raised again.  Once Zenoh is
    loaded the process leaves at once: its runtime's threads abort the interpreter's finalization (exit -6,
    "PyThreadState_Get: ... GIL is released", seen on a Ctrl-C 0.85 s into `tasknet up`)."""
    if not is_interrupt(exc):
        raise exc
    print("tasknet: interrupted", file=sys.stderr)
    if "zenoh" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    return 130
