"""`tasknet up`: a local cluster of the scenario, supervised, with a live progress line and merged records.

Start order: Rerun server (telemetry must exist before anyone connects),
Zenoh router, then plant, center and N sensors as fresh interpreters, then
the launcher's own session (the recorder).  Tick 0 is released by the center
once every role holds its `ready` token (each has heard from every sender it
reads).  The run ends when the center completes; Ctrl-C or SIGTERM stops every
child, and the records are merged and kept either way.
"""

from __future__ import annotations

import logging
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from tasknet.bus.runtime import EXIT_KILLED_AS_SCRIPTED, start_timeout
from tasknet.bus.session import StopFlag
from tasknet.deploy.cli.progress import ProgressLine
from tasknet.deploy.launch.cluster import RunProcesses, UpOptions, new_run_id, reap
from tasknet.deploy.launch.controller import Controller
from tasknet.deploy.launch.keepup import keep_up
from tasknet.deploy.launch.recorder import Recorder, log_static_scene
from tasknet.deploy.launch.verdict import SensorsGone, Watch, failure, plant_still
from tasknet.deploy.results.finish import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OVERLOADED, outcome_kind
from tasknet.model.system import Scenario, kept_text

__all__ = ["EXIT_OVERLOADED", "UpOptions", "new_run_id", "outcome_kind", "run_cluster"]

log = logging.getLogger("tasknet.up")

OBSERVER_BACKLOG = 200      # messages queued at the launcher: past this its view of the plant's tick is stale
# The launcher wakes for every message it records (x(t) and status(t): ~2 a tick); the checks of the
# children, the verdict, membership and the progress line run at most this often.  50 ms is far inside
# every verdict's seconds; run at every wake-up they made the launcher's tick cost 0.79 ms, not 0.58.
SUPERVISE_EVERY_S = 0.05


@dataclass
class Outcome:
    code: int
    message: str
    startup_s: float | None = None
    lost: tuple[str, ...] = ()     # sensors that died during the run (the run went on)
    restarted: tuple[str, ...] = ()


def run_cluster(sc: Scenario, opts: UpOptions, run_dir: Path, run_id: str,
                stop: StopFlag) -> tuple[RunProcesses, Outcome, int]:
    """Run the cluster to its end; returns it, the outcome and how many invalid messages the recorder dropped."""
    started = time.monotonic()
    cluster = RunProcesses(sc, opts, run_dir, run_id)
    text = kept_text(sc)   # what the launcher parsed, even if the file changed since: the roles read this
    if text is None:
        shutil.copyfile(sc.source, run_dir / "scenario.toml")
    else:
        (run_dir / "scenario.toml").write_text(text, encoding="utf-8")
    recorder = controller = None
    outcome = Outcome(EXIT_FAILED, "did not start")
    try:
        cluster.start_rerun()
        cluster.issue_credentials()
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
        if outcome.code == 0:
            reap(cluster.children, 15.0, kill=False)   # they end by themselves after the last tick
        killed = cluster.stop_children()
        if recorder is not None:   # (after the roles: a sensor sends its last relayed rows as it stops)
            recorder.drain()
            if recorder.telemetry.url and recorder.first_status_at is not None:
                log_static_scene(recorder, final=True)
            recorder.close()
        cluster.stop_servers()
        cluster.finish_recording()
        if killed and outcome.code == 0:
            outcome = Outcome(EXIT_FAILED, f"had to kill {', '.join(killed)} after the run", outcome.startup_s)
    return cluster, outcome, recorder.dropped if recorder is not None else 0


def supervise(cluster: RunProcesses, rec: Recorder, control: Controller, stop: StopFlag, started: float) -> Outcome:
    sc = cluster.sc
    progress = _Progress(cluster.opts.progress and sys.stderr.isatty(), sc.horizon, cluster.opts.period_s,
                         cluster.opts.secure)
    startup = None
    lost: list[str] = []
    sensors_gone = SensorsGone()
    freezes = control.freezes

    def outcome(code: int, message: str) -> Outcome:
        progress.close()
        restarted = tuple(sorted({c.name for c in cluster.retired}))
        return Outcome(code, message, startup, tuple(dict.fromkeys(lost)), restarted)

    checked = 0.0
    while True:
        if stop.is_set():
            name = signal.Signals(stop.signal).name if stop.signal else "a signal"
            return outcome(EXIT_INTERRUPTED, f"interrupted by {name}: stopped every process, records kept")
        rec.pump(SUPERVISE_EVERY_S, stop_at=control.next_tick())
        control.pump()
        if time.monotonic() - checked < SUPERVISE_EVERY_S:
            continue
        checked = time.monotonic()
        freezes.check(cluster.children, control.paused)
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
                if not any(c.alive() or c.proc.poll() == 0 for c in cluster.children if c.name.startswith("sensor/")):
                    # (it ran open loop since the last one went, faster than the 3 s rule could see)
                    return outcome(EXIT_FAILED, "every sensor is lost: the center ran open loop to the end")
                return outcome(0, "complete")
            if code != 0 and startup is None:   # tick 0 waits for every role: fail now, not at the timeout
                return outcome(EXIT_FAILED, f"{child.name} exited before tick 0 (code {code}): "
                                            f"{_last_line(child.log_path)}")
            if child.name.startswith("sensor/"):
                control.announce_gone(child.name)   # (its neighbours and the center need not wait out a freeze)
            if code != 0 and child.name.startswith("sensor/"):
                # a sensor may die (killed by hand, or a fault): its neighbours leave it out, the run goes on
                lost.append(child.name)
                how = "stopped at its scripted kill" if code == EXIT_KILLED_AS_SCRIPTED else f"died (exit code {code})"
                rec.event(max(rec.last_tick, 0), f"{child.name} {how}; the run goes on without it", "WARN")
                continue
            if code != 0:
                return outcome(EXIT_FAILED, f"{child.name} exited with code {code} (see {child.log_path})")
        reason = failure(_watch(cluster, rec, control, sensors_gone))
        if reason is not None:
            rec.event(max(rec.last_tick, 0), f"run failed: {reason}", "WARN")
            return outcome(EXIT_FAILED, reason)
        ready_s = max(cluster.opts.ready_timeout_s, start_timeout(sc.n_sensors) + 5)   # (after the nodes' own)
        if startup is None and time.monotonic() - started > ready_s:
            return outcome(EXIT_FAILED, f"the cluster did not reach tick 0 in {ready_s:g} s "
                           f"(see {cluster.logs})")


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return f"see {path}"
    return (lines[-1][-200:] if lines else "no output") + f" (see {path})"


def _watch(cluster: RunProcesses, rec: Recorder, control: Controller, sensors_gone: SensorsGone) -> Watch:
    now = time.monotonic()
    # paused on purpose or frozen from outside (deploy/launch/freezes.py): its silence is not a loss -- the frozen one
    # has its grace -- and its clocks restart when it continues
    frozen = {name: s for name in list(control.freezes.since) if (s := control.freezes.frozen_for(name)) is not None}
    held = control.paused | frozen.keys()
    if "plant" in held:
        rec.plant_moved_at = now
    for role in held & rec.gone_since.keys():
        rec.gone_since[role] = now
    router = cluster.router
    router_exit = router.proc.poll() if router is not None else None
    if cluster.emulation is not None:   # a host's router: its host is cut off from the run
        died = cluster.emulation.router_exit()
        router_exit = died[1] if died else None
    return Watch(router_exit=router_exit,
                 gone_for={role: now - t for role, t in rec.gone_since.items()},
                 running={c.name for c in cluster.children if c.alive()},
                 paused=set(control.paused) | ({"plant"} if control.hold.at is not None else set()),
                 started=rec.first_status_at is not None, complete=rec.complete, plant_tick=rec.plant_tick,
                 plant_still_s=plant_still(now, rec.plant_moved_at, rec.first_status_at,
                                           len(rec.node.mailbox.samples), OBSERVER_BACKLOG),
                 live_sensors=len(rec.live_sensors),
                 sensors_gone_s=sensors_gone.seconds(len(rec.live_sensors)) if rec.sensors_seen else 0.0,
                 deadline_s=cluster.opts.deadline_s, period_s=cluster.opts.period_s, grace_s=cluster.opts.grace_s,
                 frozen=frozen)


class _Progress:
    """The live line of `tasknet up`: tick, eta, s(t), estimation error, ticks/s."""

    def __init__(self, enabled: bool, horizon: int, period_s: float | None, secure: bool = True) -> None:
        self.line = ProgressLine(enabled, min_interval_s=0.25)
        self.insecure = "" if secure else "  INSECURE"
        self.horizon = horizon
        self.period_ms = None if period_s is None else 1000 * period_s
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
        realtime = ""
        if self.period_ms is not None:
            live = keep_up({role: h.get("stats", {}) for role, h in rec.health.items()}, self.period_ms)
            behind = max((rec.last_tick - h.get("t", rec.last_tick) for r, h in rec.health.items()
                          if r.startswith("sensor/")), default=0)
            realtime = f"  late {100 * live.late_fraction:.1f} %  skipped {live.skipped}  behind {behind}"
        self.line.show(f"tick {rec.last_tick}/{self.horizon}  eta {st.get('eta', 0)}  s {st.get('s', '-')}  "
                       f"est.err {rec.est_error:.3g}  {self.rate:,.0f} ticks/s{realtime}{self.insecure}")

    def close(self) -> None:
        self.line.close()
