"""The links into a node: cut, delayed, jittered or lossy, per sender (issue 12's link faults).

`tasknet cut sensor/3 sensor/7` and `tasknet delay sensor/3 30 --to sensor/7` act on one edge of the
graph, not on all of a node's messages (bus/impair.py does that at the sender): with pub/sub the
sender puts once for all its neighbours, so an edge is emulated where it ends, at the receiver.  The
same rules carry the user-space delay, jitter and loss of links between emulated hosts (--hosts FILE:
every message from a node on the far host; this kernel has no netem).

    cut     the receiver drops what comes from the sender and treats it as gone (its liveliness is
            masked, bus/runtime.py): the membership rules leave it out; healed, it is admitted again
            from its first iterate for a round to come, as after a rejoin
    delay   held for ms +- jitter, never overtaking an earlier message from the same sender (a link
            keeps its order)
    loss    of the emulated network's data (codec.LOSSY), decided by the message's identity and
            the receiver: in lock-step the receiver goes on as if its null message had come
            (bus/impair.py), in realtime it is simply not there
"""

from __future__ import annotations

import heapq
import json
import random
import time
from dataclasses import dataclass
from pathlib import Path

from tasknet.bus.codec import LOSSY, Message
from tasknet.model.loss import is_lost

HOSTS_ENV = "TASKNET_HOSTS"   # set by the host emulation: the run's hosts.json, whose links a node applies
FROM_PLANT = ("y", "x")
FROM_CENTER = ("u", "tick", "status", "start")


@dataclass
class LinkRule:
    cut: bool = False
    ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0

    @property
    def idle(self) -> bool:
        return not self.cut and self.ms == 0 and self.jitter_ms == 0 and self.loss == 0


def sender_of(msg: Message) -> str | None:
    """The role whose link a message came over (None: control plane, never impaired)."""
    if msg.kind == "est":
        return f"sensor/{msg.i}"
    if msg.kind in FROM_PLANT:
        return "plant"
    if msg.kind in FROM_CENTER:
        return "center"
    return None


def host_rules(hosts: dict, role: str) -> dict[str, LinkRule]:
    """The impaired host links into `role`, per sender (hosts: deploy/hosts/placement.Hosts.as_dict())."""
    where = hosts["where"]
    here = where.get(role)
    links = {frozenset((ln["a"], ln["b"])): ln for ln in hosts["links"]}
    out = {}
    for sender, there in where.items():
        ln = links.get(frozenset((here, there)))
        if there != here and ln is not None and (ln["delay_ms"] or ln["jitter_ms"] or ln["loss"]):
            out[sender] = LinkRule(ms=ln["delay_ms"], jitter_ms=ln["jitter_ms"], loss=ln["loss"])
    return out


def read_host_rules(path: str | None, role: str) -> dict[str, LinkRule]:
    if not path:
        return {}
    return host_rules(json.loads(Path(path).read_text()), role)


class InboundLinks:
    """This node's rules per sender and the messages they hold back."""

    def __init__(self, seed: int, null_messages: bool, base: dict[str, LinkRule] | None = None,
                 salt: int = 0) -> None:
        self.null_messages = null_messages
        self.base = dict(base or {})      # the host links (fixed for the run)
        self.faults: dict[str, LinkRule] = {}   # live: cut / delay --to, until healed
        self._rng = random.Random(seed)
        self._salt = salt   # which messages a loss loses: by their identity and this receiver (model/loss.py, I27)
        self._held: list[tuple[float, int, Message]] = []
        self._last_due: dict[str, float] = {}
        self._seq = 0
        self.cut_dropped = self.lost = self.delayed = 0

    def rule(self, sender: str) -> LinkRule | None:
        return self.faults.get(sender) or self.base.get(sender)

    def cut(self, sender: str) -> None:
        self.faults[sender] = LinkRule(cut=True)

    def delay(self, sender: str, ms: float, jitter_ms: float, loss: float) -> None:
        self.faults[sender] = LinkRule(ms=ms, jitter_ms=jitter_ms, loss=loss)

    def heal(self, sender: str | None = None) -> list[str]:
        """Undo the live faults of one sender's link (None: all); the senders healed."""
        healed = list(self.faults) if sender is None else [sender] if sender in self.faults else []
        for s in healed:
            del self.faults[s]
        return healed

    def is_cut(self, sender: str) -> bool:
        rule = self.faults.get(sender)
        return rule is not None and rule.cut

    def admit(self, msg: Message) -> Message | None:
        """The message as the link delivers it now: itself, its null message, or None (held or gone)."""
        if msg.hello or not (self.faults or self.base):
            return msg
        sender = sender_of(msg)
        rule = self.rule(sender) if sender is not None else None
        if rule is None or rule.idle:
            return msg
        if rule.cut:
            self.cut_dropped += 1
            return None
        if rule.loss and msg.kind in LOSSY and not msg.lost and is_lost(self._salt, rule.loss, msg.kind, msg.t, msg.i,
                                                                         msg.l):
            self.lost += 1
            if not self.null_messages:
                return None
            msg = Message(msg.kind, msg.t, msg.i, msg.l, False, {}, lost=True)
        delay_s = max(0.0, rule.ms + self._rng.uniform(-rule.jitter_ms, rule.jitter_ms)) / 1000.0
        if delay_s == 0 and sender not in self._last_due:
            return msg
        now = time.monotonic()
        due = max(now + delay_s, self._last_due.get(sender, 0.0))
        self._last_due[sender] = due
        self._seq += 1
        heapq.heappush(self._held, (due, self._seq, msg))
        self.delayed += 1
        return None

    def due(self) -> Message | None:
        """A held message whose time has come."""
        if self._held and self._held[0][0] <= time.monotonic():
            msg = heapq.heappop(self._held)[2]
            if not self._held:
                self._last_due.clear()
            return msg
        return None

    def wait_s(self, timeout: float) -> float:
        """How long a receive may sleep: until the next held message is due, at most `timeout`."""
        if not self._held:
            return timeout
        return max(0.0, min(timeout, self._held[0][0] - time.monotonic()))

    @property
    def holding(self) -> bool:
        return bool(self._held)
