"""`tasknet up`: a local cluster of the scenario, supervised, with a live progress line and merged records.

Start order: Rerun server (telemetry must exist before anyone connects),
Zenoh router, then plant, center and N sensors as fresh interpreters, then
the launcher's own session (the recorder).  Tick 0 is released by the center
once every role holds its `ready` token (each has heard from every sender it
reads).  The run ends when the center completes; Ctrl-C or SIGTERM stops every
child, and the records are merged and kept either way.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from bus import codec
from bus.keys import Keys
from bus.records import RecordWriter
from bus.runtime import log_event, scenario_codec
from bus.session import WAKE, Handshake, Node, StopFlag
from bus.telemetry import Telemetry
from bus.telemetry_scene import FAULT_MARKS, graph_nodes
from deploy import rerun_server as rrs
from deploy.controller import Controller
from deploy.progress import ProgressLine
from model.faults import Fault
from model.membership import membership_report
from model.system import Scenario

log = logging.getLogger("tasknet.up")

EXIT_INTERRUPTED = 130
EXIT_FAILED = 1
RECORDER = "recorder"
MEMBERSHIP_SETTLE_S = 0.3   # report a change of the live set once it has held this long (tokens flap on resume)


@dataclass
class UpOptions:
    run: int = 0
    seed: int | None = None
    out: Path | None = None
    topology: str = "router"           # or "peer"
    rerun: str = "save"                # save | viewer | web | url | none
    rerun_url: str | None = None
    deadline_s: float = 10.0
    ready_timeout_s: float = 120.0
    progress: bool = True
    period_s: float | None = None      # realtime mode (--realtime --period MS); None: lock-step
    faults: tuple[Fault, ...] = ()     # scripted: the scenario's [[faults]] and --faults FILE
    bound: str | None = None           # --bound: overrides the scenario's bounds.kind


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path
    reported: bool = False    # its exit has been handled by the supervisor

    def alive(self) -> bool:
        return self.proc.poll() is None


@dataclass
class Outcome:
    code: int
    message: str
    startup_s: float | None = None
    lost: tuple[str, ...] = ()     # sensors that died during the run (the run went on)
    restarted: tuple[str, ...] = ()


def new_run_id(sc: Scenario) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}-{secrets.token_hex(2)}"


class Cluster:
    def __init__(self, sc: Scenario, opts: UpOptions, run_dir: Path, run_id: str) -> None:
        self.sc, self.opts, self.run_dir, self.run_id = sc, opts, run_dir, run_id
        self.logs = run_dir / "logs"
        self.records = run_dir / "records"
        for old in (self.logs, self.records):   # a run directory used before: start its records afresh
            if old.exists():
                shutil.rmtree(old)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.records.mkdir(parents=True, exist_ok=True)
        self.children: list[Child] = []
        self.retired: list[Child] = []     # earlier incarnations of restarted sensors
        self.servers: list[Child] = []
        self.router: Child | None = None
        self.endpoint = ""
        self.rerun_url: str | None = None
        self.viewer_url: str | None = None
        self.keys = Keys(run_id)

    # ------------------------------------------------------------- start

    def _spawn(self, name: str, argv: list[str], into: list[Child]) -> Child:
        log_path = self.logs / f"{name.replace('/', '-')}.log"
        handle = open(log_path, "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # own process group: Ctrl-C reaches the launcher only, which stops children in order
        proc = subprocess.Popen(argv, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                process_group=0, env=env, cwd=os.getcwd())
        handle.close()
        child = Child(name, proc, log_path)
        into.append(child)
        return child

    def start_rerun(self) -> None:
        mode = self.opts.rerun
        if mode == "none":
            return
        if mode == "url":
            self.rerun_url = self.opts.rerun_url
            return
        rrd = self.run_dir / "recording.rrd"
        port = rrs.free_port()
        web_port = rrs.free_port() if mode == "web" else None
        for k, argv in enumerate(rrs.server_commands(mode, rrd, port, web_port)):
            child = self._spawn("rerun" if k == 0 else "rerun-viewer", argv, self.servers)
            if k == 0 and not rrs.wait_for_port(port, 15.0, child.proc):
                raise RuntimeError(f"the Rerun server did not start (see {child.log_path})")
        if mode != "save":
            self._spawn("rerun-saver", rrs.saver_command(rrd, port), self.servers)
        self.rerun_url = rrs.grpc_url(port)
        if mode == "web":
            self.viewer_url = rrs.web_viewer_url(web_port, port)

    def start_router(self) -> None:
        port = rrs.free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        if self.opts.topology == "router":
            argv = [sys.executable, "-m", "deploy.router", "--listen", self.endpoint]
            self.router = self._spawn("router", argv, self.servers)
            if not rrs.wait_for_port(port, 15.0, self.router.proc):
                raise RuntimeError(f"the Zenoh router did not start (see {self.router.log_path})")

    def child(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def restart(self, name: str) -> int:
        """Kill sensor `name` if it still runs and start a fresh process that rejoins the run; its pid."""
        old = self.child(name)
        if old is not None:
            if old.alive():
                _signal(old.proc, signal.SIGKILL)
                _signal(old.proc, signal.SIGCONT)
                old.proc.wait(timeout=10)
            old.reported = True
            self.children.remove(old)
            self.retired.append(old)
        sensor_id = int(name.split("/")[1])
        child = self._spawn(name, self.node_argv("sensor", sensor_id) + ["--rejoin"], self.children)
        self.write_run_file()
        return child.proc.pid

    def node_argv(self, role: str, sensor_id: int | None = None) -> list[str]:
        argv = [sys.executable, "-m", "deploy", "node", role, str(self.run_dir / "scenario.toml"),
                "--run-id", self.run_id, "--run", str(self.opts.run), "--records", str(self.records),
                "--deadline", str(self.opts.deadline_s), "--validated", "--connect", self.endpoint]
        if self.opts.seed is not None:
            argv += ["--seed", str(self.opts.seed)]
        if self.opts.period_s is not None:
            argv += ["--period", f"{self.opts.period_s * 1000:g}"]
        if self.rerun_url:
            argv += ["--rerun-url", self.rerun_url]
        if sensor_id is not None:
            argv += ["--id", str(sensor_id)]
        if role == "center":
            argv.append("--expect-recorder")
            if self.opts.bound:
                argv += ["--bound", self.opts.bound]
        if self.opts.topology == "peer":
            argv += ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{rrs.free_port()}"]
        return argv

    def start_roles(self) -> None:
        self._spawn("plant", self.node_argv("plant"), self.children)
        self._spawn("center", self.node_argv("center"), self.children)
        for i in range(1, self.sc.n_sensors + 1):
            self._spawn(f"sensor/{i}", self.node_argv("sensor", i), self.children)
        self.write_run_file()

    def write_run_file(self) -> None:
        """run.json: how other terminals (and tests) find this run: endpoint, run id, processes."""
        info = {"run_id": self.run_id, "endpoint": self.endpoint, "topology": self.opts.topology,
                "launcher_pid": os.getpid(), "rerun_url": self.rerun_url, "viewer_url": self.viewer_url,
                "pids": {c.name: c.proc.pid for c in self.children + self.servers}}
        tmp = self.run_dir / "run.json.tmp"
        tmp.write_text(json.dumps(info, indent=2))
        os.replace(tmp, self.run_dir / "run.json")

    def exit_codes(self) -> dict[str, int | None]:
        return {c.name: c.proc.returncode for c in self.children}

    # ------------------------------------------------------------- stop

    def stop_children(self, grace_s: float = 10.0) -> list[str]:
        """SIGTERM every child still running, wait, SIGKILL stragglers; returns the names killed."""
        for child in self.children:
            if child.alive():
                _signal(child.proc, signal.SIGTERM)
                _signal(child.proc, signal.SIGCONT)   # a paused process acts on SIGTERM only once resumed
        return _reap(self.children, grace_s)

    def finish_recording(self) -> None:
        """Compact recording.rrd and give it a footer (the saving server writes none; viewers want one)."""
        rrd = self.run_dir / "recording.rrd"
        if not rrd.exists() or rrd.stat().st_size == 0:
            return
        tmp = rrd.with_suffix(".optimized.rrd")
        done = subprocess.run([str(rrs.rerun_binary()), "rrd", "optimize", str(rrd), "-o", str(tmp)],
                              capture_output=True, timeout=120)
        if done.returncode == 0 and tmp.exists():
            os.replace(tmp, rrd)
        else:
            log.warning("rerun rrd optimize failed; keeping the raw recording: %s", done.stderr[-300:])

    def stop_servers(self) -> None:
        # router first (roles are gone), then Rerun: SIGINT makes the saver finish its file
        if self.router is not None and self.router.alive():
            _signal(self.router.proc, signal.SIGTERM)
        _reap([self.router] if self.router else [], 5.0)
        for child in self.servers:
            if child is not self.router and child.alive():
                _signal(child.proc, signal.SIGINT)
        _reap([c for c in self.servers if c is not self.router], 10.0)


def _signal(proc: subprocess.Popen, sig: int) -> None:
    try:
        proc.send_signal(sig)
    except ProcessLookupError:
        pass


def _reap(children: list[Child], grace_s: float, kill: bool = True) -> list[str]:
    deadline = time.monotonic() + grace_s
    for child in children:
        try:
            child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    if not kill:
        return []
    killed = []
    for child in children:
        if child.alive():
            child.proc.kill()
            child.proc.wait()
            killed.append(child.name)
    return killed


class Recorder:
    """The launcher's own session: truth x(t) and the center's status give the live errors and progress."""

    def __init__(self, cluster: Cluster) -> None:
        sc = cluster.sc
        self.sc = sc
        self.keys = cluster.keys
        mode = "peer" if cluster.opts.topology == "peer" else "client"
        listen = [cluster.endpoint] if mode == "peer" else []
        connect = [] if mode == "peer" else [cluster.endpoint]
        self.node = Node(self.keys, RECORDER, mode=mode, connect=connect, listen=listen)
        self.codec = scenario_codec(self.keys, sc)
        self.telemetry = Telemetry(cluster.rerun_url, cluster.run_id, send_properties=True)
        self.node.subscribe(self.keys.status_all())
        self.node.subscribe(self.keys.x_all())
        self.node.subscribe(self.keys.health_all())
        self.node.token(self.keys.alive(RECORDER))
        self.events = RecordWriter(cluster.records / "launcher" / "events", batch_rows=1)
        self.health: dict[str, dict] = {}
        self.live_sensors: set[int] = set()     # from liveliness tokens (0-based)
        self._membership_changed = False
        self._changed_at = 0.0
        self.membership: list[dict] = []        # the report after each change (tick, live, connected, ...)
        self.node.watch(self.keys.alive_all(), self._on_token)
        self.handshake = Handshake(self.node, [], {"plant", "center"}, codec.hello(RECORDER))
        self.x: dict[int, np.ndarray] = {}
        self.status: dict[int, dict] = {}
        self.last_tick = -1
        self.first_status_at: float | None = None
        self.est_error = float("nan")
        self.dropped = 0
        self.current_s: int | None = None
        self.last_status: dict = {}
        self.complete = False    # the center said done: tokens that go now are the run ending

    def _on_token(self, key: str, alive: bool) -> None:   # from pump(): note the change, reported later
        role = self.keys.role_of_token(key)
        if role.startswith("sensor/") and role[7:].isdigit():
            (self.live_sensors.add if alive else self.live_sensors.discard)(int(role[7:]) - 1)
            self._membership_changed = True
            self._changed_at = time.monotonic()

    def event(self, t: int, text: str, level: str = "INFO", action: str | None = None,
              target: str | None = None) -> None:
        log_event(log, self.events, self.telemetry, "launcher", t, text, level, action, target)
        if action and np.isfinite(self.est_error):
            self.telemetry.scalar(FAULT_MARKS, t, self.est_error)

    def check_membership(self, finished: Callable[[], set[int]]) -> None:
        """After tick 0, every change of the live sensor set: connectivity and collective detectability.

        finished(): sensors (0-based) whose process ended normally (the run is over for them, not a fault)."""
        if not self._membership_changed or self.first_status_at is None or self.complete:
            return
        if time.monotonic() - self._changed_at < MEMBERSHIP_SETTLE_S:
            return
        self._membership_changed = False
        live = set(self.live_sensors) | finished()
        previous = set(self.membership[-1]["live"]) if self.membership else None
        report = membership_report(self.sc, live)
        t = max(self.last_tick, 0)
        ids = {i + 1 for i in live}
        if previous is not None and ids == previous:
            return
        change = "" if previous is None else \
            "".join(f" sensor/{i} gone;" for i in sorted(previous - ids)) + \
            "".join(f" sensor/{i} back;" for i in sorted(ids - previous))
        self.membership.append({"t": t, **report.as_dict()})
        self.event(t, f"membership:{change} {len(live)}/{self.sc.n_sensors} sensors live, graph "
                      f"{'connected' if report.connected else f'split in {report.components} parts'}, "
                      f"{'collectively detectable' if report.detectable else 'NOT collectively detectable'} "
                      f"(rho(A - G'C') = {report.detectability_radius:.4g})",
                   "INFO" if report.connected and report.detectable else "WARN")
        dead = set(range(1, self.sc.n_sensors + 1)) - ids
        s = self.current_s
        self.telemetry.at("network", t, lambda rr: graph_nodes(rr, self.sc, s, dead))
        self.telemetry.scalar("plots/network/live_sensors", t, float(len(live)))

    def pump(self, timeout: float, budget_s: float = 0.02) -> None:
        """Handle what has arrived, for at most budget_s: a flood must not starve supervision."""
        item = self.node.get(timeout)
        until = time.monotonic() + budget_s
        while item is not None:
            key, payload = item
            if key == WAKE:
                item = self.node.get(0)
                continue
            try:
                msg = self.codec.decode(key, payload)
            except codec.BadMessage as exc:
                self.dropped += 1
                if self.dropped % 100 == 1:
                    log.warning("recorder: dropped invalid message on %s: %s (%d so far)", key[-60:], exc,
                                self.dropped)
            else:
                self._on(msg)
            if time.monotonic() > until:
                break
            item = self.node.get(0)

    def _on(self, msg: codec.Message) -> None:
        if msg.hello:
            self.handshake.heard(msg.body["role"])
        elif msg.kind == "health":
            self.health[msg.body["role"]] = msg.body
        elif msg.kind == "x":
            self.x[msg.t] = msg.body["x"]
        elif msg.kind == "status":
            if self.first_status_at is None:
                self.first_status_at = time.monotonic()
                self.telemetry.go.set()
            self.status[msg.t] = msg.body
            self.complete = self.complete or msg.body["done"]
        for t in sorted(set(self.x) & set(self.status)):
            self._tick(t, self.x.pop(t), self.status.pop(t))

    def _tick(self, t: int, x: np.ndarray, st: dict) -> None:
        tel = self.telemetry
        self.est_error = float(np.linalg.norm(st["xhat_s"] - x))
        tel.scalar("plots/error/estimation", t, self.est_error)
        tel.scalar("plots/error/tracking", t, float(np.linalg.norm(x - st["r"])))
        if st["s"] != self.current_s:
            self.current_s = s = st["s"]
            tel.text("events", t, f"s(t) = sensor {s}")
            dead = {i for i in range(1, self.sc.n_sensors + 1) if i - 1 not in self.live_sensors}
            tel.at("network", t, lambda rr: graph_nodes(rr, self.sc, s, dead))
        tel.end_tick()
        self.last_tick = max(self.last_tick, t)
        self.last_status = st

    def close(self) -> None:
        try:
            self.events.close()
            self.telemetry.close()
        finally:
            self.node.close()


def log_static_scene(rec: Recorder) -> None:
    """Task balls, references, the sensor graph and the layout: logged once by the recorder."""
    from bus.telemetry_scene import blueprint, scene

    for entity, factory in scene(rec.sc):
        rec.telemetry.static(entity, factory)
    rec.telemetry.blueprint(lambda rr: blueprint(rr, rec.sc))


def run_cluster(sc: Scenario, opts: UpOptions, run_dir: Path, run_id: str,
                stop: StopFlag) -> tuple[Cluster, Outcome, int]:
    """Run the cluster to its end; returns it, the outcome and how many invalid messages the recorder dropped."""
    started = time.monotonic()
    cluster = Cluster(sc, opts, run_dir, run_id)
    shutil.copyfile(sc.source, run_dir / "scenario.toml")
    recorder = controller = None
    outcome = Outcome(EXIT_FAILED, "did not start")
    try:
        cluster.start_rerun()
        cluster.start_router()
        cluster.start_roles()
        recorder = Recorder(cluster)
        controller = Controller(cluster, recorder, opts.faults, cluster.restart)
        if cluster.viewer_url:
            print(f"tasknet: live view at {cluster.viewer_url}", flush=True)
        elif cluster.rerun_url and opts.rerun != "save":
            print(f"tasknet: Rerun gRPC at {cluster.rerun_url}", flush=True)
        outcome = supervise(cluster, recorder, controller, stop, started)
    except (RuntimeError, OSError, ValueError, zenoh.ZError) as exc:   # a server that would not start, a port
        outcome = Outcome(EXIT_FAILED, f"cannot run the cluster: {exc}")
    finally:
        if controller is not None:
            controller.close()
            controller.resume_all()
        if recorder is not None:
            if recorder.telemetry.url and recorder.first_status_at is not None:
                log_static_scene(recorder)
            recorder.close()
        if outcome.code == 0:
            _reap(cluster.children, 15.0, kill=False)   # they end by themselves after the last tick
        killed = cluster.stop_children()
        cluster.stop_servers()
        cluster.finish_recording()
        if killed and outcome.code == 0:
            outcome = Outcome(EXIT_FAILED, f"had to kill {', '.join(killed)} after the run", outcome.startup_s)
    return cluster, outcome, recorder.dropped if recorder is not None else 0


def supervise(cluster: Cluster, rec: Recorder, control: Controller, stop: StopFlag, started: float) -> Outcome:
    sc = cluster.sc
    progress = _Progress(cluster.opts.progress and sys.stderr.isatty(), sc.horizon)
    startup = None
    lost: list[str] = []

    def outcome(code: int, message: str) -> Outcome:
        progress.close()
        restarted = tuple(sorted({c.name for c in cluster.retired}))
        return Outcome(code, message, startup, tuple(dict.fromkeys(lost)), restarted)

    while True:
        if stop.is_set():
            name = signal.Signals(stop.signal).name if stop.signal else "a signal"
            return outcome(EXIT_INTERRUPTED, f"interrupted by {name}: stopped every process, records kept")
        rec.pump(0.05)
        control.pump()
        rec.check_membership(lambda: {int(c.name[7:]) - 1 for c in cluster.children
                                      if c.name.startswith("sensor/") and c.proc.poll() == 0})
        if not rec.handshake.ready:
            rec.handshake.tick()
        if startup is None and rec.first_status_at is not None:
            startup = rec.first_status_at - started
        progress.show(rec)
        for child in list(cluster.children):
            code = child.proc.poll()
            if code is None or child.reported:
                continue
            child.reported = True
            if child.name == "center" and code == 0:
                return outcome(0, "complete")
            if code != 0 and child.name.startswith("sensor/"):
                # a sensor may die (killed by hand, or a fault): its neighbours leave it out, the run goes on
                lost.append(child.name)
                rec.event(max(rec.last_tick, 0), f"{child.name} died (exit code {code}); the run goes on "
                                                 "without it", "WARN")
                continue
            if code != 0:
                return outcome(EXIT_FAILED, f"{child.name} exited with code {code} (see {child.log_path})")
        if startup is None and time.monotonic() - started > cluster.opts.ready_timeout_s:
            return outcome(EXIT_FAILED, f"the cluster did not reach tick 0 in {cluster.opts.ready_timeout_s:g} s "
                           f"(see {cluster.logs})")


class _Progress:
    """The live line of `tasknet up`: tick, eta, s(t), estimation error, ticks/s."""

    def __init__(self, enabled: bool, horizon: int) -> None:
        self.line = ProgressLine(enabled, min_interval_s=0.25)
        self.horizon = horizon
        self.mark: tuple[float, int] | None = None
        self.rate = 0.0

    def show(self, rec: Recorder) -> None:
        if not self.line.enabled or rec.last_tick < 0:
            return
        now = time.monotonic()
        if self.mark is not None and now - self.mark[0] >= 0.25:
            self.rate = (rec.last_tick - self.mark[1]) / (now - self.mark[0])
        if self.mark is None or now - self.mark[0] >= 0.25:
            self.mark = (now, rec.last_tick)
        st = rec.last_status
        self.line.show(f"tick {rec.last_tick}/{self.horizon}  eta {st.get('eta', 0)}  s {st.get('s', '-')}  "
                       f"est.err {rec.est_error:.3g}  {self.rate:,.0f} ticks/s")

    def close(self) -> None:
        self.line.close()
