"""The Python API: a cluster as an object, Mininet's model.

    from tasknet import Cluster

    with Cluster("paper", topology="graph", hosts=3) as net:
        net.until(tick=500)
        net.sensor(3).pause()
        net.link(1, 2).cut()
        result = net.wait()
    print(result.outcome, result.summary["certificate"]["unsafe_switches"], result.trace.num_rows)

A lock-step Cluster, once started, waits at tick 0 for its script (or at `hold_at`; None: it runs at once), and
`net.until(tick=T)` holds the whole run at T (bus/hold.py): every sensor has done step T - 1, the
center tick T - 1, and the plant publishes nothing of T until the script goes on (a later `until`, `go`, `wait`
or `stop`).  The faults applied there -- the parts' methods or `net.apply(fault)` -- act from step T, as the
same faults in a faults file at tick T do: the run equals the engine given them as a file (kills, pauses,
resumes, restarts and link cuts and heals; a restart or a resume at a hold rejoins as a scripted one does, I32).
Faults given as objects when the Cluster is made are that file:

    from tasknet import Cluster, Fault

    faults = [Fault(300, "pause", "sensor/3"), Fault(500, "resume", "sensor/3")]
    result = Cluster("paper", faults=faults).start().wait()

In realtime nothing holds the run: `until` waits for the tick, and a live fault acts when the launcher gets it.

`net.observe()` (or `tasknet.observe(run)` from another process) reads a running cluster live with the run's
read-only `observer` identity (deploy/observe.py).

A Cluster runs `tasknet up` as its own process (the launcher, which supervises every node) and talks to it
as the CLI's live commands do (deploy/cli/remote.py); what it returns is the run folder read as data
(deploy/results/run_folder.py).  Leaving the `with` block stops a run that is still going (SIGINT: every process
stopped, the records kept).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
import weakref
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tasknet.bus.records import count_rows
from tasknet.deploy.api_checks import (
    ClusterError,
    check_bool,
    check_choice,
    check_int,
    check_number,
    check_path,
    checked_as_up,
)
from tasknet.deploy.api_launcher import launcher_lifeline, stop_launcher

if TYPE_CHECKING:
    from tasknet.deploy.observe import Observation
    from tasknet.model.faults import Fault

START_TIMEOUT_S = 120.0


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
    reason: str = ""     # the summary's reason, or why the run folder could not be read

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
        """Undo its delay and link faults, and end its slow clock (the run's fault plan amended from this tick)."""
        return self._act("heal")

    def slow(self, by: int) -> str:
        """Its clock `by` ticks slow from the tick the run is at (held: exactly there), until heal() (I35, I36)."""
        return self._act("slow", by=by)

    def freeze(self, seconds: float) -> float:
        """Stopped from outside, unannounced (what a GC pause does), for `seconds` -- at most the run's grace, past
        which it is lost -- by the run's launcher, which continues it then; this call returns when it has."""
        check_number("seconds", seconds)
        if seconds > self.cluster.grace_s:
            raise ClusterError(f"seconds: a freeze longer than the run's grace ({self.cluster.grace_s:g} s) loses "
                               f"{self.name}; got {seconds:g}")
        self._act("freeze", for_s=float(seconds))
        time.sleep(seconds)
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
    """`tasknet up SCENARIO` as an object with one life: started once, then running, then ended.  Keyword arguments
    are its options: topology, hosts (a number or a hosts file), faults (a faults file, or a sequence of
    model/faults.Fault: scripted, exact to the tick), hold_at (lock-step: the tick the run waits at for the script
    once started, 0 unless given; None: it runs at once), bound, run, seed, realtime
    with period_ms, grace_s, rerun ("none", "save", "viewer", "web"), out (default runs/<run id>; a folder holding
    a run already is refused unless replace=True), insecure, figures (False: records and summary only); `extra`
    any other `tasknet up` arguments.  Every argument is checked here, as `tasknet up` checks it (ClusterError, one
    line), before anything is started or written; a Cluster left running when the program ends (an exception,
    Ctrl-C, garbage collection) is stopped."""

    def __init__(self, scenario: str | Path, *, out: str | Path | None = None, topology: str = "router",
                 hosts: int | str | Path | None = None, faults: str | Path | Sequence[Fault] | None = None,
                 bound: str | None = None,
                 run: int = 0, seed: int | None = None, realtime: bool = False, period_ms: float | str | None = None,
                 grace_s: float | None = None, rerun: str = "none", insecure: bool = False, replace: bool = False,
                 figures: bool = True, hold_at: int | None = 0, extra: tuple[str, ...] = ()) -> None:
        from tasknet.deploy.launch.freezes import GRACE_S

        check_path("scenario", scenario)
        check_choice("topology", topology, TOPOLOGIES)
        check_choice("rerun", rerun, RERUN)
        if bound is not None:
            check_choice("bound", bound, BOUNDS)
        for name, flag in (("realtime", realtime), ("insecure", insecure), ("replace", replace), ("figures", figures)):
            check_bool(name, flag)
        check_int("run", run, 0)
        if seed is not None:
            check_int("seed", seed, 0)
        if hosts is not None and not (isinstance(hosts, int) and not isinstance(hosts, bool)):
            check_path("hosts", hosts)
        objects = None
        if faults is not None and not isinstance(faults, (str, Path)):
            faults = objects = self._faults_file(faults)
        if faults is not None:
            check_path("faults", faults)
        if period_ms is not None and period_ms != "auto":
            check_number("period_ms", period_ms)
        if grace_s is not None:
            check_number("grace_s", grace_s)
        if hold_at is not None:
            check_int("hold_at", hold_at, 0)
        if not isinstance(extra, (tuple, list)) or not all(isinstance(a, str) for a in extra):
            raise ClusterError(f"extra: must be a tuple of strings (tasknet up arguments), got {extra!r}")
        realtime = bool(realtime) or "--realtime" in extra
        if realtime and hold_at == 0:   # (the default: nothing holds a realtime run)
            hold_at = None
        if out is not None:
            check_path("out", out)
        self.scenario = str(scenario)
        self.out = Path(out) if out is not None else \
            Path("runs") / f"api-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-{next(_SERIAL)}"
        self.replace = replace
        argv = [self.scenario, "--out", str(self.out), "--topology", topology, "--run", str(run)]
        argv += ["--hosts", str(hosts)] if hosts is not None else []
        argv += ["--faults", str(faults)] if faults is not None else []
        argv += ["--bound", bound] if bound else []
        argv += ["--seed", str(seed)] if seed is not None else []
        argv += ["--realtime"] if realtime else []
        argv += ["--period", str(period_ms)] if period_ms is not None else []
        argv += ["--grace", repr(float(grace_s))] if grace_s is not None else []
        argv += ["--hold-at", str(hold_at)] if hold_at is not None else []
        argv += {"none": ["--no-rerun"], "save": [], "viewer": ["--viewer"], "web": ["--web"]}[rerun]
        argv += ["--insecure"] if insecure else []
        argv += [] if figures else ["--no-figures"]
        argv += list(extra)
        try:
            self.horizon = checked_as_up(argv)   # (the CLI's own checks, its words: nothing started or written)
        except ClusterError as exc:
            if objects is None:
                raise
            # (fault objects are named as such, not by the file they were written to)
            raise ClusterError(str(exc).replace(f"{objects}: ", "faults: ")) from None
        self.grace_s = GRACE_S if grace_s is None else float(grace_s)
        self.realtime = realtime
        self.held: int | None = hold_at   # the tick the run is held at (`until`, or hold_at from the start)
        self._link = None              # a session to the launcher (deploy/cli/remote.LauncherLink)
        self.argv = [sys.executable, "-m", "tasknet.deploy", "up", *argv]
        self.proc: subprocess.Popen | None = None
        self.result: Result | None = None
        self.state = "new"   # -> "running" -> "ended" (one life)
        self._finalizer: weakref.finalize | None = None

    def _faults_file(self, faults: object) -> Path:
        """Fault objects as the faults file `tasknet up` reads (checked there, in its words), kept in a folder of
        this Cluster's own until it is gone."""
        import shutil
        import tempfile

        from tasknet.model.faults import Fault, faults_toml

        if not isinstance(faults, (list, tuple)) or not all(isinstance(f, Fault) for f in faults):
            raise ClusterError(f"faults: must be a faults file or a sequence of tasknet.Fault, got {faults!r}"[:200])
        folder = Path(tempfile.mkdtemp(prefix="tasknet-faults-"))
        weakref.finalize(self, shutil.rmtree, folder, True)
        path = folder / "faults.toml"
        path.write_text(faults_toml(faults))
        return path

    # -------------------------------------------------------------- the run
    def start(self, timeout: float = START_TIMEOUT_S) -> Cluster:
        """Start the launcher and wait until it answers requests and, in lock-step, until the run waits at its start
        hold (tick 0 unless hold_at says another; every node is up).  Once only; if it fails, everything it started
        is stopped."""
        check_number("timeout", timeout)
        if self.state != "new":
            raise ClusterError(f"this Cluster was started already ({self.state}): a Cluster runs once; make a new "
                               "one for another run")
        if not self.replace and any((self.out / name).exists() for name in ("run.json", "summary.json")):
            raise ClusterError(f"out: {self.out} holds a run already; give another folder, or replace=True to run "
                               "into it again")
        self.state = "running"
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     preexec_fn=launcher_lifeline())
        self._finalizer = weakref.finalize(self, stop_launcher, self.proc)
        deadline = time.monotonic() + timeout
        try:
            while not (self._started() and self._answers() and self._at_start_hold()):
                if self.proc.poll() is not None:
                    _, err = self.proc.communicate()
                    raise ClusterError(f"tasknet up exited with {self.proc.returncode}: "
                                       f"{(err.strip().splitlines() or [''])[-1]}")
                if time.monotonic() > deadline:
                    raise ClusterError(f"no run.json in {self.out} after {timeout:g} s")
                time.sleep(0.05)
        except BaseException:
            stop_launcher(self.proc)
            self.state = "ended"
            raise
        return self

    def _at_start_hold(self) -> bool:
        """Held from the start (hold_at): every node is up and the plant waits at that tick."""
        return self.held is None or self._hold_state().get("held_at") is not None

    def _answers(self) -> bool:
        """The launcher's control plane is up (a request made now is answered)."""
        try:
            self._ask({"action": "status"})
            return True
        except ClusterError:
            self._close_link()   # (a session opened too early may never see the launcher: open another)
            return False

    def _started(self) -> bool:
        """run.json of this launcher (not an earlier run's, with replace=True)."""
        from tasknet.deploy.results.files import FileError
        from tasknet.deploy.results.run_folder import read_run_file

        try:
            return (self.out / "run.json").is_file() and \
                read_run_file(self.out / "run.json").get("launcher_pid") == self.proc.pid
        except FileError:
            return False

    def __enter__(self) -> Cluster:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.state == "running" and self.proc is not None and self.proc.poll() is None:
            self.stop()

    def _running(self) -> None:
        if self.state != "running":
            raise ClusterError("the cluster was not started" if self.state == "new" else "the run has ended")

    def tick(self) -> int:
        """The newest tick the center has done, as the run's own messages say (its launcher's status); once the
        run has ended, as its records say."""
        if self.state == "running" and self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ClusterError):
                tick = self.status().get("tick")
                return int(tick) if isinstance(tick, int) else -1
        return count_rows(self.out / "records" / "center") - 1

    def until(self, tick: int, timeout: float = 600.0) -> int:
        """Lock-step: hold the whole run at `tick` (bus/hold.py) and wait until it is held there: every sensor has
        done its step tick - 1, the center its tick - 1, and the plant publishes nothing of `tick` until the script
        goes on (`go`, `wait`, `stop`, or a later `until`).  Faults applied meanwhile act from step `tick` on,
        as the same faults given in a file at that tick would.  Realtime: wait until the center has done
        `tick` (the wall clock paces the run; nothing holds it).  Returns the tick."""
        check_int("tick", tick, 0)
        check_number("timeout", timeout)
        if tick >= self.horizon:
            raise ClusterError(f"tick: the run's ticks are 0..{self.horizon - 1}, got {tick}")
        self._running()
        if self.realtime:
            self._wait_for(lambda: self.tick() >= tick, f"tick {tick}", timeout)
            return self.tick()
        if self.held != tick:
            self._ask({"action": "hold", "tick": tick})
            self.held = tick
        state: dict = {}

        def held_there() -> bool:
            state.update(self._hold_state())
            return state.get("held_at") is not None and state["held_at"] >= tick

        self._wait_for(held_there, f"the hold at tick {tick}", timeout)
        held = state["held_at"]
        if held != tick:
            raise ClusterError(f"the run was past tick {tick} when the hold came: it is held at tick {held}")
        return tick

    def go(self) -> None:
        """Let a run held by `until` go on."""
        self._running()
        if self.held is not None:
            self.held = None
            self._ask({"action": "go"})

    def _hold_state(self) -> dict:
        return self.status().get("hold") or {}

    def _wait_for(self, reached: Callable[[], bool], what: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not reached():
            if self.proc is not None and self.proc.poll() is not None:
                raise ClusterError(f"the run ended before {what}: {self._last_words()}")
            if time.monotonic() > deadline:
                raise ClusterError(f"{what} not reached within {timeout:g} s")
            time.sleep(0.05)

    def _last_words(self) -> str:
        """The launcher's exit code and the last line it printed, once it has ended."""
        stdout, stderr = self.proc.communicate()
        self.stdout_err = (stdout, stderr)
        last = (stderr.strip().splitlines() or stdout.strip().splitlines() or [""])[-1]
        return f"tasknet up exited with {self.proc.returncode}: {last}"

    def _ask(self, request: dict) -> dict:
        """One request to the launcher, over this Cluster's own session to it (opened at the first)."""
        from tasknet.deploy.cli.remote import ControlError, LauncherLink, find_run

        try:
            if self._link is None:
                self._link = LauncherLink(find_run(str(self.out))[1])
            return self._link.ask(request)
        except ControlError as exc:
            raise ClusterError(str(exc)) from None

    def _close_link(self) -> None:
        if self._link is not None:
            link, self._link = self._link, None
            with contextlib.suppress(Exception):
                link.close()

    def wait(self, timeout: float = 3600.0) -> Result:
        """Wait for the run's end; its Result (also when it failed: see exit_code and outcome)."""
        from tasknet.deploy.results.files import FileError
        from tasknet.deploy.results.run_folder import read_run

        check_number("timeout", timeout)
        if self.result is not None:
            return self.result
        if self.proc is None:
            raise ClusterError("the cluster was not started")
        if self.held is not None and self.proc.poll() is None:   # (held, it would never end)
            with contextlib.suppress(ClusterError):
                self.go()
        self._close_link()
        stdout, stderr = self.proc.communicate(timeout=timeout)
        self.state = "ended"
        if self._finalizer is not None:
            self._finalizer.detach()
        try:
            summary, trace = read_run(self.out)
            reason = str(summary.get("reason", ""))
        except FileError as exc:   # (no summary, or one this reader refuses: failed, and why)
            summary, trace, reason = {}, None, str(exc)
        self.result = Result(self.out, self.proc.returncode, summary.get("outcome", "failed"), summary, trace,
                             stdout, stderr, reason)
        return self.result

    def stop(self, timeout: float = 60.0) -> Result:
        """Ctrl-C: every process stopped, the records kept and merged."""
        check_number("timeout", timeout)
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout)

    # -------------------------------------------------------------- its parts
    def apply(self, fault: Fault) -> str:
        """A fault object applied live at its tick: lock-step, the run held there (`until`), so it acts from that
        step on as the same fault in a file would; realtime, once the run has reached it, so at or after it."""
        from tasknet.model.faults import Fault

        if not isinstance(fault, Fault):
            raise ClusterError(f"fault: must be a tasknet.Fault, got {fault!r}"[:200])
        if fault.action == "pause" and fault.for_s:
            raise ClusterError("fault: a pause for_s seconds is scripted only: give it to the Cluster when it is made, "
                               "or pause() and resume() live")
        if self.held is not None and fault.tick < self.held:
            raise ClusterError(f"fault: tick {fault.tick} has passed (the run is held at tick {self.held}); a fault "
                               "at a hold acts from the hold's step: give it that tick, or a later one")
        self.until(fault.tick)
        if fault.host:
            return self.act(fault.action, fault.host)
        from tasknet.model.kinds import KINDS  # (a request carries its kind's fields, as a faults file's entry)

        params = {f: getattr(fault, f) for f in sorted(KINDS[fault.action].fields - {"peer"})}
        return self.act(fault.action, fault.node, fault.peer or None, **params)

    def act(self, action: str, node: str, peer: str | None = None, **params: float) -> str:
        """A live fault, asked of the run's launcher (which knows its children; nothing is addressed by pid)."""
        from tasknet.deploy.cli.remote import ControlError, act

        self._running()
        try:
            return act(str(self.out), action, node, peer, **params)
        except ControlError as exc:
            raise ClusterError(str(exc)) from None

    def status(self) -> dict:
        """The launcher's status while the run goes on (tick, s(t), nodes, hold); afterwards, from its records."""
        from tasknet.deploy.cli.remote import ControlError, status

        if self.state == "running" and self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ClusterError):
                return self._ask({"action": "status"})
        try:
            return status(str(self.out))
        except ControlError as exc:
            raise ClusterError(str(exc)) from None

    def observe(self, kinds: Iterable[str] | None = None, timeout: float | None = 30.0) -> Iterator[Observation]:
        """The run's x, u, the center's status, switches, health and tokens as they come, with its read-only
        `observer` identity (deploy/observe.py).  A held run sends nothing new: `go()` first to watch it run."""
        from tasknet.deploy.observe import KINDS, observe

        return observe(self.out, KINDS if kinds is None else kinds, timeout)

    def pids(self) -> dict[str, int]:
        """The processes run.json names (for looking, not for signalling: the launcher acts on its children)."""
        from tasknet.deploy.results.run_folder import read_run_file

        return read_run_file(self.out / "run.json")["pids"]

    def node(self, name: str) -> Node:
        """A node by its name: plant, center or sensor/<i>."""
        if not isinstance(name, str) or not name:
            raise ClusterError(f"node: must be plant, center or sensor/<i>, got {name!r}")
        return Node(self, name)

    def sensor(self, i: int) -> Node:
        check_int("sensor", i, 1)
        return Node(self, f"sensor/{i}")

    @property
    def plant(self) -> Node:
        return Node(self, "plant")

    @property
    def center(self) -> Node:
        return Node(self, "center")

    def link(self, a: int, b: int) -> Link:
        check_int("a", a, 1)
        check_int("b", b, 1)
        return Link(self, a, b)

    def host(self, name: str) -> Host:
        if not isinstance(name, str) or not name:
            raise ClusterError(f"host: must be a host's name, got {name!r}")
        return Host(self, name)


TOPOLOGIES = ("router", "peer", "graph")
RERUN = ("none", "save", "viewer", "web")
BOUNDS = ("theorem", "nominal", "tight")
_SERIAL = itertools.count(1)
