"""The control actions the launcher sends a node on `ctl/<role>` (deploy/launch/controller.py -> RoleRuntime), one entry
each, as bus/keys.py is for keys and model/faults.FAULT_KINDS for fault kinds.  The codec checks an action by its
entry; `ControlActions` applies it by its method of the same name."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tasknet.bus.hold import Hold
    from tasknet.bus.impair import Impairment
    from tasknet.bus.links import InboundLinks
    from tasknet.bus.session import BusNode
    from tasknet.bus.tokens import Tokens


@dataclass(frozen=True)
class CtlAction:
    name: str
    needs_peer: bool   # it names the sender of the link it acts on (`peer`: a role)
    does: str


CTL_ACTIONS: dict[str, CtlAction] = {a.name: a for a in (
    CtlAction("delay", False, "delay, jitter and lose the node's outgoing messages (bus/impair.py)"),
    CtlAction("heal", False, "with a peer: heal the link from it; without: heal every impairment and link"),
    CtlAction("cut", True, "cut the link from the peer: its messages dropped, it counts as gone (bus/links.py)"),
    CtlAction("link", True, "delay, jitter and lose the link from the peer (bus/links.py)"),
    CtlAction("gone", True, "the peer's process ended or was paused on purpose: its token's going is no freeze"),
    CtlAction("hold", False, "lock-step: hold the run at tick `tick` (bus/hold.py): no wait expires until go"),
    CtlAction("go", False, "end the hold: the plant publishes the held tick, the waits' watchdog runs again"),
    CtlAction("back", True, "the peer rejoins at tick `tick` (restarted or resumed at a hold): waited for from then"),
    CtlAction("plan", False, "a part of the run's fault plan amended live (model/kinds/): `part`'s rules are `text`"),
)}


class ControlActions:
    """The node's side of each action: its outgoing impairment, its inbound links, its peers' tokens.  `note`
    logs what was done as an event at the node's tick."""

    def __init__(self, links: InboundLinks, impairment: Impairment, node: BusNode, tokens: Tokens,
                 note: Callable[..., None], hold: Hold) -> None:
        self.links, self.impairment, self.node, self.tokens, self.note = links, impairment, node, tokens, note
        self.held = hold
        self.handlers: dict[str, Callable[[str, dict], None]] = {
            "cut": self.cut, "link": self.link, "gone": self.gone, "heal": self.heal, "delay": self.delay,
            "hold": self.hold, "go": self.go, "back": self.back, "plan": self.plan}
        self.on_back: Callable[[str, int], None] = lambda peer, tick: None   # (a sensor's reaction: agents/)
        self.on_plan: Callable[[str, tuple], None] = lambda part, rules: None   # (the same)

    def apply(self, body: dict) -> None:
        """An action the codec admitted (its name is a CTL_ACTIONS entry)."""
        self.handlers[body["action"]](body.get("peer", ""), body)

    def cut(self, peer: str, b: dict) -> None:
        self.links.cut(peer)
        self.tokens.mask(peer, True)
        self.note(f"link from {peer} cut: {peer} is left out", "WARN")

    def link(self, peer: str, b: dict) -> None:
        self.links.delay(peer, b["ms"], b["jitter_ms"], b["loss"])
        self.note(f"link from {peer} delayed {b['ms']:g} ms (jitter {b['jitter_ms']:g} ms, loss {b['loss']:g})",
                  "WARN")

    def gone(self, peer: str, b: dict) -> None:   # its process ended, or was paused on purpose: no waiting
        self.node.declare_gone(peer)

    def heal(self, peer: str, b: dict) -> None:
        if peer:
            for sender in self.links.heal(peer):
                self.tokens.mask(sender, False)
                self.note(f"link from {sender} healed")
            return
        self.impairment.heal()
        for sender in self.links.heal():
            self.tokens.mask(sender, False)
        self.note("outgoing messages and incoming links healed")

    def delay(self, peer: str, b: dict) -> None:
        self.impairment.set(b["ms"], b["jitter_ms"], b["loss"])
        self.note(f"outgoing messages delayed {b['ms']:g} ms (jitter {b['jitter_ms']:g} ms, loss {b['loss']:g})",
                  "WARN")

    def hold(self, peer: str, b: dict) -> None:
        self.held.set(b["tick"])

    def go(self, peer: str, b: dict) -> None:
        self.held.go()

    def back(self, peer: str, b: dict) -> None:
        self.on_back(peer, b["tick"])

    def plan(self, peer: str, b: dict) -> None:   # (the codec read the part's rules: b["rules"])
        self.on_plan(b["part"], b["rules"])
