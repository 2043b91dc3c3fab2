"""`tasknet up`, `tasknet node` and `tasknet chaos`: a cluster on this machine, one role of one, a chaos run.

`plan_up` checks every argument of `up` and makes nothing, so the Python API (deploy/api.py) checks a Cluster's
arguments with the same words before it starts one."""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tasknet.deploy.cli.cli_args import (
    RUN_MARKS,
    CliError,
    _check_links,
    _check_seed,
    _faults_file,
    _hosts,
    _load,
    _out_dir,
    check_deadline,
    check_rerun_url,
)
from tasknet.model.faults import paused_for_good


def cmd_chaos(args: argparse.Namespace) -> int:
    from tasknet.bus.session import StopFlag
    from tasknet.deploy.launch.chaos import run_chaos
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
    from tasknet.deploy.cli.cli_bounds import check_bound

    check_bound(sc, args.bound)
    if args.period is not None and not args.realtime:
        raise CliError("--period: only with --realtime")
    period = (args.period if args.period is not None else 100.0) if args.realtime else None
    if period is not None and not 0 < period <= 60_000:
        raise CliError(f"--period: must be in (0, 60000] ms, got {period:g}")
    out = _out_dir(args.out, "", replaces=RUN_MARKS) if args.out else None
    return run_chaos(sc, args.seed, args.rate, out, StopFlag(), hosts, args.json, args.bound,
                     None if period is None else period / 1000, figures=not args.no_figures)


def cmd_node(args: argparse.Namespace) -> int:
    from tasknet.deploy.launch.node import run_node

    return run_node(args, CliError)


@dataclass
class UpPlan:
    """What `tasknet up` will run, every argument checked and nothing made yet (the API checks a Cluster's
    arguments the same way: deploy/api.py)."""
    sc: Any
    run_id: str
    rerun: str
    grace_s: float
    period: float | str | None
    faults: tuple
    hosts: Any


def plan_up(args: argparse.Namespace) -> UpPlan:
    """Every check of `tasknet up`'s arguments, in the CLI's words; CliError (or ScenarioError) at the first."""
    from tasknet.deploy.launch.freezes import GRACE_S

    sc = _load(args.scenario, keep=True)   # the roles forked from here inherit it
    if args.run < 0:
        raise CliError(f"--run: must be >= 0, got {args.run}")
    rerun = "none" if args.no_rerun else "viewer" if args.viewer else "web" if args.web else \
        "url" if args.rerun_url else "save"
    run_id = args.run_id or new_run_id_of(sc)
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
    if args.hold_at is not None and (args.realtime or not 0 <= args.hold_at < sc.horizon):
        raise CliError("--hold-at: lock-step only (in realtime the wall clock paces the run)" if args.realtime else
                       f"--hold-at: must be a tick of the run (0..{sc.horizon - 1}), got {args.hold_at}")
    if args.insecure and (args.audit or args.tls):
        raise CliError(f"{'--audit' if args.audit else '--tls'}: not with --insecure (no credentials at all)")
    period = (args.period if args.period is not None else 100.0) if args.realtime else None
    if period is not None and period != "auto" and not 0 < period <= 60_000:
        raise CliError(f"--period: must be in (0, 60000] ms or auto, got {period:g}")
    faults = tuple(sorted(sc.faults + (_faults_file(args.faults, sc) if args.faults else ()), key=lambda f: f.tick))
    stuck = paused_for_good(faults)
    if stuck is not None:
        raise CliError(f"faults: pause {stuck.node} at tick {stuck.tick} with no resume after it (nor for_s): no tick "
                       "would pass from there, and the run could not end; add a resume")
    from tasknet.deploy.cli.cli_bounds import check_bound

    check_bound(sc, args.bound)
    hosts = _hosts(args, sc, faults)
    _check_links(sc, faults)
    return UpPlan(sc, run_id, rerun, grace, period, faults, hosts)


def new_run_id_of(sc) -> str:
    from tasknet.deploy.launch.up import new_run_id

    return new_run_id(sc)


def cmd_up(args: argparse.Namespace) -> int:
    from tasknet import native
    from tasknet.bus.session import StopFlag
    from tasknet.deploy.launch.up import UpOptions, run_cluster
    from tasknet.deploy.results.finish import EXIT_INTERRUPTED, RunEnd, RunInfo, finish_run

    plan = plan_up(args)
    sc, run_id, period, faults, hosts = plan.sc, plan.run_id, plan.period, plan.faults, plan.hosts
    out = _out_dir(args.out or str(Path("runs") / run_id), sc.name)   # (after every check: nothing made in vain)
    opts = UpOptions(run=args.run, seed=args.seed, out=out, topology=args.topology, rerun=plan.rerun,
                     rerun_url=args.rerun_url, deadline_s=args.deadline,
                     period_s=period / 1000 if period not in (None, "auto") else None, faults=faults, bound=args.bound,
                     fork=not args.fresh_interpreters, secure=not args.insecure, audit=args.audit, tls=args.tls,
                     hosts=hosts, relay_telemetry=args.sensor_telemetry == "relay", grace_s=plan.grace_s,
                     hold_at=args.hold_at)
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
                   hosts=len(hosts.names) if hosts else 0, figures=not args.no_figures)
    end = RunEnd(outcome.code, outcome.message, time.perf_counter() - started, outcome.startup_s, outcome.lost,
                 outcome.restarted, cluster.exit_codes(), recorder_dropped)
    return finish_run(sc, out, info, end)


def _auto_period(sc, opts, run_id: str, stop) -> float | None:
    """--period auto (deploy/launch/autoperiod.py); None if Ctrl-C stopped the calibration."""
    from tasknet.deploy.launch.autoperiod import CalibrationError, choose_period

    try:
        return choose_period(sc, opts, run_id, stop)
    except CalibrationError as exc:
        raise CliError(f"--period auto: {exc}") from None


