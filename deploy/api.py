"""The Python API: a cluster as an object, Mininet's model.

    from tasknet import Cluster

    with Cluster("paper", topology="graph", hosts=3) as net:
        net.until(tick=500)
        net.sensor(3).pause()
        net.link(1, 2).cut()
        result = net.wait()
    print(result.outcome, result.summary["certificate"]["unsafe_switches"], result.trace.num_rows)

`net.observe()` (or `tasknet.observe(run)` from another process) reads a running cluster live with the run's
read-only `observer` identity (deploy/observe.py).

A Cluster runs `tasknet up` as its own process (the launcher, which supervises every node) and talks to it
as the CLI's live commands do (deploy/control.py); what it returns is the run folder read as data
(deploy/run_folder.py).  Leaving the `with` block stops a run that is still going (SIGINT: every process
stopped, the records kept).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tasknet.bus.records import count_rows

if TYPE_CHECKING:
    from tasknet.deploy.observe import Observation

START_TIMEOUT_S = 120.0


class ClusterError(RuntimeError):
    """The cluster could not start, or did not get where it was asked to within its timeout."""


@dataclass
class Result:
    """A finished run: its outcome and exit code, summary.json as a dict, trace.parquet as a pyarrow Table."""
    out: Path
    exit_code: int
    outcome: str
    summary: dict
    trace: Any
    stdout: str
    stderr: str


class Node:
    """One node of a running cluster (plant, center or sensor/<i>): the live fault commands as methods."""

    def __init__(self, cluster: Cluster, name: str) -> None:
        self.cluster, self.name = cluster, name

    def _act(self, action: str, peer: str | None = None, **params: float) -> str:
        return self.cluster.act(action, self.name, peer, **params)

    def kill(self) -> str:
        return self._act("kill")

    def pause(self) -> str:
        return self._act("pause")

    def resume(self) -> str:
        return self._act("resume")

    def restart(self) -> str:
        return self._act("restart")

    def delay(self, ms: float, jitter_ms: float = 0.0, loss: float = 0.0) -> str:
        return self._act("delay", ms=ms, jitter_ms=jitter_ms, loss=loss)

    def heal(self) -> str:
        return self._act("heal")

    def freeze(self, seconds: float) -> float:
        """SIGSTOP from outside, unannounced (what a GC pause does); SIGCONT after `seconds` (blocks meanwhile)."""
        pid = self.cluster.pids()[self.name]
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(seconds)
        finally:
            os.kill(pid, signal.SIGCONT)
        return seconds


class Link:
    """The graph edge between two sensors."""

    def __init__(self, cluster: Cluster, a: int, b: int) -> None:
        self.cluster, self.a, self.b = cluster, f"sensor/{a}", f"sensor/{b}"

    def cut(self) -> str:
        return self.cluster.act("cut", self.a, self.b)

    def heal(self) -> str:
        return self.cluster.act("heal", self.a, self.b)

    def delay(self, ms: float, jitter_ms: float = 0.0, loss: float = 0.0) -> str:
        """a's messages to b only (one way)."""
        return self.cluster.act("delay", self.a, self.b, ms=ms, jitter_ms=jitter_ms, loss=loss)


class Host:
    """An emulated host of a run with `hosts`."""

    def __init__(self, cluster: Cluster, name: str) -> None:
        self.cluster, self.name = cluster, name

    def partition(self) -> str:
        return self.cluster.act("partition", self.name)

    def reconnect(self) -> str:
        return self.cluster.act("reconnect", self.name)


class Cluster:
    """`tasknet up SCENARIO` as an object.  Keyword arguments are its options: topology, hosts (a number or a hosts
    file), faults (a faults file), bound, run, seed, realtime with period_ms, grace_s, rerun ("none", "save",
    "viewer", "web"), out (default runs/<run id>), insecure; `extra` any other `tasknet up` arguments."""

    def __init__(self, scenario: str | Path, *, out: str | Path | None = None, topology: str = "router",
                 hosts: int | str | Path | None = None, faults: str | Path | None = None, bound: str | None = None,
                 run: int = 0, seed: int | None = None, realtime: bool = False, period_ms: float | str | None = None,
                 grace_s: float | None = None, rerun: str = "none", insecure: bool = False,
                 extra: tuple[str, ...] = ()) -> None:
        self.scenario = str(scenario)
        self.out = Path(out) if out is not None else \
            Path("runs") / f"api-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        argv = [self.scenario, "--out", str(self.out), "--topology", topology, "--run", str(run)]
        argv += ["--hosts", str(hosts)] if hosts is not None else []
        argv += ["--faults", str(faults)] if faults is not None else []
        argv += ["--bound", bound] if bound else []
        argv += ["--seed", str(seed)] if seed is not None else []
        argv += ["--realtime"] if realtime else []
        argv += ["--period", str(period_ms)] if period_ms is not None else []
        argv += ["--grace", f"{grace_s:g}"] if grace_s is not None else []
        argv += {"none": ["--no-rerun"], "save": [], "viewer": ["--viewer"], "web": ["--web"]}[rerun]
        argv += ["--insecure"] if insecure else []
        self.argv = [sys.executable, "-m", "tasknet.deploy", "up", *argv, *extra]
        self.proc: subprocess.Popen | None = None
        self.result: Result | None = None

    # -------------------------------------------------------------- the run
    def start(self, timeout: float = START_TIMEOUT_S) -> Cluster:
        """Start the launcher and wait until it has written run.json (its nodes are starting)."""
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + timeout
        while not (self.out / "run.json").is_file():
            if self.proc.poll() is not None:
                _, err = self.proc.communicate()
                raise ClusterError(f"tasknet up exited with {self.proc.returncode}: "
                                   f"{(err.strip().splitlines() or [''])[-1]}")
            if time.monotonic() > deadline:
                raise ClusterError(f"no run.json in {self.out} after {timeout:g} s")
            time.sleep(0.05)
        return self

    def __enter__(self) -> Cluster:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.stop()

    def tick(self) -> int:
        """The newest tick the center has recorded (complete record parts: a few ticks behind)."""
        return count_rows(self.out / "records" / "center")

    def until(self, tick: int, timeout: float = 600.0) -> int:
        """Wait until the center has recorded `tick` (its records flush every 100 ticks or 1 s, so the run may be
        up to a second further on); returns the tick recorded."""
        deadline = time.monotonic() + timeout
        while (reached := self.tick()) < tick:
            if self.proc is not None and self.proc.poll() is not None:
                raise ClusterError(f"the run ended at tick {reached}, before tick {tick}")
            if time.monotonic() > deadline:
                raise ClusterError(f"tick {tick} not reached within {timeout:g} s (at {reached})")
            time.sleep(0.05)
        return reached

    def wait(self, timeout: float = 3600.0) -> Result:
        """Wait for the run's end; its Result (also when it failed: see exit_code and outcome)."""
        from tasknet.deploy.files import FileError
        from tasknet.deploy.run_folder import read_run

        if self.result is not None:
            return self.result
        if self.proc is None:
            raise ClusterError("the cluster was not started")
        stdout, stderr = self.proc.communicate(timeout=timeout)
        try:
            summary, trace = read_run(self.out)
        except FileError:
            summary, trace = {}, None
        self.result = Result(self.out, self.proc.returncode, summary.get("outcome", "failed"), summary, trace,
                             stdout, stderr)
        return self.result

    def stop(self, timeout: float = 60.0) -> Result:
        """Ctrl-C: every process stopped, the records kept and merged."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout)

    # -------------------------------------------------------------- its parts
    def act(self, action: str, node: str, peer: str | None = None, **params: float) -> str:
        from tasknet.deploy.control import act

        return act(str(self.out), action, node, peer, **params)

    def status(self) -> dict:
        from tasknet.deploy.control import status

        return status(str(self.out))

    def observe(self, kinds: Iterable[str] | None = None, timeout: float | None = 30.0) -> Iterator[Observation]:
        """The run's x, u, the center's status, switches, health and tokens as they come, with its read-only
        `observer` identity (deploy/observe.py)."""
        from tasknet.deploy.observe import KINDS, observe

        return observe(self.out, KINDS if kinds is None else kinds, timeout)

    def pids(self) -> dict[str, int]:
        from tasknet.deploy.run_folder import read_run_file

        return read_run_file(self.out / "run.json")["pids"]

    def node(self, name: str) -> Node:
        """A node by its name: plant, center or sensor/<i>."""
        return Node(self, name)

    def sensor(self, i: int) -> Node:
        return Node(self, f"sensor/{i}")

    @property
    def plant(self) -> Node:
        return Node(self, "plant")

    @property
    def center(self) -> Node:
        return Node(self, "center")

    def link(self, a: int, b: int) -> Link:
        return Link(self, a, b)

    def host(self, name: str) -> Host:
        return Host(self, name)
