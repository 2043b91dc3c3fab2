"""`tasknet up --realtime --period auto`: the period from a short lock-step run of the same cluster.

On this kind of machine a realtime period P keeps up when the lock-step tick of the same
hour is well under it: on 2026-12-16 the paper scenario kept up at 15 ms while lock-step
took 10.3 ms a tick, and fell behind at 15 ms while it took 14-17 ms (docs/performance.md, "Scale and
realtime").  A tick's CPU over the machine's cores is the budget, and it moves by half
within a day, so the period is measured right before the run: the same scenario, topology
and security in lock-step for CALIBRATION_TICKS, stopped there, and P = AUTO_FACTOR times
its median tick, rounded up to a whole millisecond.  The run's verdict then says whether
that held.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from tasknet.bus.records import count_rows, read_rows
from tasknet.bus.session import StopFlag
from tasknet.deploy.launch.cluster import UpOptions
from tasknet.model.system import Scenario

CALIBRATION_TICKS = 300
SKIP_TICKS = 50       # start-up ticks left out of the median
AUTO_FACTOR = 1.8     # lock-step tick -> realtime period (1.5 was not enough in the measurements above)


class CalibrationError(RuntimeError):
    """The lock-step calibration run did not get far enough to measure its tick."""


def auto_period_ms(tick_ms: float) -> float:
    """The realtime period (ms) for a measured lock-step tick (ms)."""
    return float(math.ceil(AUTO_FACTOR * tick_ms))


def lockstep_tick_ms(sc: Scenario, opts: UpOptions, run_id: str, stop: StopFlag) -> float:
    """Median lock-step tick (ms) of this cluster over CALIBRATION_TICKS (after SKIP_TICKS); `stop` (Ctrl-C)
    ends it early.

    It runs in a forked child: a launcher that has run a cluster keeps Zenoh's threads, and roles it
    forks afterwards run slower (deploy/launch/forked.py) -- the real run after it did (tick 0 after 4.7 s
    instead of 1.2, and at 1.8x the calibrated tick 1.8 % of messages late)."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:   # the child: calibrate, say the median (or why not) on the pipe, and go
        os.close(read_end)
        code = 1
        try:
            try:
                said = {"tick_ms": _calibrate(sc, opts, run_id, stop)}
            except CalibrationError as exc:
                said = {"error": str(exc)}
            except BaseException as exc:   # (the parent says it in one line; the details go to stderr)
                traceback.print_exc()
                said = {"error": f"the calibration failed: {exc!r}"[:300]}
            os.write(write_end, json.dumps(said).encode())
            code = 0
        finally:
            os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as pipe:
        said = json.loads(pipe.read() or b'{"error": "the calibration process died"}')
    os.waitpid(pid, 0)
    if "error" in said:
        raise CalibrationError(said["error"])
    return float(said["tick_ms"])


def _calibrate(sc: Scenario, opts: UpOptions, run_id: str, stop: StopFlag) -> float:
    from tasknet.deploy.launch.up import run_cluster

    ticks = min(CALIBRATION_TICKS, sc.horizon)
    calibration = replace(opts, period_s=None, faults=(), rerun="none", rerun_url=None, progress=False)
    with tempfile.TemporaryDirectory(prefix="tasknet-period-") as tmp:
        run_dir = Path(tmp)
        center = run_dir / "records" / "center"
        looked = [0.0]

        def enough() -> bool:   # the launcher's loop asks this as its stop flag, about every 50 ms
            if stop.is_set():
                return True
            if time.monotonic() - looked[0] < 0.2:
                return False
            looked[0] = time.monotonic()
            return center.exists() and count_rows(center) >= ticks

        # (a flag, not a watcher thread: a second Python thread alive in the launcher when it forks the
        # roles slows them all, deploy/launch/forked.py)
        until = StopFlag(install=False)
        until.is_set = enough
        _, outcome, _ = run_cluster(sc, calibration, run_dir, f"{run_id}-period", until)
        walls = [row["wall"] for row in read_rows(center)] if center.exists() else []
    if len(walls) < SKIP_TICKS + 20:
        raise CalibrationError(f"the lock-step calibration reached tick {len(walls)} ({outcome.message})")
    return float(np.median(np.diff(walls[SKIP_TICKS:]))) * 1000


def choose_period(sc: Scenario, opts: UpOptions, run_id: str, stop: StopFlag) -> float | None:
    """The period (ms) for this run, said on stdout; None if `stop` ended the calibration."""
    print(f"tasknet up: period auto: measuring the lock-step tick ({min(CALIBRATION_TICKS, sc.horizon)} ticks) ...",
          flush=True)
    try:
        tick_ms = lockstep_tick_ms(sc, opts, run_id, stop)
    except CalibrationError:
        if stop.is_set():
            return None
        raise
    if stop.is_set():
        return None
    period = auto_period_ms(tick_ms)
    print(f"tasknet up: period auto: lock-step took {tick_ms:.1f} ms a tick (median); realtime at {period:g} ms "
          f"({AUTO_FACTOR:g}x, rounded up)", flush=True)
    return period
