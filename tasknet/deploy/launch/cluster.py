"""The processes of a local cluster: spawn the Rerun server, the Zenoh router and the roles; stop them in order.

Every role runs `tasknet node ROLE` in its own process group, stdout/stderr
to `logs/`: forked from the launcher at start-up (deploy/launch/forked.py: the
imports are done once), a fresh interpreter (`python -m tasknet.deploy node`) for a
restart; `run.json` names the run id, the
endpoint and every PID (how `tasknet status|kill|...` and the tests find it).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tasknet.bus.access import CONTROL, OBSERVER, RECORDER, ROUTER, access_control
from tasknet.bus.keys import Keys
from tasknet.bus.security import AUDIT_ENV
from tasknet.deploy.hosts.emulation import Emulation
from tasknet.deploy.hosts.netns import enter
from tasknet.deploy.hosts.placement import Hosts
from tasknet.deploy.launch import lifeline
from tasknet.deploy.launch import rerun_server as rrs
from tasknet.deploy.launch.credentials import make_credentials
from tasknet.deploy.launch.forked import ForkedProcess, can_fork, fork_node, forking, preload
from tasknet.deploy.launch.freezes import GRACE_S
from tasknet.deploy.launch.lifeline import launcher_env
from tasknet.deploy.launch.plan import RunArgs, local_router, node_argv
from tasknet.deploy.launch.topology import Placement, endpoint, node_names, placements, sensor_neighbours
from tasknet.model.faults import Fault
from tasknet.model.plan import FaultPlan
from tasknet.model.system import Scenario
from tasknet.model.validate import run_label

log = logging.getLogger("tasknet.up")
RESTART_GRACE_S = 3.0   # a restarted sensor's old process is given this long to end (and write out its records)


@dataclass
class UpOptions:
    run: int = 0
    seed: int | None = None
    out: Path | None = None
    topology: str = "router"           # or "peer", "graph" (deploy/launch/topology.py)
    rerun: str = "save"                # save | viewer | web | url | none
    rerun_url: str | None = None
    deadline_s: float = 10.0
    ready_timeout_s: float = 120.0
    progress: bool = True
    period_s: float | None = None      # realtime mode (--realtime --period MS); None: lock-step
    faults: tuple[Fault, ...] = ()     # scripted: the scenario's [[faults]] and --faults FILE
    bound: str | None = None           # --bound: overrides the scenario's bounds.kind
    fork: bool = True                  # roles forked from the launcher (launch/forked.py); False: fresh interpreters
    secure: bool = True                # TLS + logins + access control (bus/security.py); False: --insecure
    audit: bool = False                # log every access-control decision; the summary counts denials
    tls: bool = False                  # router topology: mutual TLS as well as logins (peers always use TLS)
    hosts: Hosts | None = None         # --hosts: emulated hosts, one namespace and router each (hosts/emulation.py)
    relay_telemetry: bool = True       # sensors' Rerun rows over the bus to the recorder (bus/telemetry.py)
    grace_s: float = GRACE_S           # a frozen or cut-off role is waited for this long (deploy/launch/freezes.py)
    exact_outages: bool = True         # scripted kill/restart, pause/resume pairs at exact steps (I32); False: live
    hold_at: int | None = None         # --hold-at: lock-step, the run holds at this tick until go (bus/hold.py)

    @property
    def uses_tls(self) -> bool:
        return self.secure and (self.tls or self.topology != "router")


@dataclass
class Child:
    name: str
    proc: subprocess.Popen | ForkedProcess
    log_path: Path
    reported: bool = False    # its exit has been handled by the supervisor

    def alive(self) -> bool:
        return self.proc.poll() is None


def new_run_id(sc: Scenario) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{run_label(sc.name)}-{secrets.token_hex(2)}"


class RunProcesses:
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
        self.ports: dict[str, int] = {}     # peer / graph: each node's own listening port
        self.rerun_url: str | None = None
        self.viewer_url: str | None = None
        self.keys = Keys(run_id)
        self.started_at = time.time()
        self.credentials: Path | None = None   # the run's credentials folder (secure runs)
        self._plan: FaultPlan | None = None   # the run's fault plan (fault_plan), and whether plan.json is written
        self._plan_written = False
        self.emulation = Emulation(self, opts.hosts) if opts.hosts is not None else None

    # ------------------------------------------------------------- start

    def _spawn(self, name: str, argv: list[str], into: list[Child], fork: bool = False,
               foreign: bool = False, netns: str | None = None) -> Child:
        """Start argv as `name`; fork: argv is a `python -m tasknet.deploy ...` command, run in a forked child.

        netns: in that network namespace (an emulated host): a forked child enters it, a program is
        run by `ip netns exec`.  Every child dies with the launcher (deploy/launch/lifeline.py): ours arm that
        themselves, a foreign program (foreign=True: Rerun, stopped by SIGINT so it finishes its file)
        is armed here."""
        launcher = os.getpid()
        log_path = self.logs / f"{name.replace('/', '-')}.log"
        env = launcher_env(dict(os.environ, PYTHONUNBUFFERED="1", **({AUDIT_ENV: "1"} if self.opts.audit else {})))
        if self.emulation is not None:
            env.update(self.emulation.node_env())
        if fork:
            proc: subprocess.Popen | ForkedProcess = fork_node(argv[3:], log_path, env,
                                                               (lambda: enter(netns)) if netns else None)
        else:
            if netns:
                argv = ["ip", "netns", "exec", netns, *argv]
            with open(log_path, "ab") as handle:
                # own process group: Ctrl-C reaches the launcher only, which stops children in order
                # a program that is not ours (Rerun) gets its lifeline here: nothing runs a thread yet
                arm_here = (lambda: lifeline.arm(signal.SIGINT, launcher)) if foreign else None
                proc = subprocess.Popen(argv, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        process_group=0, env=env, cwd=os.getcwd(), preexec_fn=arm_here)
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
            child = self._spawn("rerun" if k == 0 else "rerun-viewer", argv, self.servers, foreign=True)
            if k == 0 and not rrs.wait_for_port(port, 15.0, child.proc):
                raise RuntimeError(f"the Rerun server did not start (see {child.log_path})")
        if mode != "save":
            self._spawn("rerun-saver", rrs.saver_command(rrd, port), self.servers, foreign=True)
        self.rerun_url = rrs.grpc_url(port)
        if mode == "web":
            self.viewer_url = rrs.web_viewer_url(web_port, port)

    def placement(self, name: str, rejoining: bool = False) -> Placement:
        """Where `name` (a node, or "recorder") listens and what it connects to in this run's topology."""
        if self.emulation is not None:   # every node a client of its own host's router
            return Placement("client", connect=(self.endpoint if name == "recorder" else
                                                local_router(self.opts.uses_tls),))
        return placements(self.opts.topology, self.sc, self.endpoint, self.ports,
                          frozenset({name}) if rejoining else frozenset(), self.opts.uses_tls)[name]

    def issue_credentials(self) -> None:
        """Secure runs: a CA, a certificate and password per role, the access rules (deploy/launch/credentials.py)."""
        if not self.opts.secure:
            return
        folder = self.run_dir / "credentials"
        if folder.exists():   # a run directory used before: its old identities must not work here
            shutil.rmtree(folder)
        roles = node_names(self.sc) + [RECORDER, CONTROL, OBSERVER]
        # a router knows each client by its login; peers know each other by their certificates
        acl = access_control(self.keys, roles + ([ROUTER] if self.emulation else []), sensor_neighbours(self.sc),
                             self.sc.L,
                             by="usernames" if self.opts.topology == "router" else "cert_common_names")
        self.credentials = make_credentials(folder, self.run_id, roles + [ROUTER], acl)

    def start_router(self) -> None:
        port = rrs.free_port()
        self.endpoint = endpoint(port, self.opts.uses_tls)
        self.ports = {name: rrs.free_port() for name in node_names(self.sc)} if self.opts.topology != "router" else {}
        if self.emulation is not None:
            self.endpoint = self.emulation.start(self.opts.uses_tls)
        elif self.opts.topology == "router":
            argv = [sys.executable, "-m", "tasknet.deploy.launch.router", "--listen", self.endpoint,
                    *self._credentials_argv()]
            self.router = self._spawn("router", argv, self.servers)
            if not rrs.wait_for_port(port, 15.0, self.router.proc):
                raise RuntimeError(f"the Zenoh router did not start (see {self.router.log_path})")

    def child(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def restart(self, name: str, extra: Sequence[str] = ()) -> int:
        """End sensor `name` if it still runs (SIGTERM: it writes out its records, else SIGKILL after
        RESTART_GRACE_S) and start a fresh process that rejoins the run (`extra`: more of its arguments); its pid."""
        old = self.child(name)
        if old is not None:
            if old.alive():   # (ended as a stop ends it: the rows it has not written out yet are the audit's)
                send_signal(old.proc, signal.SIGTERM)
                send_signal(old.proc, signal.SIGCONT)
                try:
                    old.proc.wait(timeout=RESTART_GRACE_S)
                except subprocess.TimeoutExpired:
                    send_signal(old.proc, signal.SIGKILL)
                    old.proc.wait(timeout=10)
            old.reported = True
            self.children.remove(old)
            self.retired.append(old)
        sensor_id = int(name.split("/")[1])
        child = self._spawn(name, self.node_argv("sensor", sensor_id, rejoining=True) + ["--rejoin", *extra],
                            self.children, netns=self.netns(name))
        self.write_run_file()
        return child.proc.pid

    def _credentials_argv(self) -> list[str]:
        return ["--credentials", str(self.credentials)] if self.credentials else []

    def run_args(self) -> RunArgs:
        """What every node of this run is told (deploy/launch/plan.py)."""
        o = self.opts
        return RunArgs(self.run_dir / "scenario.toml", self.run_id, self.records, o.run, o.deadline_s, o.seed,
                       o.period_s, self.rerun_url, self.credentials, o.bound, relay_telemetry=o.relay_telemetry,
                       grace_s=o.grace_s, fault_plan=self.write_fault_plan(), hold_at=o.hold_at)

    def fault_plan(self) -> FaultPlan:
        """The run's scripted faults as each role applies them, by step (model/plan.py), made once: outages at their
        exact steps in lock-step unless the run keeps them live (`tasknet chaos`: SIGKILL and SIGSTOP at their ticks,
        the rejoin by wall time; I32, I33)."""
        if self._plan is None:
            o = self.opts
            self._plan = FaultPlan.of(o.faults, self.sc, o.exact_outages and o.period_s is None,
                                      o.hosts.where if o.hosts else None)
        return self._plan

    def amend_fault_plan(self, plan: FaultPlan) -> None:
        """The run's plan from now on (a live amendment, model/plan.FaultPlan.amended), written again: a sensor
        restarted later reads the plan as it is now."""
        self._plan, self._plan_written = plan, False
        if self.write_fault_plan() is None:
            (self.run_dir / "plan.json").unlink(missing_ok=True)

    def write_fault_plan(self) -> Path | None:
        """plan.json in the run folder, written once, for every node to read its part; None when there is none."""
        plan, path = self.fault_plan(), self.run_dir / "plan.json"
        if plan.empty:
            return None
        if not self._plan_written:
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(plan.to_json(), indent=1) + "\n")
            os.replace(tmp, path)
            self._plan_written = True
        return path

    def node_argv(self, role: str, sensor_id: int | None = None, rejoining: bool = False) -> list[str]:
        place = self.placement(f"sensor/{sensor_id}" if role == "sensor" else role, rejoining)
        return [sys.executable, "-m", "tasknet.deploy", *node_argv(self.run_args(), role, place, sensor_id)]

    def netns(self, name: str) -> str | None:
        """The namespace of node `name`'s emulated host (None: this machine's own)."""
        return self.emulation.ns_of(name) if self.emulation is not None else None

    def start_roles(self) -> None:
        """Plant, center, sensors: forked when this process may still fork (no thread, no session yet)."""
        fork = self.opts.fork and can_fork()
        if fork:
            preload()
        with forking() if fork else contextlib.nullcontext():
            self._start_roles(fork)
        self.write_run_file()

    def _start_roles(self, fork: bool) -> None:
        self._spawn("plant", self.node_argv("plant"), self.children, fork, netns=self.netns("plant"))
        self._spawn("center", self.node_argv("center"), self.children, fork, netns=self.netns("center"))
        for i in range(1, self.sc.n_sensors + 1):
            name = f"sensor/{i}"
            self._spawn(name, self.node_argv("sensor", i), self.children, fork, netns=self.netns(name))

    def write_run_file(self) -> None:
        """run.json: how other terminals (and tests) find this run: endpoint, run id, processes."""
        info = {"run_id": self.run_id, "endpoint": self.endpoint, "topology": self.opts.topology,
                "credentials": str(self.credentials) if self.credentials else None, "audit": self.opts.audit,
                "listen": {name: endpoint(port, self.opts.uses_tls) for name, port in self.ports.items()},
                "launcher_pid": os.getpid(), "rerun_url": self.rerun_url, "viewer_url": self.viewer_url,
                "pids": {c.name: c.proc.pid for c in self.children + self.servers},
                # how it was started, for `tasknet report` of a run whose launcher died (deploy/results/finish.py)
                "started_at": self.started_at, "run": self.opts.run, "seed": self.opts.seed,
                "bound": self.opts.bound or self.sc.bound_kind,
                "period_ms": None if self.opts.period_s is None else 1000 * self.opts.period_s,
                "faults": [f.describe() + f" at tick {f.tick}" for f in self.opts.faults],
                "hosts": self.opts.hosts.as_dict() if self.opts.hosts else None,
                "namespaces": self.emulation.lab.created if self.emulation else []}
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
                send_signal(child.proc, signal.SIGTERM)
                send_signal(child.proc, signal.SIGCONT)   # a paused process acts on SIGTERM only once resumed
        return reap(self.children, grace_s)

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
        # routers and relays first (roles are gone), then Rerun: SIGINT makes the saver finish its file
        ours = [c for c in self.servers if c.name.startswith(("router", "relay"))]
        for child in ours:
            if child.alive():
                send_signal(child.proc, signal.SIGTERM)
        reap(ours, 5.0)
        for child in self.servers:
            if child not in ours and child.alive():
                send_signal(child.proc, signal.SIGINT)
        reap([c for c in self.servers if c not in ours], 10.0)
        if self.emulation is not None:
            left = self.emulation.stop()
            if left:
                log.warning("could not remove the namespaces %s", ", ".join(left))


def send_signal(proc: subprocess.Popen, sig: int) -> None:
    try:
        proc.send_signal(sig)
    except ProcessLookupError:
        pass


def reap(children: list[Child], grace_s: float, kill: bool = True) -> list[str]:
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

