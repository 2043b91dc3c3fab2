"""What the launcher does to a node for each live fault (model/kinds/ are the kinds; this is their action on the
processes and the bus): signals to the node's process, `ctl` messages to it and to its neighbours, and what a
fault at a hold needs to land exactly there (I36).  `LiveActions` is the part of the launcher's Controller
(deploy/launch/controller.py) that acts; the Controller decides when and keeps the books.

    kill      SIGKILL (the node's neighbours and the center react through liveliness; told it is gone)
    pause     SIGSTOP: its neighbours leave it out; resume: SIGCONT (at a hold: a fresh process rejoining there)
    restart   sensors only: a fresh process that rejoins the run (at a hold: rejoins there, as a scripted one)
    freeze    SIGSTOP unannounced for for_s seconds (a frozen role only costs time, deploy/launch/freezes.py)
    delay     tell the node to delay (jitter, lose) its outgoing messages (bus/impair.py); heal undoes it
    cut       both ends of a link leave the other out (bus/links.py); partition, reconnect: an emulated host
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tasknet.bus import codec
from tasknet.deploy.launch.hold import RunHold
from tasknet.model.faults import Fault, FaultError, check_edge


class LiveActions:
    """The launcher's actions on its nodes, one method per kind (`_node_actions`; a link's `_link`, a host's
    `_host`), over the Controller's state."""

    cluster: Any
    rec: Any
    hold: RunHold
    restart_child: Callable[..., int]
    paused: set[str]
    resume_at: dict[str, float]
    thaw_at: dict[str, float]
    delays: dict[str, tuple[float, float, float]]
    link_faults: dict[tuple[str, str], str]
    idle_hosts: dict[str, list[str]]
    scripted: frozenset[Fault]
    scripted_kills: set[Fault]
    scripted_outages: dict[Fault, int]
    scripted_pauses: dict[str, tuple[int, int]]
    scripted_cuts: set[Fault]
    scripted_losses: set[Fault]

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
        signal_pid(pid, signal.SIGKILL)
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
        signal_pid(pid, signal.SIGSTOP)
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
        signal_pid(pid, signal.SIGCONT)
        self.paused.discard(fault.node)
        return f"resumed {fault.node} (pid {pid})"

    def _rejoin_fresh(self, node: str, pid: int, held: int) -> int:
        """A paused sensor back at the hold at `held`: its process ended with its records (SIGTERM, then SIGCONT,
        as a stopped node ends) and a fresh one started that rejoins there as a scripted resume does (I32, I36)."""
        signal_pid(pid, signal.SIGTERM)
        signal_pid(pid, signal.SIGCONT)
        self._reaped(node, within_s=10.0)
        new = self.restart_child(node, self._rejoin_at(node, held))
        self.hold.joining.add(node)
        self.paused.discard(node)
        return new

    def _freeze(self, fault: Fault) -> str:
        """SIGSTOP from outside, not announced: the run sees a frozen role (deploy/launch/freezes.py)."""
        pid = self._running(fault)
        signal_pid(pid, signal.SIGSTOP)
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
                signal_pid(child.proc.pid, signal.SIGCONT)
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
                signal_pid(child.proc.pid, signal.SIGSTOP)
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


def signal_pid(pid: int, sig: int) -> None:
    """`sig` to process `pid`, if it is still there."""
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass
