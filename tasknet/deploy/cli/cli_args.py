"""The command line's argument checks, shared by every command (and by the Python API's Cluster, deploy/api.py):
each a one-line CliError naming the option, before any work."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

EXIT_USAGE = 2


class CliError(Exception):
    """A user error: printed as one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise CliError(f"{self.prog}: {message}")


def scenario_path(value: str) -> str:
    """A scenario file, or the name of a shipped one (`paper`, `small`, ...: tasknet/scenarios)."""
    from tasknet.scenarios import shipped

    if Path(value).exists() or "/" in value or value.endswith(".toml"):
        return value
    found = shipped().get(value)
    if found is None:
        raise CliError(f"{value}: no such file, nor a shipped scenario ({', '.join(shipped())})")
    return str(found)


def _load(path: str, keep: bool = False):
    from tasknet.model.system import load_scenario

    return load_scenario(scenario_path(path), keep=keep)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


class _Progress:
    """Progress of the in-process engine: a bar with ticks/s."""

    def __init__(self, label: str) -> None:
        from tasknet.deploy.cli.progress import ProgressLine

        self.line = ProgressLine()
        self.label = label
        self.started = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        rate = done / max(time.perf_counter() - self.started, 1e-9)
        self.line.show(f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} ticks "
                       f"{rate:,.0f} ticks/s", force=done >= total)

    def close(self) -> None:
        self.line.close()


RUN_MARKS = ("summary.json", "run.json")   # an earlier run of simulate or up, which a new one may replace


def _out_dir(value: str | None, name: str, flag: str = "--out", replaces: tuple[str, ...] = RUN_MARKS) -> Path:
    """The run directory to write, made now (deploy/results/files.py): a system folder, a file in the way, an unwritable
    place or a folder holding something else than an earlier run is one line, before any work."""
    from tasknet.deploy.results.files import out_folder

    return out_folder(value or _default_out(name), flag, replaces)


def _figure_path(value: str) -> Path:
    """A figure file to write: a format matplotlib can draw, in a folder that exists."""
    from matplotlib.figure import Figure

    path = Path(value)
    formats = Figure().canvas.get_supported_filetypes()
    if path.suffix.lstrip(".").lower() not in formats:
        raise CliError(f"--figure: {path.name} must end in one of .{', .'.join(sorted(formats))}")
    if not path.parent.is_dir():
        raise CliError(f"--figure: the folder {path.parent} does not exist")
    if path.is_dir():
        raise CliError(f"--figure: {path} is a folder, not a file to write")
    existed = path.exists()
    try:   # (before the work: /proc, a read-only folder or file would fail only when the figure is saved)
        with open(path, "ab"):
            pass
        if not existed:
            path.unlink()
    except OSError as exc:
        raise CliError(f"--figure: cannot write {path}: {exc.strerror or exc}") from None
    return path


def _check_seed(seed: int | None) -> None:
    from tasknet.model.validate import MAX_SEED

    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise CliError(f"--seed: must be in 0..{MAX_SEED}, got {seed}")


MAX_DEADLINE_S = 3600.0
ENDPOINT_SCHEMES = ("tcp", "tls", "udp", "quic", "ws", "unixsock-stream")


def check_deadline(value: float) -> None:
    if not 0 < value <= MAX_DEADLINE_S:   # (NaN fails too)
        raise CliError(f"--deadline: must be a number of seconds in (0, {MAX_DEADLINE_S:g}], got {value:g}")


def check_endpoints(values: list[str] | None, flag: str) -> None:
    """Zenoh endpoints as `<scheme>/<host>:<port>`: one line naming the bad one (Zenoh's own error comes later)."""
    for ep in values or []:
        scheme, _, address = ep.partition("/")
        if scheme not in ENDPOINT_SCHEMES or not address or any(c.isspace() for c in ep):
            raise CliError(f"{flag}: {ep!r} is not a Zenoh endpoint: use <scheme>/<address>, scheme one of "
                           f"{', '.join(ENDPOINT_SCHEMES)} (e.g. tcp/127.0.0.1:7447)")
        if scheme != "unixsock-stream":
            host, _, port = address.split("#")[0].rpartition(":")
            if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
                raise CliError(f"{flag}: {ep!r}: the address must be <host>:<port>, port in 0..65535")


def check_rerun_url(url: str | None) -> None:
    from urllib.parse import urlsplit

    if url is None:
        return
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        parts, port = None, None
    if parts is None or parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname or \
            (port is not None and not 0 < port <= 65535):
        raise CliError(f"--rerun-url: {url!r} is not a Rerun gRPC URL (rerun+http://HOST:PORT/proxy)")


def _default_out(name: str) -> Path:
    from tasknet.model.validate import run_label

    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{run_label(name)}"


def check_runs(sc, runs: int | None) -> int:
    """--runs (default the scenario's), within the engine's limits of count and memory."""
    from tasknet.model.validate import MAX_MEMORY, MAX_RUNS, memory_estimate

    runs = sc.runs if runs is None else runs
    if not 1 <= runs <= MAX_RUNS:
        raise CliError(f"--runs: must be in 1..{MAX_RUNS}, got {runs}")
    need = memory_estimate(runs, sc.horizon, sc.n_sensors, sc.n)
    if need > MAX_MEMORY:
        raise CliError(f"--runs: {runs} runs x {sc.horizon} ticks x {sc.n_sensors} sensors would need "
                       f"~{need / 2**30:.1f} GiB; at most {MAX_MEMORY / 2**30:.0f} GiB")
    return runs


def _engine_faults(sc, path: str | None, hosts: str | None = None):
    """The scenario's [[faults]] and a --faults FILE's, as the engine applies them (model/engine_faults.py), with
    the nodes placed on --hosts N|FILE for partitions (only the placement: no namespace is made); None when there
    are none."""
    from tasknet.deploy.hosts.placement import HostsError, hosts_option
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.faults import FaultError

    faults = tuple(sorted(sc.faults + (_faults_file(path, sc) if path else ()), key=lambda f: f.tick))
    try:   # (--hosts is checked with or without faults: never ignored)
        placed = hosts_option(hosts, sc) if hosts is not None else None
        for host in sorted({f.host for f in faults if f.host} if placed else ()):
            placed.check_host(host)
    except HostsError as exc:
        raise CliError(str(exc)) from None
    if not faults:
        return None
    _check_links(sc, faults)
    try:
        engine = LinkFaults(sc, faults, placed.where if placed else None)
    except FaultError as exc:
        raise CliError(f"{path or sc.source}: {exc}") from None
    return engine if engine.any else None


def check_engine_bound(bound: str, faulted: bool) -> None:
    """The engine's center switches on the theorem's or the nominal bound: the sound bound's switching (tight)
    rests on the sensors' reports of the network they had, which only a cluster sends (I25)."""
    if faulted and bound == "tight":
        raise CliError("--bound tight: with faults the engine's center would switch on the nominal bound (the sound "
                       "bound's switching needs the sensors' reports, a cluster's: tasknet up); use --bound nominal "
                       "or theorem")


def _faults_file(path: str, sc) -> tuple:
    """The [[faults]] tables of a --faults FILE, checked like a scenario's."""
    from tasknet.deploy.results.files import read_toml
    from tasknet.model.faults import FaultError, parse_faults

    data = read_toml(path, "faults file")
    extra = set(data) - {"faults"}
    if extra:
        raise CliError(f"{path}: {sorted(extra, key=str)[0]}: unknown field (a faults file holds [[faults]] tables "
                       "only)")
    try:
        return parse_faults(data.get("faults", []), sc.n_sensors, sc.horizon)
    except FaultError as exc:
        raise CliError(f"{path}: {exc}") from None


def _period(text: str) -> float | str:
    """--period: milliseconds, or auto."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of ms or auto, got {text!r}") from None


def _check_links(sc, faults: tuple) -> None:
    from tasknet.model.faults import FaultError, check_edge

    for f in faults:
        if f.peer:
            try:
                check_edge(f.node, f.peer, sc.adjacency)
            except FaultError as exc:
                raise CliError(f"faults: {f.describe()} at tick {f.tick}: {exc}") from None


def _hosts(args: argparse.Namespace, sc, faults: tuple):
    """--hosts N|FILE: the placement, on a machine that can emulate it; host faults name its hosts."""
    from tasknet.deploy.hosts.netns import unavailable
    from tasknet.deploy.hosts.placement import HostsError, hosts_option

    named = sorted({f.host for f in faults if f.host})
    if args.hosts is None:
        if named:
            raise CliError(f"faults: {named[0]}: partition and reconnect need emulated hosts (--hosts)")
        return None
    if args.topology != "router":
        raise CliError(f"--hosts: each host has its own router; not with --topology {args.topology}")
    try:
        hosts = hosts_option(args.hosts, sc)
        for host in named:
            hosts.check_host(host)
    except HostsError as exc:
        raise CliError(str(exc)) from None
    why = unavailable()
    if why:
        raise CliError(f"--hosts: {why}")
    return hosts


