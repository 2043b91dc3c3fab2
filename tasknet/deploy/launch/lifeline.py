"""A process of a run ends when its launcher does: Linux PR_SET_PDEATHSIG, armed in the child.

The launcher names itself in the children's environment (ENV); a child that
finds it there asks the kernel for `sig` when its parent dies, and sends it to
itself at once if the launcher is already gone.  A role started by hand has
no launcher and no lifeline.  Elsewhere than Linux this does nothing (the
nodes then run to their end by themselves, as before).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

ENV = "TASKNET_LAUNCHER_PID"
PR_SET_PDEATHSIG = 1


def arm(sig: int = signal.SIGTERM, launcher: int | None = None) -> None:
    """Have `sig` sent to this process when the launcher (its parent) dies."""
    if launcher is None:
        named = os.environ.get(ENV, "")
        launcher = int(named) if named.isdigit() else None
    if launcher is None or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != launcher:   # it died before the lifeline was armed
        os.kill(os.getpid(), sig)


def launcher_env(env: dict[str, str]) -> dict[str, str]:
    """env for a child of this launcher."""
    return {**env, ENV: str(os.getpid())}


def pid_alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie does not; another user's process does)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return False
