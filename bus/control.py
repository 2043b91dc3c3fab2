"""The control actions the launcher sends a node on `ctl/<role>` (deploy/controller.py -> RoleRuntime), one entry
each, as bus/keys.py is for keys and model/faults.FAULT_KINDS for fault kinds.  The codec checks an action by its
entry; RoleRuntime applies it by its method `_ctl_<name>`."""

from __future__ import annotations

from dataclasses import dataclass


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
)}
