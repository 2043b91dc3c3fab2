"""Ctrl-C as one line and exit 130, also while Python still imports: a SIGINT that lands inside a compiled
module's import surfaces as an ImportError (numpy's: "PyCapsule_Import could not import module"), which only
the handler's note tells from a real one."""

from __future__ import annotations

import signal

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
