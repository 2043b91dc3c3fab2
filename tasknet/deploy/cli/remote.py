"""Acting on a running cluster from another terminal: find the run, name a node, ask its launcher.

A run is found by its directory, its run id (under runs/), or, by default, the
newest run under runs/ whose launcher is still alive.  NODE is `plant`,
`center` or `sensor/<i>`.  Requests go to the launcher's Zenoh queryable
(deploy/launch/controller.py), which applies them and keeps the run's books; a run
whose launcher is gone answers `status` from its records.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

RUNS = Path("runs")
REQUEST_TIMEOUT_S = 15.0


class ControlError(Exception):
    """A one-line user error (unknown run or node)."""


def launcher_alive(info: dict) -> bool:
    """Whether the launcher named in run.json still runs (a reused pid running something else does not)."""
    pid = info.get("launcher_pid")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError, OverflowError):
        return False
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return True   # no /proc to ask: trust the pid
    return b"tasknet" in cmdline or b"deploy" in cmdline or b"pytest" in cmdline


def read_run_file(path: Path) -> dict | None:
    """run.json, or None (with a warning) when it is unreadable, corrupt or not one of ours."""
    from tasknet.deploy.results.files import FileError
    from tasknet.deploy.results.run_folder import read_run_file as checked

    try:
        return checked(path)
    except FileError as exc:
        print(f"tasknet: warning: skipping {exc}", file=sys.stderr)
        return None


def find_run(run: str | None, root: Path = RUNS) -> tuple[Path, dict]:
    """(run directory, run.json) of RUN, or of the newest live run; a corrupt run.json is skipped.  The run's
    credentials are its folder's own (`credentials` in run.json, made absolute: it may have been written relative
    to another working directory)."""
    path, info = _find_run(run, root)
    if info.get("credentials"):
        info = {**info, "credentials": str((path / "credentials").resolve())}
    return path, info


def _find_run(run: str | None, root: Path) -> tuple[Path, dict]:
    if run and (Path(run) / "run.json").is_file():   # a run directory: read only its own run.json
        from tasknet.deploy.results.files import FileError
        from tasknet.deploy.results.run_folder import read_run_file as checked

        try:
            return Path(run), checked(Path(run) / "run.json")
        except FileError as exc:
            raise ControlError(str(exc)) from None
    runs = [(p, info) for p in sorted(root.glob("*/run.json")) if (info := read_run_file(p)) is not None]
    if run:
        candidates = [(p.parent, info) for p, info in runs if info["run_id"] == run]
        if not candidates:
            raise ControlError(f"no run {run!r} (give a run directory or a run id under {root}/)")
        return candidates[0]
    live = []
    for p, info in runs:
        if launcher_alive(info):
            live.append((p.stat().st_mtime, p.parent, info))
    if not live:
        raise ControlError(f"no running cluster under {root}/ (start one with `tasknet up`)")
    _, path, info = max(live, key=lambda x: x[0])
    return path, info


def check_node_name(info: dict, node: str) -> str:
    from tasknet.model.faults import FaultError, check_node

    sensors = sum(1 for n in info["pids"] if n.startswith("sensor/"))
    try:
        return check_node(node, sensors)
    except FaultError as exc:
        raise ControlError(str(exc)) from None


def ask_launcher(info: dict, request: dict) -> dict:
    """Send one request to the run's launcher over Zenoh; its JSON answer (ControlError if it says no)."""
    link = LauncherLink(info)
    try:
        return link.ask(request)
    finally:
        link.close()


class LauncherLink:
    """A Zenoh session to a run's launcher, kept open for many requests (the Python API's; a command opens one
    for its one request)."""

    def __init__(self, info: dict) -> None:
        import zenoh

        from tasknet.bus.access import CONTROL
        from tasknet.bus.keys import Keys
        from tasknet.bus.security import Credentials
        from tasknet.bus.session import zenoh_config

        self.run_id, self.key = info["run_id"], Keys(info["run_id"]).control()
        creds = Credentials.for_node(Path(info["credentials"]), CONTROL, "client", [info["endpoint"]],
                                     login=info.get("topology", "router") == "router") \
            if info.get("credentials") else None
        try:
            self.session = zenoh.open(zenoh_config("client", connect=[info["endpoint"]], credentials=creds))
        except zenoh.ZError:
            raise ControlError(f"run {info['run_id']}: cannot reach its launcher at {info['endpoint']}"
                               + (f" with the credentials in {info['credentials']}" if creds else "")) from None

    def ask(self, request: dict) -> dict:
        replies = list(self.session.get(self.key, payload=json.dumps(request), timeout=REQUEST_TIMEOUT_S))
        answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
        if not answers:
            raise ControlError(f"run {self.run_id}: the launcher did not answer within {REQUEST_TIMEOUT_S:g} s")
        if not answers[0].get("ok"):
            raise ControlError(answers[0].get("message", "refused"))
        return answers[0]

    def close(self) -> None:
        self.session.close()


def act(run: str | None, action: str, node: str, peer: str | None = None, **params: float) -> str:
    """A live fault of one node (or link: peer) of a running cluster, or of one of its hosts (node: the host), via
    its launcher, which reads it as a faults file's entry (model/faults.live_fault) and answers in one line."""
    from tasknet.model.faults import HOST_ACTIONS

    path, info = find_run(run)
    if action in HOST_ACTIONS:
        hosts = (info.get("hosts") or {}).get("names", [])
        if not hosts:
            raise ControlError(f"run {info['run_id']} has no emulated hosts (tasknet up --hosts)")
        if node not in hosts:
            raise ControlError(f"unknown host {node!r}: run {info['run_id']} has {', '.join(hosts)}")
        request: dict = {"action": action, "host": node}
    else:
        request = {"action": action, "node": check_node_name(info, node), **params}
        if peer is not None:
            request["peer"] = check_node_name(info, peer)
    if not launcher_alive(info):
        raise ControlError(f"run {info['run_id']} is not running")
    answer = ask_launcher(info, request)
    return f"{answer['message']} (run {info['run_id']}, {path})"


def _process_state(pid: int) -> str:
    """alive, paused (stopped by SIGSTOP) or dead, from /proc."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return "dead"
    stopped = "stopped (paused or frozen)"   # (without the launcher a pause and a freeze look the same)
    return {"Z": "dead", "X": "dead", "T": stopped, "t": stopped}.get(state, "alive")


def hold(run: str | None, tick: int | None) -> str:
    """Hold a lock-step run at `tick` (bus/hold.py), or with tick None let it go on, via its launcher."""
    path, info = find_run(run)
    if not launcher_alive(info):
        raise ControlError(f"run {info['run_id']} is not running")
    request = {"action": "go"} if tick is None else {"action": "hold", "tick": tick}
    return f"{ask_launcher(info, request)['message']} (run {info['run_id']}, {path})"


def status(run: str | None) -> dict:
    """What a cluster is doing: live from its launcher, else from its records and process table."""
    path, info = find_run(run)
    if launcher_alive(info):
        try:
            return ask_launcher(info, {"action": "status"})
        except ControlError:
            pass   # the launcher is busy or shutting down: fall back on the records
    return status_from_records(path, info)


def status_from_records(path: Path, info: dict) -> dict:
    from tasknet.bus.records import read_records

    running = launcher_alive(info)
    # once the launcher is gone its PIDs may belong to other processes: do not look at them
    nodes = {name: _process_state(pid) if running else "ended" for name, pid in info["pids"].items()
             if name in ("plant", "center") or name.startswith("sensor/")}
    center = read_records(path / "records" / "center") if (path / "records" / "center").exists() else None
    last = center.slice(center.num_rows - 1).to_pylist()[0] if center is not None and center.num_rows else {}
    return {"run_id": info["run_id"], "dir": str(path), "running": running, "from": "records",
            "tick": last.get("t"), "eta": last.get("eta"), "s": last.get("s"), "mode": last.get("mode"),
            "nodes": {name: {"state": state} for name, state in nodes.items()}}


def format_status(st: dict) -> str:
    live = st.get("from") != "records"
    head = f"run {st['run_id']} ({st['dir']}): {'running' if st['running'] else 'not running'}, tick {st['tick']}" \
           f"{'' if live else ' (from records: they flush every 100 ticks or 1 s)'}, eta {st['eta']}, " \
           f"s(t) = sensor {st['s']}"
    lines = [head + (f", {st['time_mode']}" if "time_mode" in st else "")]
    hold = st.get("hold") or {}
    if hold.get("held_at") is not None:
        lines.append(f"  HELD at tick {hold['held_at']}: nothing of it is published until `tasknet go`")
    elif hold.get("at") is not None:
        lines.append(f"  holding at tick {hold['at']} (the plant is at tick {hold['plant_tick']})")
    if "membership" in st:
        m = st["membership"]
        lines.append(f"  network: {len(m['live'])} sensors live, {'connected' if m['connected'] else 'NOT connected'}"
                     f", {'collectively detectable' if m['detectable'] else 'NOT collectively detectable'} "
                     f"(rho(A - G'C') = {m['detectability_radius']:.4g})")
    host_of = st.get("host_of", {})
    host_head = f"{'host':8s} " if host_of else ""
    lines.append(f"  {'node':10s} {host_head}{'state':8s} {'tick':>6s} {'degree':>6s} {'late':>7s} {'missed':>7s} "
                 f"{'lost':>7s} {'invalid':>7s}  delay")
    for name, n in st["nodes"].items():
        delay = f"{n['delay_ms']:g} ms ±{n.get('jitter_ms', 0):g}, loss {n.get('loss', 0):g}" if n.get("delay_ms") \
            or n.get("loss") else ""
        delay += f"  cut from {n['cut_from']}" if n.get("cut_from") else ""
        host = f"{host_of.get(name, '-'):8s} " if host_of else ""
        lines.append(f"  {name:10s} {host}{n['state']:8s} {_cell(n.get('tick'))} {_cell(n.get('degree'))} "
                     f"{_cell(n.get('late'), 7)} {_cell(n.get('missed'), 7)} {_cell(n.get('lost'), 7)} "
                     f"{_cell(n.get('dropped_invalid'), 7)}"
                     f"  {delay}")
    for link in st.get("host_links", []):
        params = ", ".join(p for p in (f"rate {link['rate']}" if link.get("rate") else "",
                                        f"delay {link['delay_ms']:g} ms ±{link['jitter_ms']:g}, loss {link['loss']:g}"
                                        if link["delay_ms"] or link["jitter_ms"] or link["loss"] else "") if p)
        lines.append(f"  host link {link['link']:10s} {'up' if link['up'] else 'DOWN (partitioned)'}"
                     f"{'  ' + params if params else ''}")
    for fault in st.get("link_faults", []):
        lines.append(f"  link fault: {fault}")
    for fault in st.get("faults_pending", []):
        lines.append(f"  pending: {fault}")
    return "\n".join(lines)


def _cell(value: object, width: int = 6) -> str:
    return f"{'-' if value is None else value!s:>{width}s}"
