"""Roles started by fork() from the launcher, before it opens any Zenoh session.

A fresh interpreter costs ~0.3 s of CPU before its first line (interpreter,
numpy, zenoh, the role's modules); 300 of them on 2 cores kept the machine
busy for over a minute before tick 0.  The launcher has imported all of it
already, so a forked child starts with it loaded: it only resets what it
inherited (process group, stdio, signal handlers, logging) and runs
`tasknet node ...` with the same argv a fresh interpreter would get.

Forking is safe only while the launcher runs no thread of its own and no
Zenoh runtime exists (tokio's threads would not survive the fork):
`can_fork()` says so, and the cluster falls back to fresh interpreters
otherwise (restarts during a run always do).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from tasknet.deploy.launch import lifeline

PRELOAD = ("tasknet.agents.process", "tasknet.center.process", "tasknet.plant.process",
           "tasknet.deploy.launch.node", "tasknet.deploy.cli.commands")


def preload() -> None:
    """Import what every role imports, once, in the launcher (no module here starts a thread)."""
    for name in PRELOAD:
        __import__(name)


def can_fork() -> bool:
    """True while this process has no Python thread but the main one and no Zenoh session open."""
    return hasattr(os, "fork") and threading.active_count() == 1 and not _zenoh_started()


def _zenoh_started() -> bool:
    # a session's runtime threads are tokio threads, invisible to `threading`: count the OS threads
    # against the ones numpy's BLAS starts at import (Linux only; elsewhere assume the worst)
    try:
        names = [Path(f"/proc/self/task/{tid}/comm").read_text().strip() for tid in os.listdir("/proc/self/task")]
    except OSError:
        return True
    return any(n.startswith(("rx-", "tx-", "net-", "acc-", "app-", "tokio")) for n in names)


class ForkedProcess:
    """The parts of subprocess.Popen the cluster uses, for a child made by os.fork()."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:     # reaped elsewhere: its code is lost
                self.returncode = -1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.005
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0)
            time.sleep(delay)
            delay = min(2 * delay, 0.05)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


_gate: tuple[int, int] | None = None   # (read, write): the children start when the write end closes


@contextlib.contextmanager
def forking():
    """Around a series of fork_node calls: the collector off, the heap frozen, the children held.

    After a fork every page is shared; a collection in the parent writes to every object's header
    and so copies the whole heap, once per child (measured: 45 ms of the launcher's CPU per fork,
    100 forks in 7.8 s).  Frozen, the children's collections skip the launcher's objects too.
    The children wait at a gate until the last fork is done: else 300 of them starting their
    sessions starve the launcher that forks them (N = 300: 15.8 s to fork them all).  No other
    Python thread may be alive here: with one idle thread in the launcher (an Event.wait loop)
    during the forks the cluster ran ~50 % slower a tick for the whole run, even when that thread
    ended 2 s later (paper scenario: 19.1-20.1 against 13.3 ms; 2026-12-16, the cause in CPython or
    glibc not pinned down), so a caller that must watch a run polls from the launcher's loop
    instead (deploy/launch/autoperiod.py)."""
    global _gate
    others = [t.name for t in threading.enumerate() if t is not threading.current_thread()]
    if others:
        logging.getLogger("tasknet.launcher").warning(
            "forking the roles with other threads alive (%s): they will run slower", ", ".join(others))
    gc.collect()
    gc.freeze()
    gc.disable()
    _gate = os.pipe()
    try:
        yield
    finally:
        for fd in _gate:
            os.close(fd)
        _gate = None
        gc.enable()
        gc.unfreeze()


def fork_node(argv: list[str], log_path: Path, env: dict[str, str],
              enter: Callable[[], None] | None = None) -> ForkedProcess:
    """Fork and run `tasknet node` with argv (what follows `python -m tasknet.deploy`) in the child (within forking()).

    enter: run first in the child (into an emulated host's network namespace, deploy/hosts/netns.enter)."""
    sys.stdout.flush()   # else the child's copy of the buffers lands in its log
    sys.stderr.flush()
    # a stop signal that comes before the child has its own handlers waits, then ends it (_default_handlers)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        pid = os.fork()
    except BaseException:   # (no child: the launcher's signals as they were)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        raise
    if pid:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        return ForkedProcess(pid)
    code = 1
    try:
        _default_handlers(mask)
        if enter is not None:
            enter()
        _become_node(log_path, env)
        from tasknet.deploy.cli.commands import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:   # the child must never return into the launcher's code
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _default_handlers(mask: set) -> None:
    """Default handlers, then the signals that came since the fork: a stop before the node has its own
    handlers ends the process (it holds nothing yet).  With the launcher's handler it only set a flag
    the node never reads, and the launcher killed the process 10 s later."""
    for sig in (*STOP_SIGNALS, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _become_node(log_path: Path, env: dict[str, str]) -> None:
    """What a fresh interpreter would have: its own process group, stdio to its log, default handlers."""
    os.setpgid(0, 0)
    lifeline.arm(signal.SIGTERM, int(env[lifeline.ENV]))
    if _gate is not None:   # wait until the launcher has forked every role (its end closes: EOF)
        read_end, write_end = _gate
        os.close(write_end)
        os.read(read_end, 1)
        os.close(read_end)
    gc.enable()      # (the launcher's objects stay frozen: this process's collections skip them)
    out = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.close(out)
    os.close(devnull)
    sys.stdin = open(0, closefd=False)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    os.environ.clear()
    os.environ.update(env)
    root = logging.getLogger()
    for handler in list(root.handlers):
        root.removeHandler(handler)
    logging.disable(logging.NOTSET)
