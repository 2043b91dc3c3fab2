"""`tasknet`: check, bounds, simulate, report (and, as the cluster lands, up and node)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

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


def cmd_check(args: argparse.Namespace) -> int:
    from tasknet.deploy.records import graph_summary
    from tasknet.model.bounds import assumption_report, theorem_bounds

    sc = _load(args.scenario)
    report = assumption_report(sc, theorem_bounds(sc))
    g = graph_summary(sc)
    print(f"{sc.source}: scenario '{sc.name}' is valid")
    dims = sorted(set(int(m) for m in sc.output_dims))
    print(f"  system      n = {sc.n}, p = {sc.p}, N = {sc.n_sensors} sensors, outputs per sensor {dims}")
    print(f"  graph       {g['edges']} edges, lambda_2 = {g['lambda2']:.4f}, lambda_max = {g['lambda_max']:.4f}, "
          f"alpha = {sc.alpha:.4g} (< {report['alpha_max']:.4g})")
    print(f"  tasks       {sc.n_stages} stages of {list(map(int, sc.stage_lengths))} ticks, "
          f"schedule s = {[int(s) + 1 for s in sc.schedule]}, horizon {sc.horizon}")
    marks = {True: "holds", False: "FAILS"}
    print(f"  (ii)  A+BK Schur       {marks[report['A_plus_BK_schur']]} "
          f"(spectral radius {report['A_plus_BK_spectral_radius']:.4g})")
    print(f"  (iii) A-GC Schur       {marks[report['A_minus_GC_schur']]} "
          f"(spectral radius {report['A_minus_GC_spectral_radius']:.4g})")
    print(f"  (iv)  graph connected  {marks[report['graph_connected']]}")
    print(f"  (8)   rho, tau, gamma  {marks[report['condition_8'] and report['gamma_ge_gamma0']]}")
    print(f"  (7)   L >= ceil(L_0)   {marks[report['L_ge_L0']]} (L = {sc.L}, ceil(L_0) = {report['L0_ceil']})")
    radii = report["error_map_radius"]
    stable = all(r < 1 for r in radii.values())
    shown = ", ".join(f"s={s}: {r:.4f}" for s, r in radii.items())
    print(f"  error map at L = {sc.L}   {'stable' if stable else 'UNSTABLE'} for the scheduled sensors ({shown})")
    return 0


class _Progress:
    """Progress of the in-process engine: a bar with ticks/s."""

    def __init__(self, label: str) -> None:
        from tasknet.deploy.progress import ProgressLine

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
    """The run directory to write, made now (deploy/files.py): a system folder, a file in the way, an unwritable
    place or a folder holding something else than an earlier run is one line, before any work."""
    from tasknet.deploy.files import out_folder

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


def cmd_simulate(args: argparse.Namespace) -> int:
    from tasknet.deploy.figures import draw_all
    from tasknet.deploy.records import read_run, write_run
    from tasknet.model.simulate import simulate

    sc = _load(args.scenario)
    runs = check_runs(sc, args.runs)
    if args.run < 0:
        raise CliError(f"--run: must be >= 0, got {args.run}")
    _check_seed(args.seed)
    from tasknet.deploy.cli_bounds import check_bound

    check_bound(sc, args.bound)
    faults = _engine_faults(sc, args.faults, args.hosts)
    check_engine_bound(args.bound or sc.bound_kind, faults is not None)
    out = _out_dir(args.out, sc.name)
    bar = _Progress(f"simulate {sc.name} x{runs}")
    res = simulate(sc, runs=runs, first_run=args.run, seed=args.seed, progress=bar, bound=args.bound,
                   faults=faults)
    bar.close()
    from tasknet.deploy.certify import certify, engine_realised
    from tasknet.deploy.finish import certificate_outcome, outcome_kind
    from tasknet.model.certificate import describe

    certificate, columns = certify(res, realised=engine_realised(res, faults) if faults is not None else None)
    code, reason = certificate_outcome(0, "complete", certificate)
    applied = [f"{f.describe()} at tick {f.tick}" for f in faults.events] if faults is not None else []
    summary = write_run(res, out, "inprocess", {"bound": res.bound, "certificate": certificate,
                                                 "outcome": outcome_kind(code), "reason": reason,
                                                 "engine_faults": applied}, columns)
    if not args.no_figures:
        _, trace = read_run(out)
        draw_all(sc, trace, summary, out / "figures")
    causes = ", ".join(f"t={s['t']} -> eta {s['to_eta']} by {s['cause']}" for s in summary["switches"])
    print(f"{sc.name}: {runs} run(s) x {res.ticks} ticks in {res.wall_s:.2f} s -> {out}")
    print(f"  switches (run {args.run}): {causes}")
    for st in summary["switch_ticks"]:
        print(f"  switch to eta {st['to_eta']}: ticks min {st['min']} / median {st['median']:g} / max {st['max']}, "
              f"{st['event']} by event, {st['timeout']} by timeout")
    err = summary["errors"]
    print(f"  final errors (run-averaged): estimation {err['estimation_final']:.4g}, "
          f"tracking {err['tracking_final']:.4g}")
    ev = summary["event_possible"]
    print(f"  chi_inf = {ev['chi_inf']:.4g}, phi_inf = {ev['phi_inf']:.4g} against task radii {ev['task_radii']}")
    print(f"  certificate: {describe(certificate)}")
    if code:
        print(f"  outcome: {outcome_kind(code)}: {reason}")
    return code


def cmd_chaos(args: argparse.Namespace) -> int:
    from tasknet.bus.session import StopFlag
    from tasknet.deploy.chaos import run_chaos
    from tasknet.model.chaos import SETTLE, WARMUP

    sc = _load(args.scenario)
    _check_seed(args.seed)   # (as up checks it: a schedule's seed is the run's)
    if not 0 < args.rate <= 50:
        raise CliError(f"--faults-per-100-ticks: must be in (0, 50], got {args.rate:g}")
    if sc.horizon <= WARMUP + SETTLE:
        raise CliError(f"{sc.source}: a horizon of {sc.horizon} ticks leaves no tick for a fault (chaos draws them "
                       f"after tick {WARMUP} and keeps the last {SETTLE} fault-free); use a longer scenario")
    args.topology = "router"
    hosts = _hosts(args, sc, ())
    from tasknet.deploy.cli_bounds import check_bound

    check_bound(sc, args.bound)
    if args.period is not None and not args.realtime:
        raise CliError("--period: only with --realtime")
    period = (args.period if args.period is not None else 100.0) if args.realtime else None
    if period is not None and not 0 < period <= 60_000:
        raise CliError(f"--period: must be in (0, 60000] ms, got {period:g}")
    out = _out_dir(args.out, "", replaces=RUN_MARKS) if args.out else None
    return run_chaos(sc, args.seed, args.rate, out, StopFlag(), hosts, args.json, args.bound,
                     None if period is None else period / 1000)


def _engine_faults(sc, path: str | None, hosts: str | None = None):
    """The scenario's [[faults]] and a --faults FILE's, as the engine applies them (model/engine_faults.py), with
    the nodes placed on --hosts N|FILE for partitions (only the placement: no namespace is made); None when there
    are none."""
    from tasknet.deploy.hosts import HostsError, hosts_option
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.faults import FaultError

    faults = tuple(sorted(sc.faults + (_faults_file(path, sc) if path else ()), key=lambda f: f.tick))
    if not faults:
        return None
    _check_links(sc, faults)
    try:
        placed = hosts_option(hosts, sc) if hosts is not None else None
        for host in sorted({f.host for f in faults if f.host} if placed else ()):
            placed.check_host(host)
    except HostsError as exc:
        raise CliError(str(exc)) from None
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
    from tasknet.deploy.files import read_toml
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


def cmd_node(args: argparse.Namespace) -> int:
    from tasknet.deploy.node import run_node

    return run_node(args, CliError)


def cmd_up(args: argparse.Namespace) -> int:
    from tasknet import native
    from tasknet.bus.session import StopFlag
    from tasknet.deploy.finish import EXIT_INTERRUPTED, RunEnd, RunInfo, finish_run
    from tasknet.deploy.freezes import GRACE_S
    from tasknet.deploy.up import UpOptions, new_run_id, run_cluster

    sc = _load(args.scenario, keep=True)   # the roles forked from here inherit it
    if args.run < 0:
        raise CliError(f"--run: must be >= 0, got {args.run}")
    rerun = "none" if args.no_rerun else "viewer" if args.viewer else "web" if args.web else \
        "url" if args.rerun_url else "save"
    run_id = args.run_id or new_run_id(sc)
    if any(c in run_id for c in "/*$?# "):
        raise CliError(f"--run-id: must be one key chunk (no / * $ ? # or spaces), got {run_id!r}")
    _check_seed(args.seed)
    check_deadline(args.deadline)
    grace = GRACE_S if args.grace is None else args.grace
    if not 0 < grace <= 600:
        raise CliError(f"--grace: must be in (0, 600] seconds, got {grace:g}")
    check_rerun_url(args.rerun_url)
    if args.period is not None and not args.realtime:
        raise CliError("--period: only with --realtime")
    if args.insecure and (args.audit or args.tls):
        raise CliError(f"{'--audit' if args.audit else '--tls'}: not with --insecure (no credentials at all)")
    period = (args.period if args.period is not None else 100.0) if args.realtime else None
    if period is not None and period != "auto" and not 0 < period <= 60_000:
        raise CliError(f"--period: must be in (0, 60000] ms or auto, got {period:g}")
    faults = tuple(sorted(sc.faults + (_faults_file(args.faults, sc) if args.faults else ()), key=lambda f: f.tick))
    from tasknet.deploy.cli_bounds import check_bound

    check_bound(sc, args.bound)
    hosts = _hosts(args, sc, faults)
    _check_links(sc, faults)
    out = _out_dir(args.out or str(Path("runs") / run_id), sc.name)   # (after every check: nothing made in vain)
    opts = UpOptions(run=args.run, seed=args.seed, out=out, topology=args.topology, rerun=rerun,
                     rerun_url=args.rerun_url, deadline_s=args.deadline,
                     period_s=period / 1000 if period not in (None, "auto") else None, faults=faults, bound=args.bound,
                     fork=not args.fresh_interpreters, secure=not args.insecure, audit=args.audit, tls=args.tls,
                     hosts=hosts, relay_telemetry=args.sensor_telemetry == "relay", grace_s=grace)
    stop = StopFlag()
    print(f"tasknet up: {sc.name}, {sc.n_sensors} sensors + plant + center, topology {args.topology}, "
          f"{hosts.summary(sc) + ', ' if hosts else ''}"
          f"{native.status()}, run {args.run}{', INSECURE (no TLS, logins or access control)' if args.insecure else ''}"
          f" -> {out}",
          flush=True)
    if period == "auto":
        period = _auto_period(sc, opts, run_id, stop)
        if period is None:
            return EXIT_INTERRUPTED
        opts.period_s = period / 1000
    started = time.perf_counter()
    cluster, outcome, recorder_dropped = run_cluster(sc, opts, out, run_id, stop)
    info = RunInfo(run_id=run_id, topology=args.topology, run=args.run,
                   seed=sc.seed if args.seed is None else args.seed, bound=args.bound or sc.bound_kind,
                   period_ms=period, faults=tuple(f.describe() + f" at tick {f.tick}" for f in faults),
                   secure=not args.insecure, audit=args.audit, tls=opts.uses_tls,
                   hosts=len(hosts.names) if hosts else 0)
    end = RunEnd(outcome.code, outcome.message, time.perf_counter() - started, outcome.startup_s, outcome.lost,
                 outcome.restarted, cluster.exit_codes(), recorder_dropped)
    return finish_run(sc, out, info, end)


def _auto_period(sc, opts, run_id: str, stop) -> float | None:
    """--period auto (deploy/autoperiod.py); None if Ctrl-C stopped the calibration."""
    from tasknet.deploy.autoperiod import CalibrationError, choose_period

    try:
        return choose_period(sc, opts, run_id, stop)
    except CalibrationError as exc:
        raise CliError(f"--period auto: {exc}") from None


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
    from tasknet.deploy.hosts import HostsError, hosts_option
    from tasknet.deploy.netns import unavailable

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


def build_parser() -> argparse.ArgumentParser:
    from tasknet.deploy.cli_bounds import cmd_bounds
    from tasknet.model.system import BOUND_HELP, BOUND_KINDS

    parser = _Parser(prog="tasknet", description="Distributed estimation and event-triggered task switching "
                     "(He, Hashemi, Johansson) as a sensor-network emulator.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("router", help="a host's Zenoh router, for runs across real hosts (tasknet plan prints its "
                                  "command; `tasknet router --help`)", add_help=False)
    p = sub.add_parser("check", help="validate a scenario and print its assumptions")
    p.add_argument("scenario", help="scenario TOML file")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("bounds", help="every constant of eq. (6), which assumptions hold, both bounds side by side")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--figure", help="also simulate run 0 with each bound and draw Fig. 5b for both to this PNG")
    p.set_defaults(func=cmd_bounds)

    p = sub.add_parser("simulate", help="run the in-process engine (Monte Carlo) and write records and figures")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--runs", type=int, help="Monte Carlo runs (default: the scenario's run.runs)")
    p.add_argument("--seed", type=int, help="base seed (default: the scenario's run.seed)")
    p.add_argument("--run", type=int, default=0, help="index of the first Monte Carlo run (default 0)")
    p.add_argument("--bound", choices=BOUND_KINDS, help=BOUND_HELP)
    p.add_argument("--out", help="output directory (default runs/<timestamp>-<scenario>)")
    p.add_argument("--no-figures", action="store_true", help="skip drawing figures")
    p.add_argument("--faults", help="faults file: its link cuts and heals applied at their ticks in every run "
                                    "(the scenario's own [[faults]] too)")
    p.add_argument("--hosts", help="the nodes placed as `up --hosts N|FILE` places them, for a faults file's "
                                   "partitions (no namespace is made)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("up", help="run a local cluster: router, plant, center and N sensors as processes")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--run", type=int, default=0, help="Monte Carlo run whose noise the plant draws (default 0)")
    p.add_argument("--seed", type=int, help="base seed (default: the scenario's run.seed)")
    p.add_argument("--out", help="run directory (default runs/<run-id>)")
    p.add_argument("--topology", choices=("router", "peer", "graph"), default="router",
                   help="Zenoh topology: router (default), peer (full mesh), graph (links = the sensor graph)")
    p.add_argument("--bound", choices=BOUND_KINDS, help=BOUND_HELP)
    p.add_argument("--deadline", type=float, default=10.0, help="lock-step watchdog per wait, seconds")
    p.add_argument("--grace", type=float, default=None,
                   help="seconds a frozen or cut-off role is waited for before it is lost (default 15)")
    p.add_argument("--run-id", help="run id: Zenoh namespace and Rerun recording id (default: made up)")
    p.add_argument("--fresh-interpreters", action="store_true",
                   help="start every role as a fresh interpreter instead of forking it from the launcher")
    p.add_argument("--insecure", action="store_true",
                   help="no TLS, logins or access control: anyone who reaches the endpoint may speak as any role")
    p.add_argument("--tls", action="store_true",
                   help="router topology: mutual TLS on every link as well as logins (peer and graph always use it)")
    p.add_argument("--audit", action="store_true",
                   help="log every access-control decision and count the denials per role in the summary (slow)")
    p.add_argument("--realtime", action="store_true", help="the plant ticks on the wall clock (default: lock-step)")
    p.add_argument("--period", type=_period, help="realtime tick period in ms (default 100), or auto: "
                                                   "measured by a short lock-step run first (deploy/autoperiod.py)")
    p.add_argument("--faults", help="TOML file of [[faults]] tables to apply (added to the scenario's)")
    p.add_argument("--hosts", help="spread the nodes over emulated hosts: a number, or a hosts TOML file "
                                   "(docs/hosts.md; needs root)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--viewer", action="store_true", help="open the native Rerun viewer on a live hub")
    view.add_argument("--web", action="store_true", help="serve the Rerun web viewer and print its URL")
    view.add_argument("--rerun-url", help="stream to an existing Rerun server at this gRPC URL")
    view.add_argument("--no-rerun", action="store_true", help="no telemetry")
    p.add_argument("--sensor-telemetry", choices=("relay", "direct"), default="relay",
                   help="relay (default): each sensor's rows reach the recording over the bus, through the "
                        "launcher's stream; direct: every sensor streams to Rerun itself (slower, README)")
    p.set_defaults(func=cmd_up)

    from tasknet.deploy.cli_cluster import add_parsers

    add_parsers(sub)

    p = sub.add_parser("node", help="run one role as this process (what `up` starts; for other hosts)")
    from tasknet.deploy.node import add_arguments

    add_arguments(p)
    p.set_defaults(func=cmd_node)

    from tasknet.deploy.cli_runs import add_parsers as add_run_parsers
    from tasknet.deploy.cli_sweep import add_parsers as add_sweep_parsers

    add_run_parsers(sub)
    add_sweep_parsers(sub)

    p = sub.add_parser("chaos", help="a random, reproducible fault schedule on a local cluster, then its invariants")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--seed", type=int, required=True, help="seed of the schedule (the same seed, the same faults)")
    p.add_argument("--faults-per-100-ticks", type=float, default=2.0, dest="rate",
                   help="how many faults per 100 ticks (default 2)")
    p.add_argument("--out", help="run directory (default runs/<run-id>-chaos<seed>)")
    p.add_argument("--hosts", help="emulated hosts, as for up (N or FILE): host partitions are drawn too")
    p.add_argument("--bound", choices=BOUND_KINDS, help=BOUND_HELP)
    p.add_argument("--json", action="store_true", help="the schedule and the invariants as one JSON document")
    p.add_argument("--realtime", action="store_true", help="on the wall clock (default: lock-step); freezes of the "
                                                           "plant and the center just before switches are drawn too")
    p.add_argument("--period", type=float, help="realtime tick period in ms (default 100)")
    p.set_defaults(func=cmd_chaos)
    return parser


def main(argv: list[str] | None = None) -> int:
    from tasknet.bus.records import RecordsError
    from tasknet.bus.security import CredentialsError
    from tasknet.model.system import ScenarioError

    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["router"]:   # `tasknet router ...`: a host's Zenoh router (deploy/router.py, deploy/plan.py)
        from tasknet.deploy.router import main as router_main

        return router_main(argv[1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except (CliError, ScenarioError, RecordsError, CredentialsError) as exc:
        print(f"tasknet: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("tasknet: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())


def entry() -> None:
    """Console-script entry point: the compiled hot path, while fresh, then the command."""
    from tasknet import native

    native.install()
    sys.exit(main())
