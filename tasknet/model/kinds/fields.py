"""The checks of the fields fault entries share (a node, a link's other end, a host, a delay, a number of seconds):
each raises FaultError naming what is wrong; the kinds (model/kinds/) and the live requests
(deploy/launch/controller.py) use them."""

from __future__ import annotations

import re
from typing import Any

from tasknet.model.kinds.base import FaultError

ROLES = ("plant", "center")
MAX_PAUSE_S = 600.0   # pause ... for_s: a lock-step pause of the plant or the center stops every tick meanwhile


def sensor_index(node: str) -> int:
    """0-based index of "sensor/<i>"."""
    return int(node.split("/", 1)[1]) - 1


def check_host_name(host: Any) -> str:
    """A host name as --hosts FILE allows it (whether the run has it is checked when it is applied)."""
    if isinstance(host, str) and re.fullmatch(r"[a-z][a-z0-9]{0,7}", host):
        return host
    raise FaultError(f"unknown host {host!r}: a host name is 1-8 lower-case letters and digits (h1, h2, ...)")


def check_node(node: Any, n_sensors: int) -> str:
    """NODE as `plant`, `center` or `sensor/<i>` with 1 <= i <= n_sensors; raises FaultError."""
    if isinstance(node, str):
        if node in ROLES:
            return node
        kind, _, num = node.partition("/")
        if kind == "sensor" and num.isascii() and num.isdigit() and len(num) <= 9 and 1 <= int(num) <= n_sensors:
            return f"sensor/{int(num)}"
    raise FaultError(f"unknown node {node!r}: use plant, center or sensor/1..sensor/{n_sensors}")


def check_link(node: str, peer: Any, n_sensors: int) -> str:
    """The other end of a link fault: a sensor other than node (node is a sensor too)."""
    if peer is None or peer == "":
        raise FaultError(f"missing: a link fault names its other end, peer = \"sensor/J\" (J in 1..{n_sensors})")
    peer = check_node(peer, n_sensors)
    if not (node.startswith("sensor/") and peer.startswith("sensor/")) or peer == node:
        raise FaultError(f"a link fault is between two different sensors, got {node} and {peer}")
    return peer


def check_delay(ms: Any, jitter_ms: Any, loss: Any) -> tuple[float, float, float]:
    """Delay parameters; raises FaultError naming the bad one."""
    values = {"ms": ms, "jitter_ms": jitter_ms, "loss": loss}
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v < 0:
            raise FaultError(f"{name}: must be a number >= 0, got {v!r}")
    if loss > 1:
        raise FaultError(f"loss: must be a probability in [0, 1], got {loss!r}")
    if ms > 60_000 or jitter_ms > 60_000:
        raise FaultError("ms, jitter_ms: at most 60000")
    return float(ms), float(jitter_ms), float(loss)


def check_seconds(value: Any, here: str, zero: bool) -> float:
    """for_s: seconds in [0, MAX_PAUSE_S] (`zero`: 0 allowed) else (0, MAX_PAUSE_S]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= MAX_PAUSE_S or \
            (not zero and value <= 0):
        raise FaultError(f"{here}.for_s: must be a number of seconds in {'[0' if zero else '(0'}, {MAX_PAUSE_S:g}], "
                         f"got {value!r}")
    return float(value)
