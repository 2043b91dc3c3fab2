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


def _process_state(pid: int) -> str:
    """alive, paused (stopped by SIGSTOP) or dead, from /proc."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return "dead"
    return {"Z": "dead", "X": "dead", "T": "paused", "t": "paused"}.get(state, "alive")


def status(run: str | None) -> dict:
    """What a running (or finished) cluster is doing: the center's last tick and every node's state."""
    from bus.records import read_records

    path, info = find_run(run)
    running = _launcher_alive(info)
    # once the launcher is gone its PIDs may belong to other processes: do not look at them
    nodes = {name: _process_state(pid) if running else "ended" for name, pid in info["pids"].items()
             if name in ("plant", "center") or name.startswith("sensor/")}
    center = read_records(path / "records" / "center") if (path / "records" / "center").exists() else None
    last = center.slice(center.num_rows - 1).to_pylist()[0] if center is not None and center.num_rows else {}
    return {"run_id": info["run_id"], "dir": str(path), "running": running,
            "tick": last.get("t"), "eta": last.get("eta"), "s": last.get("s"), "mode": last.get("mode"),
            "nodes": nodes}


def format_status(st: dict) -> str:
    counts: dict[str, list[str]] = {}
    for name, state in st["nodes"].items():
        counts.setdefault(state, []).append(name)
    lines = [f"run {st['run_id']} ({st['dir']}): {'running' if st['running'] else 'not running'}, "
             f"tick {st['tick']} (records flush every 100 ticks or 1 s), eta {st['eta']}, s(t) = sensor {st['s']}"]
    for state in ("alive", "paused", "dead", "ended"):
        names = counts.get(state, [])
        if names:
            lines.append(f"  {state:6s} {len(names):3d}: {', '.join(names)}")
    return "\n".join(lines)
