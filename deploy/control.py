"""Acting on a running cluster from another terminal: find the run, name a node, signal it.

A run is found by its directory, its run id (under runs/), or, by default, the
newest run under runs/ whose launcher is still alive.  NODE is `plant`,
`center` or `sensor/<i>`.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

RUNS = Path("runs")


class ControlError(Exception):
    """A one-line user error (unknown run or node)."""


def _launcher_alive(info: dict) -> bool:
    pid = info.get("launcher_pid")
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def find_run(run: str | None, root: Path = RUNS) -> tuple[Path, dict]:
    """(run directory, run.json) of RUN, or of the newest live run."""
    if run:
        path = Path(run)
        candidates = [path] if (path / "run.json").is_file() else \
            [p.parent for p in root.glob("*/run.json") if json.loads(p.read_text()).get("run_id") == run]
        if not candidates:
            raise ControlError(f"no run {run!r} (give a run directory or a run id under {root}/)")
        return candidates[0], json.loads((candidates[0] / "run.json").read_text())
    live = []
    for p in root.glob("*/run.json"):
        info = json.loads(p.read_text())
        if _launcher_alive(info):
            live.append((p.stat().st_mtime, p.parent, info))
    if not live:
        raise ControlError(f"no running cluster under {root}/ (start one with `tasknet up`)")
    _, path, info = max(live, key=lambda x: x[0])
    return path, info


def node_pid(info: dict, node: str) -> int:
    roles = {name: pid for name, pid in info["pids"].items() if name in ("plant", "center") or
             name.startswith("sensor/")}
    if node not in roles:
        sensors = sum(1 for n in roles if n.startswith("sensor/"))
        raise ControlError(f"unknown node {node!r}: use plant, center or sensor/1..sensor/{sensors}")
    return roles[node]


def kill(run: str | None, node: str) -> str:
    """SIGKILL one node of a running cluster (its neighbours and the center react through liveliness)."""
    path, info = find_run(run)
    if not _launcher_alive(info):
        raise ControlError(f"run {info['run_id']} is not running")
    pid = node_pid(info, node)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        raise ControlError(f"{node} of run {info['run_id']} is already gone") from None
    return f"killed {node} (pid {pid}) of run {info['run_id']} ({path})"
