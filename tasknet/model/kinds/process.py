"""The kinds that act on a node's process: kill, pause, resume, restart, freeze.  Each class holds its fields,
their checks, its TOML form and its description; what they do to a sensor's steps by script is here too, as the
plan's kills for good and outages (kills_of, outages_of: I29, I32; a host's partition is one, I33), and live the
launcher's signal (deploy/launch/controller.py)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from tasknet.model.kinds.base import FaultError, FaultKind
from tasknet.model.kinds.fields import check_seconds, sensor_index
from tasknet.model.kinds.hosts import partition_outages


class Kill(FaultKind):
    name, color, command = "kill", "tab:red", True
    does = "kill one node (SIGKILL)"


class _Timed(FaultKind):
    """A kind whose entry may say how long it lasts, for_s seconds of wall time."""
    fields = frozenset({"for_s"})

    def toml(self, fault: Any) -> list[str]:
        return [f"for_s = {fault.for_s!r}"] if fault.for_s else []

    def describe(self, fault: Any) -> str:
        return f"{self.name} {fault.node}" + (f" for {fault.for_s:g} s" if fault.for_s else "")


class Pause(_Timed):
    name, color, command = "pause", "tab:purple", True
    does = "pause one node on purpose (SIGSTOP; its neighbours leave it out)"

    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        return {"for_s": check_seconds(entry.get("for_s", 0.0), here, zero=True)}


class Resume(FaultKind):
    name, color, command = "resume", "tab:green", True
    does = "resume a paused node (SIGCONT)"


class Restart(FaultKind):
    name, color, command = "restart", "tab:blue", True
    does = "restart a sensor; it rejoins the run"

    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        if not entry["node"].startswith("sensor/"):
            raise FaultError(f"{here}.node: restart is for sensors only (the plant and the center hold the run's "
                             f"state), got {entry['node']!r}")
        return {}


class Freeze(_Timed):
    name, color = "freeze", "tab:pink"
    does = "stop a node unannounced for for_s seconds (SIGSTOP, then SIGCONT): what a GC pause or a stalled VM does"
    timing_only = True   # (within the grace it only costs time: the engine applies nothing)

    def check(self, entry: Mapping[str, Any], here: str) -> dict[str, Any]:
        if "for_s" not in entry:
            raise FaultError(f"{here}.for_s: missing field (freeze needs for_s, its length in seconds)")
        return {"for_s": check_seconds(entry["for_s"], here, zero=False)}

    def check_live(self, fault: Any, grace_s: float) -> None:   # (past the grace the node is lost: ask for a kill)
        if fault.for_s > grace_s:
            raise FaultError(f"for_s: a freeze lasts (0, {grace_s:g}] seconds (the run's grace), got {fault.for_s!r}")


def kills_of(faults: Sequence[Any]) -> dict[int, int]:
    """Sensors (0-based) killed for good -> the tick: a kill with no later restart of the same sensor (I29)."""
    out: dict[int, int] = {}
    for f in sorted(faults, key=lambda f: f.tick):
        if f.node.startswith("sensor/") and f.action in ("kill", "restart"):
            i = sensor_index(f.node)
            if f.action == "restart":
                out.pop(i, None)
            else:
                out.setdefault(i, f.tick)
    return out


BACK = {"kill": "restart", "pause": "resume"}   # what takes a sensor down by script, and what brings it back


def outages_of(faults: Sequence[Any], paused: set[int] | None = None,
               where: dict[str, str] | None = None) -> dict[int, tuple[int, int]]:
    """Sensors (0-based) killed and then restarted, or paused (no for_s) and then resumed, or on a host partitioned
    and then reconnected (where: node -> host) -> (the tick it went down, the tick it came back), the first such
    pair of each (I32, I33); `paused` gets the sensors that idle meanwhile (a pause, a partition).
    model/engine_faults.py refuses a sensor with more than one."""
    out: dict[int, tuple[int, int]] = {}
    down: dict[int, tuple[int, str]] = {}
    for f in sorted(faults, key=lambda f: f.tick):
        if not f.node.startswith("sensor/") or f.action not in ("kill", "restart", "pause", "resume"):
            continue
        i = sensor_index(f.node)
        if f.action in BACK and not (f.action == "pause" and f.for_s):
            down.setdefault(i, (f.tick, f.action))
        elif i in down and BACK[down[i][1]] == f.action and i not in out:
            start, how = down.pop(i)
            out[i] = (start, f.tick)
            if how == "pause" and paused is not None:
                paused.add(i)
    for i, o in partition_outages(faults, where).items():
        if i not in out:
            out[i] = o
            if paused is not None:
                paused.add(i)
    return out
