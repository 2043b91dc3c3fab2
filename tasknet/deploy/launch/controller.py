"""The launcher's control plane: fault actions on the cluster's nodes, requests from other terminals,
scripted faults, and the membership report after every change.

Requests arrive on the Zenoh queryable `launcher/control` (bus/keys.py) as JSON
{"action": ..., "node": ..., "ms": ..., "jitter_ms": ..., "loss": ...} and are
answered with JSON {"ok": bool, "message": str} (or the status for "status").
The queryable callback only queues the query; the supervisor loop applies it, so
every action runs on the launcher's main thread.

    kill      SIGKILL (the node's neighbours and the center react through liveliness)
    pause     SIGSTOP: frozen; its token lapses after the lease (~1 s)
    resume    SIGCONT: a sensor that missed ticks resynchronises (agents/process.py, _rejoin)
    restart   sensors only: kill if running, start a fresh process that rejoins the run
    delay     tell the node to delay (jitter, lose) its outgoing messages (bus/impair.py)
    heal      undo delay
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import signal
import subprocess
import time
from collections.abc import Callable

import numpy as np
import zenoh

from tasknet.bus import codec
from tasknet.bus.health import Phase
from tasknet.bus.keys import role_name
from tasknet.deploy.launch.freezes import Freezes
from tasknet.deploy.launch.hold import GO, HOLD, RunHold
from tasknet.model.faults import ACTIONS, Fault, FaultError, check_edge, live_fault
from tasknet.model.kinds import KINDS, PLANNED
from tasknet.model.membership import membership_report
from tasknet.model.plan import KIND_OF_PART
from tasknet.model.schedule import is_link_loss, is_own_loss, sensor_index

log = logging.getLogger("tasknet.control")

STATUS = "status"
QUIET_WAIT_S = 5.0   # a fault at a hold waits at most this long for every node to wait there
PARTITION_WAIT_S = 15.0   # an exact partition waits at most this long for its host's sensors to idle


class Controller:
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
                    _signal(child.proc.pid, signal.SIGCONT)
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
        before = self.cluster.fault_plan().parts
        after = self.cluster.fault_plan().amended([*self.plan_faults, fault]).parts
        told: list[str] = []
        for part in sorted(set(before) | set(after)):
            changed = set(before.get(part, ())) ^ set(after.get(part, ()))
            text = KIND_OF_PART[part].text(after.get(part, ()))
            if not changed:
                continue
            if len(text) > codec.MAX_PLAN_TEXT:
                raise FaultError(f"{fault.describe()}: the plan's {part} would be too long to tell the sensors "
                                 f"({len(text)} characters, at most {codec.MAX_PLAN_TEXT})")
            for i in sorted({rule.sensor for rule in changed}):
                name = role_name("sensor", i + 1)
                self.rec.node.put(self.cluster.keys.ctl(name), codec.ctl_msg("plan", part=part, text=text))
                told.append(name)
        self.plan_faults.append(fault)
        if told:
            self.cluster.amend_fault_plan(self.plan_faults)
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

    def _node_actions(self) -> dict[str, Callable[[Fault], str]]:
        """What the launcher does for each node kind of model/faults.FAULT_KINDS (a host's or a link's: _host,
        _link)."""
        return {"restart": self._restart, "kill": self._kill, "pause": self._pause, "resume": self._resume,
                "freeze": self._freeze, "delay": self._delay, "heal": self._heal}

    def _running(self, fault: Fault) -> int:
        """The pid of the fault's node, or FaultError if it is not running."""
        child = self.cluster.child(fault.node)
        if child is None or not child.alive():
            raise FaultError(f"{fault.action} {fault.node}: the node is not running")
        return child.proc.pid

    def _restart(self, fault: Fault) -> str:
        node = fault.node   # (a sensor: model/kinds/process.Restart.check)
        self.announce_gone(node)   # (its old incarnation: killed now, not frozen)
        held = self.hold.held_at()
        pid = self.restart_child(node, self._rejoin_at(node, held) if held is not None else ())
        if held is not None:
            self.hold.joining.add(node)
        self.paused.discard(node)
        self.delays.pop(node, None)
        if held is not None:
            return f"restarted {node} (new pid {pid}) at the hold: it rejoins at tick {held}, as scripted ones do"
        return f"restarted {node} (new pid {pid}); it rejoins the run"

    def _rejoin_at(self, node: str, tick: int) -> list[str]:
        """A sensor restarted or resumed while the run is held at `tick`: its fresh process rejoins there as a
        scripted restart does (I32), leaving out the neighbours live faults have down, and they wait for it from
        step `tick` on; so the run equals the engine given the same faults as a file (I36)."""
        i = int(node.split("/")[1]) - 1
        nbrs = [f"sensor/{int(j) + 1}" for j in np.flatnonzero(self.cluster.sc.adjacency[i])]
        joining = self.hold.joining   # (restarted at this hold too: no seed, as they did not compute step tick - 1)
        down = [n.split("/")[1] + (f"@{tick}" if n in joining else "") for n in nbrs if n in joining
                or n in self.paused or self.cluster.child(n) is None or not self.cluster.child(n).alive()]
        ctl = self.cluster.keys.ctl
        for receiver in nbrs:
            back = codec.ctl_msg("back", peer=node, tick=tick)
            if receiver in joining:
                self.hold.tell_back(receiver, back)
            else:
                self.rec.node.put(ctl(receiver), back)
        return ["--rejoin-at", str(tick), "--left-out", ",".join(down)] if down else ["--rejoin-at", str(tick)]

    def _kill(self, fault: Fault) -> str:
        if fault in self.scripted_kills:   # (it stops itself: a SIGKILL now could come before its step t - 1 is done)
            return f"killed {fault.node} for good, as scripted: it stops itself after step {fault.tick - 1}, and its " \
                   f"neighbours leave it out from step {fault.tick}"
        if fault in self.scripted_outages:
            return f"killed {fault.node} as scripted: it stops itself after step {fault.tick - 1}, its neighbours " \
                   f"leave it out from step {fault.tick}, and it rejoins at tick {self.scripted_outages[fault]}"
        pid = self._running(fault)
        _signal(pid, signal.SIGKILL)
        self._reaped(fault.node)
        self.paused.discard(fault.node)
        self.announce_gone(fault.node)
        return f"killed {fault.node} (pid {pid})"

    def _reaped(self, node: str, within_s: float = 2.0) -> None:
        """Until a SIGKILLed node has exited (on a loaded machine that takes a while): `killed` then means gone, and
        the next request finds it not running."""
        child = self.cluster.child(node)
        with contextlib.suppress(subprocess.TimeoutExpired, ChildProcessError):
            if child is not None:
                child.proc.wait(timeout=within_s)

    def _pause(self, fault: Fault) -> str:
        if self.scripted_pauses.get(fault.node, (None,))[0] == fault.tick and not fault.for_s:
            return f"paused {fault.node} as scripted: it idles after step {fault.tick - 1}, its neighbours leave it " \
                   f"out, and it rejoins at tick {self.scripted_pauses[fault.node][1]}"
        pid = self._running(fault)
        _signal(pid, signal.SIGSTOP)
        self.paused.add(fault.node)
        self.announce_gone(fault.node)   # (a pause on purpose takes the sensor out; a freeze is waited for)
        if not fault.for_s:
            return f"paused {fault.node} (pid {pid})"
        self.resume_at[fault.node] = time.monotonic() + fault.for_s
        return f"paused {fault.node} (pid {pid}) for {fault.for_s:g} s"

    def _resume(self, fault: Fault) -> str:
        if self.scripted_pauses.get(fault.node, (None, None))[1] == fault.tick:
            return f"resumed {fault.node} as scripted: it rejoins at tick {fault.tick}"
        pid = self._running(fault)
        if fault.node not in self.paused:
            raise FaultError(f"resume {fault.node}: it is not paused")
        held = self.hold.held_at()
        if held is not None and fault.node.startswith("sensor/"):   # (what it buffered is stale: I32 seeds it anew)
            new = self._rejoin_fresh(fault.node, pid, held)
            return f"resumed {fault.node} at the hold: a fresh process (pid {new}, was {pid}) rejoins at tick " \
                   f"{held}, as a scripted resume does"
        _signal(pid, signal.SIGCONT)
        self.paused.discard(fault.node)
        return f"resumed {fault.node} (pid {pid})"

    def _rejoin_fresh(self, node: str, pid: int, held: int) -> int:
        """A paused sensor back at the hold at `held`: its process ended with its records (SIGTERM, then SIGCONT,
        as a stopped node ends) and a fresh one started that rejoins there as a scripted resume does (I32, I36)."""
        _signal(pid, signal.SIGTERM)
        _signal(pid, signal.SIGCONT)
        self._reaped(node, within_s=10.0)
        new = self.restart_child(node, self._rejoin_at(node, held))
        self.hold.joining.add(node)
        self.paused.discard(node)
        return new

    def _freeze(self, fault: Fault) -> str:
        """SIGSTOP from outside, not announced: the run sees a frozen role (deploy/launch/freezes.py)."""
        pid = self._running(fault)
        _signal(pid, signal.SIGSTOP)
        self.thaw_at[fault.node] = time.monotonic() + fault.for_s
        return f"froze {fault.node} (pid {pid}) for {fault.for_s:g} s, unannounced"

    def _delay(self, fault: Fault) -> str:
        node = fault.node
        self._running(fault)
        self.rec.node.put(self.cluster.keys.ctl(node), codec.ctl_msg("delay", fault.ms, fault.jitter_ms,
                                                                     self._live_loss(fault)))
        self.delays[node] = (fault.ms, fault.jitter_ms, fault.loss)
        return f"delaying {node}'s outgoing messages by {fault.ms:g} ms (jitter {fault.jitter_ms:g} ms, " \
               f"loss {fault.loss:g}{self._by_schedule(fault)})"

    def _live_loss(self, fault: Fault) -> float:
        return 0.0 if fault in self.scripted_losses else fault.loss

    def _by_schedule(self, fault: Fault) -> str:
        who = fault.peer or fault.node
        return f"; {who} loses from step {fault.tick}, as scripted" if fault in self.scripted_losses else ""

    def _heal(self, fault: Fault) -> str:
        node = fault.node
        self._running(fault)
        self.rec.node.put(self.cluster.keys.ctl(node), codec.ctl_msg("heal"))
        self.delays.pop(node, None)
        healed = [pair for pair in self.link_faults if node in pair]
        for sender, receiver in healed:   # the far ends of its link faults too
            self.rec.node.put(self.cluster.keys.ctl(receiver), codec.ctl_msg("heal", peer=sender))
            self._healed_at_hold(sender, receiver, self.link_faults.pop((sender, receiver)))
        return f"healed {node}'s outgoing messages" + (f" and its {len(healed)} link faults" if healed else "")

    def _host(self, fault: Fault) -> str:
        emulation = self.cluster.emulation
        if emulation is None:
            raise FaultError(f"{fault.action} {fault.host}: this run has no emulated hosts (tasknet up --hosts)")
        host, held = fault.host, self.hold.held_at()
        on = emulation.hosts.nodes_on(host)
        try:
            emulation.hosts.check_host(host)
        except ValueError as exc:
            raise FaultError(str(exc)) from None
        if fault.action == "partition":
            idle = self._idle_at_hold(host, on, held) if fault not in self.scripted and host not in \
                emulation.lab.down else ""
            done = emulation.partition(host) + idle
            for node in on:   # the rest of the run leaves its sensors out at once (no freeze to wait out)
                self.announce_gone(node)
            return done
        done = emulation.reconnect(host)
        back = [n for n in self.idle_hosts.pop(host, []) if n in self.paused]
        for node in back:   # (its links up first: the fresh process reaches its neighbours)
            child = self.cluster.child(node)
            if child is None or not child.alive():
                continue
            if held is not None:
                self._rejoin_fresh(node, child.proc.pid, held)
            else:   # (off a hold it rejoins by itself, as a resumed sensor does)
                _signal(child.proc.pid, signal.SIGCONT)
                self.paused.discard(node)
        return done + (f"; its sensors {', '.join(back)} rejoin" + (f" at tick {held}, as after a scripted "
                                                                    "partition" if held is not None else "")
                       if back else "")

    def _idle_at_hold(self, host: str, on: list[str], held: int | None) -> str:
        """A live partition at a hold of a host of sensors only: they idle from the hold's step (stopped, their step
        before done) until its reconnect, as after a scripted partition (I33, I36); '' if it is not one."""
        sensors = [n for n in on if n.startswith("sensor/")]
        if held is None or not sensors or len(sensors) != len(on):
            return ""
        for node in sensors:
            child = self.cluster.child(node)
            if child is not None and child.alive():
                _signal(child.proc.pid, signal.SIGSTOP)
                self.paused.add(node)
        self.idle_hosts[host] = sensors
        return f"; its sensors idle from step {held} until it is reconnected"

    def announce_gone(self, node: str) -> None:
        """Tell whoever watches sensor `node` (its neighbours, the center) that its token's going is no freeze: it
        died, was killed, paused or partitioned on purpose (bus/session.BusNode.declare_gone)."""
        if not node.startswith("sensor/"):
            return
        i = int(node.split("/")[1]) - 1
        ctl = self.cluster.keys.ctl
        for receiver in ["center", *(f"sensor/{int(j) + 1}" for j in np.flatnonzero(self.cluster.sc.adjacency[i]))]:
            self.rec.node.put(ctl(receiver), codec.ctl_msg("gone", peer=node))

    def _link(self, fault: Fault) -> str:
        """cut A B: both ends leave the other out; delay A MS --to B: A's messages to B; heal A B: both ways."""
        a, b = fault.node, fault.peer
        check_edge(a, b, self.cluster.sc.adjacency)
        ctl = self.cluster.keys.ctl
        if fault in self.scripted_cuts:   # (only the books: what `status` and the graph view show)
            for pair in ((a, b), (b, a)):
                self.link_faults[pair] = "cut"
            return f"cut the link {a} - {b} (the sensors apply it from step {fault.tick}, as scripted)"
        if fault.action == "cut":
            for sender, receiver in ((a, b), (b, a)):
                self.rec.node.put(ctl(receiver), codec.ctl_msg("cut", peer=sender))
                self.link_faults[(sender, receiver)] = "cut"
            return f"cut the link {a} - {b}"
        if fault.action == "delay":
            self.rec.node.put(ctl(b), codec.ctl_msg("link", fault.ms, fault.jitter_ms, self._live_loss(fault), peer=a))
            self.link_faults[(a, b)] = f"{fault.ms:g} ms"
            return f"delaying {a}'s messages to {b} by {fault.ms:g} ms (jitter {fault.jitter_ms:g} ms, " \
                   f"loss {fault.loss:g}{self._by_schedule(fault)})"
        for sender, receiver in ((a, b), (b, a)):
            self.rec.node.put(ctl(receiver), codec.ctl_msg("heal", peer=sender))
            self._healed_at_hold(sender, receiver, self.link_faults.pop((sender, receiver), None))
        return f"healed the link {a} - {b}"

    def _healed_at_hold(self, sender: str, receiver: str, was: str | None) -> None:
        """A cut link healed while the run is held at T: the receiver waits for the sender from step T on, as a
        scripted cut's end is (I26, I36), not from whichever step its first iterate happens to reach."""
        held = self.hold.held_at()
        alive = self.cluster.child(sender)
        if held is not None and was == "cut" and sender.startswith("sensor/") and sender not in self.paused \
                and alive is not None and alive.alive():
            self.rec.node.put(self.cluster.keys.ctl(receiver), codec.ctl_msg("back", peer=sender, tick=held))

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
                _signal(child.proc.pid, signal.SIGCONT)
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


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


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
