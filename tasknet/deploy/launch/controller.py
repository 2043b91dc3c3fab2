"""The launcher's control plane: requests from other terminals, scripted faults at their ticks, holds, and the
books (`status`, the membership report after every change); what each fault does to the nodes is
deploy/launch/live_actions.py.

Requests arrive on the Zenoh queryable `launcher/control` (bus/keys.py) as JSON {"action": ..., "node": ..., and
the fields of its kind} -- read as a faults file's entry is (model/faults.live_fault) -- and are answered with JSON
{"ok": bool, "message": str} (or the status for "status").  The queryable callback only queues the query; the
supervisor loop applies it, so every action runs on the launcher's main thread.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import time
from collections.abc import Callable

import zenoh

from tasknet.bus import codec
from tasknet.bus.health import Phase
from tasknet.bus.keys import role_name
from tasknet.deploy.launch.freezes import Freezes
from tasknet.deploy.launch.hold import GO, HOLD, RunHold
from tasknet.deploy.launch.live_actions import LiveActions, signal_pid
from tasknet.model.faults import ACTIONS, Fault, FaultError, live_fault
from tasknet.model.kinds import KINDS, PLANNED
from tasknet.model.membership import membership_report
from tasknet.model.plan import KIND_OF_PART
from tasknet.model.schedule import is_link_loss, is_own_loss, sensor_index

log = logging.getLogger("tasknet.control")

STATUS = "status"
QUIET_WAIT_S = 5.0   # a fault at a hold waits at most this long for every node to wait there
PARTITION_WAIT_S = 15.0   # an exact partition waits at most this long for its host's sensors to idle


class Controller(LiveActions):
    def __init__(self, cluster, recorder, faults: tuple[Fault, ...], restart: Callable[..., int]) -> None:
        self.cluster, self.rec = cluster, recorder
        self.pending = sorted(faults, key=lambda f: f.tick)
        self.scripted = frozenset(faults)
        self.plan_faults = list(faults)   # what the plan's parts of model/kinds/ are made of: scripted, then live
        # scripted link cuts and link losses: the sensors apply them at their steps (the run's plan, model/plan.py;
        # I26, I27); a scripted lossy link's latency is still sent (it only costs time)
        self.scripted_cuts = {f for f in faults if f.peer and f.action == "cut"}
        self.scripted_losses = {f for f in faults if is_link_loss(f) or is_own_loss(f)}   # (own: I30)
        # scripted kills for good: the sensor stops itself once its step before is done (the run's plan, I29)
        plan = cluster.fault_plan()
        self.scripted_kills = {Fault(k, "kill", f"sensor/{j + 1}") for j, k in plan.kills.items()}
        # ... and killed to be restarted: it stops itself the same way, and rejoins at its restart's tick (I32)
        outages, paused = plan.outages, plan.paused
        self.scripted_outages = {Fault(k, "kill", f"sensor/{i + 1}"): r for i, (k, r) in outages.items()
                                 if i not in paused}
        # ... and paused to be resumed: it idles by itself and rejoins at its resume's tick (no SIGSTOP, I32)
        self.scripted_pauses = {f"sensor/{i + 1}": outages[i] for i in paused}
        # a host partitioned and reconnected by script: its sensors idle from the partition's step and rejoin at the
        # reconnect's; its links go down only once they idle (I33)
        self.exact_partitions = _exact_partitions(faults, cluster.opts.hosts, outages, paused)
        self._deferred_since: float | None = None
        self.restart_child = restart
        self.node_actions = self._node_actions()
        self.requests: queue.SimpleQueue = queue.SimpleQueue()
        self.queryable = recorder.node.session.declare_queryable(cluster.keys.control(), self.requests.put)
        self.paused: set[str] = set()
        self.freezes = Freezes(cluster.opts.grace_s, lambda text, level="INFO": recorder.event(
            max(recorder.last_tick, 0), text, level))
        self.resume_at: dict[str, float] = {}   # pause ... for_s: node -> monotonic time of its resume
        self.thaw_at: dict[str, float] = {}     # freeze ... for_s: node -> monotonic time of its SIGCONT
        self.delays: dict[str, tuple[float, float, float]] = {}
        self.link_faults: dict[tuple[str, str], str] = {}   # (sender, receiver) -> "cut" or a delay
        self.applied: list[dict] = []
        self.hold = RunHold(cluster, recorder)
        self.idle_hosts: dict[str, list[str]] = {}   # a host partitioned at a hold -> its sensors, idle until reconnect

    # ----------------------------------------------------------------- loop

    def next_tick(self) -> int | None:
        """The tick of the next scripted fault (the recorder pauses there for it), None if none is left."""
        return self.pending[0].tick if self.pending else None

    def pump(self) -> None:
        """Timed resumes that are due, scripted faults whose tick the center has reached, then the requests."""
        now = time.monotonic()
        self.hold.retell()
        for node, at in list(self.resume_at.items()):
            if now >= at:
                del self.resume_at[node]
                if node in self.paused:
                    self.apply(Fault(max(self.rec.reached(), 0), "resume", node), "its pause is over")
        for node, at in list(self.thaw_at.items()):   # a freeze's end: SIGCONT, as whoever froze it would
            if now >= at:
                del self.thaw_at[node]
                child = self.cluster.child(node)
                if child is not None and child.alive():
                    signal_pid(child.proc.pid, signal.SIGCONT)
        while self.pending and self.rec.reached() >= self.pending[0].tick:
            if self._held_back(self.pending[0], now):
                break
            fault = self.pending.pop(0)
            try:
                self.apply(fault, f"scripted for tick {fault.tick}")
            except FaultError as exc:
                self.rec.event(self.rec.reached(), f"scripted {fault.describe()} not applied: {exc}", "WARN")
        while True:
            try:
                query = self.requests.get_nowait()
            except queue.Empty:
                return
            self._answer(query)

    def _held_back(self, fault: Fault, now: float) -> bool:
        """An exact partition waits until its host's sensors idle (their step before it done, I33), so cutting their
        links changes nothing they compute; at most PARTITION_WAIT_S."""
        sensors = self.exact_partitions.get(fault.host) if fault.action == "partition" else None
        if not sensors:
            return False
        if self._deferred_since is None:
            self._deferred_since = now
        idle = all(self.rec.stats_of(n).get("phase") == Phase.PAUSED for n in sensors)
        if idle or now - self._deferred_since > PARTITION_WAIT_S:
            self._deferred_since = None
            return False
        return True

    def _answer(self, query: zenoh.Query) -> None:
        try:
            req = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            if not isinstance(req, dict):
                raise FaultError("a request is a JSON object")
            if req.get("action") == STATUS:
                reply = {"ok": True, **self.status()}
            elif req.get("action") in (HOLD, GO):
                reply = {"ok": True, "message": self.hold.request(req["action"], req.get("tick"))}
            else:
                reply = {"ok": True, "message": self.apply(self.fault_from(req), "requested")}
        except (FaultError, ValueError) as exc:
            reply = {"ok": False, "message": str(exc)}
        try:
            query.reply(query.key_expr, json.dumps(reply, default=float))
        finally:
            query.drop()

    def fault_from(self, req: dict) -> Fault:
        """A request as the fault it asks for now: read as a faults file's entry is (model/faults.live_fault),
        then what its kind asks of a live one (a freeze within the run's grace)."""
        action = req.get("action")
        if action not in ACTIONS:
            raise FaultError(f"unknown action {action!r}: use one of {', '.join(ACTIONS)}, hold, go or status")
        sc = self.cluster.sc
        fault = live_fault(req, self.now(), sc.n_sensors, sc.horizon)
        KINDS[action].check_live(fault, self.cluster.opts.grace_s)
        return fault

    # ----------------------------------------------------------------- actions

    def apply(self, fault: Fault, why: str) -> str:
        """Do it; the event goes to the records and the Rerun text log at the tick reached (held: once every node
        waits at the hold, so it acts from the hold's step on)."""
        action, node = fault.action, fault.node
        self._until_quiet()
        if fault.host:
            done, node = self._host(fault), fault.host
        elif fault.peer:
            done = self._link(fault)
        elif action in PLANNED and fault in self.scripted:   # (in the plan: the nodes apply it by step)
            done = f"{fault.describe()}, as scripted: from step {fault.tick}, by the run's fault plan"
        elif action in PLANNED:
            done = f"{fault.describe()} from step {fault.tick}"
        else:
            done = self.node_actions[action](fault)
        if fault not in self.scripted and (told := self._amend_plan(fault)):
            done += f" (the run's fault plan amended: {', '.join(told)} told)"
        t = self.now()
        if fault.peer or action == "heal":   # the graph view draws the links in use
            self.rec.show_links({frozenset(int(r.split("/")[1]) for r in pair)
                                 for pair, what in self.link_faults.items() if what == "cut"})
        self.rec.event(t, f"{done} ({why})", "WARN", action, node)
        self.applied.append({"t": t, "action": action, "node": node, "why": why})
        return f"{done} at tick {t}"

    def _amend_plan(self, fault: Fault) -> list[str]:
        """A live fault that changes a part of the plan (model/kinds/: a slow clock, or the heal that ends one):
        the plan made anew with it and written again, and each sensor whose rules changed told its part's rules;
        they act by step, so at a hold from exactly the hold's step, as the same fault in a file would (I36)."""
        before = self.cluster.fault_plan()
        amended = before.amended([*self.plan_faults, fault])
        told: list[str] = []
        for part in sorted(set(before.parts) | set(amended.parts)):
            changed = set(before.parts.get(part, ())) ^ set(amended.parts.get(part, ()))
            if not changed:
                continue
            text = KIND_OF_PART[part].text(amended.parts.get(part, ()))
            if len(text) > codec.MAX_PLAN_TEXT:
                raise FaultError(f"{fault.describe()}: the plan's {part} would be too long to tell the sensors "
                                 f"({len(text)} characters, at most {codec.MAX_PLAN_TEXT})")
            for i in sorted({rule.sensor for rule in changed}):
                name = role_name("sensor", i + 1)
                self.rec.node.put(self.cluster.keys.ctl(name), codec.ctl_msg("plan", part=part, text=text))
                told.append(name)
        self.plan_faults.append(fault)
        if told:
            self.cluster.amend_fault_plan(amended)
        return told

    def _until_quiet(self) -> None:
        """Held: until every running node waits at the hold (a node still finishing its step before it would be
        hit in the middle of it), QUIET_WAIT_S at most."""
        held = self.hold.held_at()
        if held is None:
            return
        deadline = time.monotonic() + QUIET_WAIT_S
        while (busy := self.hold.quiet(held, self.paused)) and time.monotonic() < deadline:
            self.rec.pump(0.05)
        if busy:
            self.rec.event(held, f"not at the hold after {QUIET_WAIT_S:g} s: {', '.join(busy)}; the fault applied "
                                 "anyway may hit them in their step before it", "WARN")

    def now(self) -> int:
        """The tick a fault applied now acts at: the hold's if the run is held, else the tick the run has reached."""
        held = self.hold.held_at()
        return held if held is not None else max(self.rec.reached(), 0)

    # ----------------------------------------------------------------- status

    def node_state(self, name: str) -> str:
        child = self.cluster.child(name)
        if child is None or not child.alive():
            return "dead"
        frozen = self.freezes.frozen_for(name)
        if frozen is not None:
            return f"frozen {frozen:.1f} s" + (" (past the grace: lost)" if name in self.freezes.lost else "")
        if name in self.paused:
            return "idle (its host is partitioned)" if any(name in on for on in self.idle_hosts.values()) else "paused"
        gone = self.rec.gone_since.get(name) if name in ("plant", "center") else \
            (None if int(name.split("/")[1]) - 1 in self.rec.live_sensors else self.rec.sensor_gone_at(name))
        # its process runs, but its token is gone: it cannot reach the run, or the run it
        return f"cut off {time.monotonic() - gone:.1f} s" if gone is not None else "alive"

    def status(self) -> dict:
        rec, sc = self.rec, self.cluster.sc
        nodes = {}
        for child in self.cluster.children:
            health = rec.health.get(child.name, {})
            state = self.node_state(child.name)
            report = {"tick": health.get("t"), **health.get("stats", {})}
            # a dead node's last report is history, not its state now
            nodes[child.name] = {"state": state, "pid": child.proc.pid,
                                 **(report if state != "dead" else {"last_report": report})}
        st = rec.last_status
        live = {i for i in range(sc.n_sensors) if self.node_state(role_name("sensor", i + 1)) == "alive"}
        return {"run_id": self.cluster.run_id, "dir": str(self.cluster.run_dir), "running": True,
                "time_mode": "realtime" if self.cluster.opts.period_s else "lockstep",
                "tick": rec.last_tick, "eta": st.get("eta"), "s": st.get("s"), "nodes": nodes,
                "membership": membership_report(sc, live).as_dict(), "faults_applied": self.applied[-20:],
                "faults_pending": [f.describe() + f" at tick {f.tick}" for f in self.pending],
                "link_faults": [f"{s} -> {r}: {what}" for (s, r), what in self.link_faults.items()],
                **self.hold.status(), **self._hosts_status()}

    def _hosts_status(self) -> dict:
        emulation = self.cluster.emulation
        if emulation is None:
            return {}
        return {"hosts": {h: emulation.hosts.nodes_on(h) for h in emulation.hosts.names},
                "host_of": emulation.hosts.where, "host_links": emulation.link_states()}

    def resume_all(self) -> None:
        """Before stopping: a paused (or frozen) process cannot act on SIGTERM."""
        for name in list(self.paused) + list(self.thaw_at):
            child = self.cluster.child(name)
            if child is not None and child.alive():
                signal_pid(child.proc.pid, signal.SIGCONT)
        self.paused.clear()
        self.thaw_at.clear()

    def close(self) -> None:
        for fault in self.pending:   # (the run ended before their tick: said, and listed in the summary)
            self.rec.event(self.rec.last_tick, f"scripted {fault.describe()} not applied: the run ended at tick "
                                               f"{self.rec.last_tick}, before its tick {fault.tick}", "WARN")
        self.pending = []
        try:
            self.queryable.undeclare()
        except zenoh.ZError as exc:
            log.debug("queryable: %s", exc)


def _exact_partitions(faults: tuple[Fault, ...], hosts, outages: dict[int, tuple[int, int]],
                      paused: set[int]) -> dict[str, list[str]]:
    """Host -> its sensors, for each scripted partition applied exactly (I33): every sensor on it idles from the
    partition's tick (model/schedule.scripted_outages kept them all)."""
    out: dict[str, list[str]] = {}
    for f in faults:
        if f.action != "partition" or hosts is None:
            continue
        sensors = [n for n in hosts.nodes_on(f.host) if n.startswith("sensor/")]
        if sensors and all(sensor_index(n) in paused and outages[sensor_index(n)][0] == f.tick for n in sensors):
            out[f.host] = sensors
    return out
