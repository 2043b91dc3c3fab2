"""The launcher as a child of the user's program: it ends with the program (PR_SET_PDEATHSIG), and a Cluster
forgotten or left running is stopped (SIGINT, then SIGKILL)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

STOP_GRACE_S = 60.0   # a Cluster left running when its program ends: SIGINT, then SIGKILL after this long
PR_SET_PDEATHSIG = 1


def launcher_lifeline() -> Callable[[], None] | None:
    """For the launcher, between fork and exec: SIGTERM when this program dies (it stops the run, keeping the
    records), even by SIGKILL -- Linux's PR_SET_PDEATHSIG, which follows the thread that starts the launcher, so
    only from the main thread (a Cluster started in another thread relies on its finalizer)."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl   # (looked up before the fork: the child only calls it)
    return lambda: prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


def stop_launcher(proc: subprocess.Popen) -> None:
    """A launcher still running when its Cluster is forgotten or the program ends: SIGINT (every process stopped,
    the records kept), SIGKILL if it has not ended within STOP_GRACE_S.  SIGINT is sent again each second: one
    that lands between the launcher's fork and its exec is taken by the copy of this program's handler and lost
    with it (a start given up after 50 ms then ran until the SIGKILL, 60 s)."""
    if proc.poll() is not None:
        return
    deadline = time.monotonic() + STOP_GRACE_S
    while time.monotonic() < deadline:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=min(1.0, max(deadline - time.monotonic(), 0.01)))
            return
        except subprocess.TimeoutExpired:
            continue
    proc.kill()
    proc.communicate()
