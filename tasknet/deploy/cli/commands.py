"""`tasknet`: check, bounds, simulate, report (and, as the cluster lands, up and node)."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from tasknet.deploy.cli import interrupt
from tasknet.deploy.cli.cli_args import (  # noqa: F401  (names other modules import from here)
    EXIT_USAGE,
    RUN_MARKS,
    CliError,
    _check_seed,
    _engine_faults,
    _figure_path,
    _fmt,
    _load,
    _out_dir,
    _Parser,
    _period,
    _Progress,
    check_deadline,
    check_endpoints,
    check_engine_bound,
    check_rerun_url,
    check_runs,
    scenario_path,
)


def cmd_check(args: argparse.Namespace) -> int:
    from tasknet.deploy.results.records import graph_summary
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


def cmd_simulate(args: argparse.Namespace) -> int:
    from tasknet.deploy.results.records import read_run, write_run
    from tasknet.model.simulate import simulate

    sc = _load(args.scenario)
    runs = check_runs(sc, args.runs)
    if args.run < 0:
        raise CliError(f"--run: must be >= 0, got {args.run}")
    _check_seed(args.seed)
    from tasknet.deploy.cli.cli_bounds import check_bound

    check_bound(sc, args.bound)
    faults = _engine_faults(sc, args.faults, args.hosts)
    check_engine_bound(args.bound or sc.bound_kind, faults is not None)
    out = _out_dir(args.out, sc.name)
    bar = _Progress(f"simulate {sc.name} x{runs}")
    res = simulate(sc, runs=runs, first_run=args.run, seed=args.seed, progress=bar, bound=args.bound,
                   faults=faults)
    bar.close()
    from tasknet.deploy.results.certify import certify, engine_realised
    from tasknet.deploy.results.finish import certificate_outcome, outcome_kind
    from tasknet.model.certificate import describe

    certificate, columns = certify(res, realised=engine_realised(res, faults) if faults is not None else None)
    code, reason = certificate_outcome(0, "complete", certificate)
    applied = [f"{f.describe()} at tick {f.tick}" for f in faults.events] if faults is not None else []
    summary = write_run(res, out, "inprocess", {"bound": res.bound, "certificate": certificate,
                                                 "outcome": outcome_kind(code), "reason": reason,
                                                 "engine_faults": applied}, columns)
    if not args.no_figures:
        from tasknet.deploy.results.figures import draw_all  # (matplotlib: only to draw)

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


def build_parser() -> argparse.ArgumentParser:
    from tasknet.deploy.cli.cli_bounds import cmd_bounds
    from tasknet.deploy.cli.cli_up import cmd_chaos, cmd_node, cmd_up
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
    p.add_argument("--hold-at", type=int, metavar="T",
                   help="lock-step: hold the run at tick T until `tasknet go` (live faults meanwhile act from step T)")
    p.add_argument("--period", type=_period, help="realtime tick period in ms (default 100), or auto: "
                                                   "measured by a short lock-step run first (launch/autoperiod.py)")
    p.add_argument("--faults", help="TOML file of [[faults]] tables to apply (added to the scenario's)")
    p.add_argument("--hosts", help="spread the nodes over emulated hosts: a number, or a hosts TOML file "
                                   "(docs/hosts.md; needs root)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--viewer", action="store_true", help="open the native Rerun viewer on a live hub")
    view.add_argument("--web", action="store_true", help="serve the Rerun web viewer and print its URL")
    view.add_argument("--rerun-url", help="stream to an existing Rerun server at this gRPC URL")
    view.add_argument("--no-rerun", action="store_true", help="no telemetry")
    p.add_argument("--no-figures", action="store_true",
                   help="records and summary only (`tasknet report RUN` draws the figures later)")
    p.add_argument("--sensor-telemetry", choices=("relay", "direct"), default="relay",
                   help="relay (default): each sensor's rows reach the recording over the bus, through the "
                        "launcher's stream; direct: every sensor streams to Rerun itself (slower, README)")
    p.set_defaults(func=cmd_up)

    from tasknet.deploy.cli.cli_cluster import add_parsers

    add_parsers(sub)

    p = sub.add_parser("node", help="run one role as this process (what `up` starts; for other hosts)")
    from tasknet.deploy.launch.node import add_arguments

    add_arguments(p)
    p.set_defaults(func=cmd_node)

    from tasknet.deploy.cli.cli_runs import add_parsers as add_run_parsers
    from tasknet.deploy.cli.cli_sweep import add_parsers as add_sweep_parsers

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
    p.add_argument("--no-figures", action="store_true",
                   help="records and summary only (`tasknet report RUN` draws the figures later)")
    p.set_defaults(func=cmd_chaos)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        return _command(sys.argv[1:] if argv is None else argv)
    except (KeyboardInterrupt, ImportError) as exc:
        return interrupt.refuse_unless_interrupt(exc)
    except BrokenPipeError:
        return 1


def _command(argv: list[str]) -> int:
    from tasknet.bus.records import RecordsError
    from tasknet.bus.security import CredentialsError
    from tasknet.model.system import ScenarioError

    if argv[:1] == ["router"]:   # `tasknet router ...`: a host's Zenoh router (launch/router.py, launch/plan.py)
        from tasknet.deploy.launch.router import main as router_main

        return router_main(argv[1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except (CliError, ScenarioError, RecordsError, CredentialsError) as exc:
        print(f"tasknet: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
