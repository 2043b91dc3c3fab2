"""Which roles this node sees holding their liveliness tokens (`alive/<role>`, `ready/<role>`): sets kept
current from the tokens, in which the sender of a cut link counts as gone (bus/links.py)."""

from __future__ import annotations

import logging
from collections.abc import Callable

from tasknet.bus.keys import Keys
from tasknet.bus.links import InboundLinks
from tasknet.bus.session import BusNode

WATCH_EACH_MAX = 16   # watch a role's own token while at most this many are watched (a sensor's neighbours)


class Tokens:
    def __init__(self, node: BusNode, keys: Keys, role: str, links: InboundLinks, log: logging.Logger) -> None:
        self.node, self.keys, self.role, self.links, self.log = node, keys, role, links, log
        self._sets: list[tuple[set[str], set[str], set[str]]] = []   # (roles, holding, holding truly)
        self.changes = 0   # grows with every token change seen (and link cut): what depends on them is stale

    def alive(self, roles: set[str]) -> set[str]:
        """The live subset of `roles`, kept current from their `alive/<role>` liveliness tokens."""
        return self._watch(roles, self.keys.alive, self.keys.alive_all(), "is gone (liveliness)")

    def ready(self, roles: set[str]) -> set[str]:
        """The subset of `roles` holding `ready/<role>`: started, and (a sensor) not resynchronising."""
        return self._watch(roles, self.keys.ready, self.keys.ready_all(), None)

    def set_ready(self, ready: bool) -> None:
        """Declare or withdraw this node's own `ready/<role>` token."""
        (self.node.token if ready else self.node.untoken)(self.keys.ready(self.role))

    def mask(self, role: str, cut: bool) -> None:
        """A cut link: its sender counts as gone here; healed, as its tokens say."""
        self.changes += 1
        for roles, holding, truth in self._sets:
            if role in roles:
                if cut:
                    holding.discard(role)
                elif role in truth:
                    holding.add(role)

    def _watch(self, roles: set[str], key_of: Callable[[str], str], all_key: str, gone_note: str | None) -> set[str]:
        holding: set[str] = set()
        truth: set[str] = set()   # holding, but for the senders of cut links
        self._sets.append((roles, holding, truth))

        def on_change(key: str, is_alive: bool) -> None:
            role = self.keys.role_of_token(key)
            self.changes += 1
            if role not in roles:
                return
            if is_alive:
                truth.add(role)
                if not self.links.is_cut(role):
                    holding.add(role)
            else:
                truth.discard(role)
                holding.discard(role)
                if gone_note:
                    self.log.warning("%s: %s %s", self.role, role, gone_note)

        if len(roles) <= WATCH_EACH_MAX:   # a sensor: its neighbours' tokens only, not all N (N^2 at start-up)
            for role in sorted(roles):
                self.node.watch(key_of(role), on_change)
        else:
            self.node.watch(all_key, on_change)
        return holding
