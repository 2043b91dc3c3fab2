"""`tasknet sweep SCENARIO --vary NAME=V1,V2,... [--vary ...] --runs R [--cluster K]` (deploy/results/sweep.py)."""

from __future__ import annotations

import argparse
import time

from tasknet.deploy.cli.cli_args import (
    CliError,
    _check_seed,
    _faults_file,
    _load,
    check_engine_bound,
    check_runs,
)
from tasknet.model.sweep import PARAMETERS

SWEEP_MARKS = ("sweep.json",)   # an earlier sweep, which a new one may replace
MAX_RUNS = 20_000   # points x runs of a sweep without --large (the paper's 100-run points: 200 of them, ~10 min)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    from tasknet.model.system import BOUND_KINDS

    names = "; ".join(f"{p.name}: {p.what}" for p in PARAMETERS.values())
    p = sub.add_parser("sweep", help="a grid of fault parameters, each point R runs in the engine (K of them also as "
                                     "clusters, checked against it): sweep.json, sweep.parquet, a figure")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--vary", action="append", required=True, metavar="NAME=V1,V2,...",
                   help=f"a parameter and its values ({names}); twice for a grid")
    p.add_argument("--runs", type=int, help="Monte Carlo runs a point (default: the scenario's run.runs)")
    p.add_argument("--seed", type=int, help="base seed (default: the scenario's run.seed)")
    p.add_argument("--bound", choices=[b for b in BOUND_KINDS if b != "tight"],
                   help="bound behind f(t): theorem (eq. 6) or nominal (default: the scenario's)")
    p.add_argument("--at", type=int, help="tick the faults start (default: 0 for loss and s_loss, the last "
                                          "stage's start, its earlier stages at full length, for cuts and s_down)")
    p.add_argument("--faults", help="faults file applied at every point as well (what the engine applies)")
    p.add_argument("--cluster", type=int, default=0, metavar="K",
                   help="run K points (spread over the grid, the last first) as lock-step clusters too, each "
                        "checked against the engine (exit 1 if one differs)")
    p.add_argument("--sound", type=int, default=0, metavar="S",
                   help="audit the first S runs of each point with the bound sound for the network each had "
                        "(~6 s a paper run): was it false, would it have certified the event switches")
    p.add_argument("--insecure", action="store_true", help="the cluster points without TLS or logins")
    p.add_argument("--out", help="output folder (default runs/<timestamp>-<scenario>-sweep)")
    p.add_argument("--no-figure", action="store_true", help="skip the figure")
    p.add_argument("--large", action="store_true", help=f"allow more than {MAX_RUNS} runs in all (points x runs)")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from tasknet.deploy.cli.cli_args import _out_dir, _Progress
    from tasknet.deploy.results.sweep import SweepOptions, label, run_sweep
    from tasknet.model.faults import FaultError
    from tasknet.model.sweep import SweepError, default_at, grid, parse_vary

    sc = _load(args.scenario)
    runs = check_runs(sc, args.runs)
    _check_seed(args.seed)
    bound = args.bound or sc.bound_kind
    try:
        varies = [parse_vary(v, sc) for v in args.vary]
        points = grid(varies)
    except SweepError as exc:
        raise CliError(str(exc)) from None
    if len(points) * runs > MAX_RUNS and not args.large:
        raise CliError(f"--vary: {len(points)} points x {runs} runs = {len(points) * runs} runs, more than "
                       f"{MAX_RUNS}; ask for it with --large")
    names = [n for n, _ in varies]
    at = default_at(sc, names) if args.at is None else args.at
    if not 0 <= at < sc.horizon:
        raise CliError(f"--at: must be a tick in 0..{sc.horizon - 1}, got {at}")
    if not 0 <= args.cluster <= len(points):
        raise CliError(f"--cluster: must be in 0..{len(points)} (the grid's points), got {args.cluster}")
    if not 0 <= args.sound <= runs:
        raise CliError(f"--sound: must be in 0..{runs} (the runs of a point), got {args.sound}")
    base = tuple(sorted(sc.faults + (_faults_file(args.faults, sc) if args.faults else ()), key=lambda f: f.tick))
    check_engine_bound(bound, True)
    from tasknet.model.engine_faults import LinkFaults
    from tasknet.model.sweep import point_faults

    seed = sc.seed if args.seed is None else args.seed
    try:
        LinkFaults(sc, base)
    except FaultError as exc:
        raise CliError(f"{args.faults or sc.source}: {exc}") from None
    for point in points:   # (every point's faults as the engine takes them, before any work)
        try:
            LinkFaults(sc, [*base, *point_faults(sc, point, at, seed)])
        except SweepError as exc:
            raise CliError(str(exc)) from None
        except FaultError as exc:
            raise CliError(f"--vary {label(point)}: {exc}") from None
    out = _out_dir(args.out, f"{sc.name}-sweep", replaces=SWEEP_MARKS)
    bar = _Progress(f"sweep {sc.name}")
    total = len(points)

    def progress(k: int, what: str, fraction: float) -> None:
        bar.label = f"sweep {sc.name} {what}"
        bar(int(1000 * (k + fraction)), 1000 * total)

    peak_from = max(at, int(sc.T_u + sc.stage_lengths[0] // 2))
    opts = SweepOptions(varies=varies, points=points, runs=runs, seed=seed,
                        bound=bound, at=at, peak_from=peak_from, base_faults=base, cluster=args.cluster,
                        sound=args.sound,
                        insecure=args.insecure, progress=progress)
    started = time.perf_counter()
    result = run_sweep(sc, opts, out)
    bar.close()
    if not args.no_figure:
        from tasknet.deploy.results.figures import sweep_figure

        sweep_figure(result, out / "sweep.png")
    print(f"{sc.name}: {len(points)} point(s) x {runs} run(s) in {time.perf_counter() - started:.1f} s -> {out}")
    for p in result["points"]:
        est = p["est_final"]
        switches = ", ".join(f"{s['t_median']:.0f} ({s['event']} event / {s['timeout']} timeout)"
                             if s["t_median"] is not None else "none" for s in p["switches"])
        print(f"  {label(p['params']):<22} final error {est['median']:.3g} [{est['p5']:.3g}, {est['p95']:.3g}]  "
              f"bound false in {p['runs_bound_violated']}/{p['runs']} runs, unsafe in {p['runs_unsafe']}/{p['runs']}"
              f"  switches {switches}")
        snd = p["sound"]
        if snd is not None:
            print(f"    sound bound: false in {snd['runs_false']}/{snd['runs']} audited runs; would have certified "
                  f"{snd['certified']} of their {snd['event_switches']} event switches")
        c = p["cluster"]
        if c is not None:
            largest = max(c.get("largest", {"-": float("nan")}).values())
            print(f"    as a cluster: {c['outcome']}, " + ("equals the engine" if c["agrees"] else "DIFFERS from the "
                  "engine") + f" (largest difference {largest:.2g}; {c['out']})")
    return 0 if result["agrees"] else 1
