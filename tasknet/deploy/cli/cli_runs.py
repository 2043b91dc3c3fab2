"""The commands on run directories: `tasknet report DIR` (redraw, or merge an orphan's records), `tasknet compare
BASELINE RUN` (a fault run against its fault-free baseline, deploy/results/compare.py) and `tasknet replay RUN` (a
cluster run again in the engine from its records, deploy/results/replay_run.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tasknet.deploy.cli.cli_args import CliError, _figure_path, _load
from tasknet.deploy.cli.cli_cluster import one_run


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="redraw the figures of a run directory (merge its records first if its "
                                      "launcher died)")
    p.add_argument("dir", nargs="?", help="run directory written by simulate or up (the same as --run; default: "
                                          "the newest run under runs/)")
    p.add_argument("--run", help="run directory or run id under runs/")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("compare", help="a fault run against its fault-free baseline: switches, errors, the "
                                       "worst ratios and the sensors hit hardest, and a figure")
    p.add_argument("baseline", help="run directory of the fault-free run")
    p.add_argument("run", nargs="?", help="run directory of the run with faults, same scenario (the same as --run; "
                                          "default: the newest run under runs/)")
    p.add_argument("--run", dest="run_option", help="run directory or run id under runs/")
    p.add_argument("--figure", help="figure to write (default RUN/figures/compare.png)")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("replay", help="run a cluster run again in the engine from what its records say each sensor "
                                      "summed and used, and print the largest difference (exit 1 above the "
                                      "tolerance)")
    p.add_argument("run", nargs="?", help="run directory written by up (the same as --run; default: the newest "
                                          "run under runs/)")
    p.add_argument("--run", dest="run_option", help="run directory or run id under runs/")
    p.add_argument("--tolerance", type=float, default=None, help="largest difference allowed (default 1e-9)")
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.set_defaults(func=cmd_replay)


def run_folder(run: str | None, root: Path = Path("runs")) -> Path:
    """A run folder: RUN as a folder, or a run id under runs/, or (None) the newest run under runs/."""
    if run is not None:
        path = Path(run)
        if path.is_dir() or not (root / run).is_dir():
            return path
        return root / run
    runs = [p.parent for name in ("summary.json", "run.json") for p in root.glob(f"*/{name}")]
    if not runs:
        raise CliError(f"no run under {root}/: name one (a run folder or a run id)")
    return max(set(runs), key=lambda p: p.stat().st_mtime)


def cmd_replay(args: argparse.Namespace) -> int:
    import json
    import math

    from tasknet.deploy.results.files import FileError
    from tasknet.deploy.results.records import missing_run_file
    from tasknet.deploy.results.replay_run import TOLERANCE, format_report, replay_run
    from tasknet.deploy.results.run_folder import read_summary

    tolerance = TOLERANCE if args.tolerance is None else args.tolerance
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise CliError(f"--tolerance: must be a number >= 0, got {args.tolerance}")
    run_dir = run_folder(one_run(args.run, args.run_option))
    if not run_dir.is_dir():
        raise CliError(f"{run_dir}: no such run folder")
    missing = missing_run_file(run_dir)
    if missing:
        raise CliError(f"{run_dir}: not a run directory (no {missing})")
    summary = read_summary(run_dir)
    if summary.get("engine") == "inprocess":
        raise CliError(f"{run_dir}: a run of the engine (tasknet simulate) has no records to replay: "
                       "replay a run of `tasknet up`")
    if not (run_dir / "records" / "center").is_dir() or not (run_dir / "records" / "plant").is_dir():
        raise CliError(f"{run_dir}: its records lack the center's or the plant's: nothing to replay")
    sc = _load(str(run_dir / "scenario.toml"))
    from tasknet.model.validate import MAX_SEED

    first_run, seed = summary.get("first_run", 0), summary.get("seed", sc.seed)
    for name, value, high in (("first_run", first_run, 10 ** 9), ("seed", seed, MAX_SEED)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
            raise CliError(f"{run_dir}/summary.json: {name}: must be an integer in 0..{high}, got {value!r}")
    try:
        report, _ = replay_run(sc, run_dir, first_run, seed)
    except (FileError, KeyError, ValueError, IndexError, TypeError) as exc:
        raise CliError(f"{run_dir}: its records cannot be replayed ({exc.__class__.__name__}: "
                       f"{str(exc).splitlines()[0][:160] if str(exc) else ''})") from None
    if args.json:
        print(json.dumps(report.as_dict(tolerance), indent=1))
    else:
        print(format_report(report, tolerance))
    return 0 if report.held(tolerance) else 1


def cmd_compare(args: argparse.Namespace) -> int:
    from tasknet.deploy.results.compare import CompareError, compare, draw_comparison, format_comparison

    args.run = str(run_folder(one_run(args.run, args.run_option)))
    try:
        c = compare(Path(args.baseline), Path(args.run))
    except CompareError as exc:
        raise CliError(str(exc)) from None
    figure = _figure_path(args.figure) if args.figure else Path(args.run) / "figures" / "compare.png"
    try:
        text = format_comparison(c, figure)
        draw_comparison(c, figure)
    except (KeyError, TypeError, ValueError, IndexError) as exc:   # (fields of the right type that disagree)
        raise CliError(f"{args.baseline}, {args.run}: their files disagree, they cannot be compared "
                       f"({exc.__class__.__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    print(text)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from tasknet.deploy.results.figures import draw_all
    from tasknet.deploy.results.records import missing_run_file
    from tasknet.deploy.results.run_folder import read_run

    run_dir = run_folder(one_run(args.dir, args.run))
    _sweep_namespaces()
    if not (run_dir / "summary.json").exists() and (run_dir / "run.json").is_file() \
            and (run_dir / "records").is_dir():
        return _report_orphan(run_dir)
    if not run_dir.is_dir():
        raise CliError(f"{run_dir}: no such run folder")
    missing = missing_run_file(run_dir)
    if missing:
        raise CliError(f"{run_dir}: not a run directory (no {missing})")
    summary, trace = read_run(run_dir)   # (checked: one line naming the file and field, deploy/results/run_folder.py)
    sc = _load(str(run_dir / "scenario.toml"))
    _fits(sc, trace, run_dir)
    code = _reaudit(sc, run_dir, summary, trace)
    try:
        made = draw_all(sc, trace, summary, run_dir / "figures")
    except (KeyError, TypeError, ValueError, IndexError) as exc:   # (fields of the right type that disagree)
        raise CliError(f"{run_dir}: its files disagree, the figures cannot be drawn ({exc.__class__.__name__}: "
                       f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    print(f"{run_dir}: drew {len(made)} figures in {run_dir / 'figures'}")
    return code


def _fits(sc, trace, run_dir: Path) -> None:
    """The trace is of this scenario: its vectors have the plant's order and one per sensor."""
    x, xhat = trace.column("x").to_pylist(), trace.column("xhat").to_pylist()
    if len(x[0]) != sc.n or (xhat[0] and (len(xhat[0]) != sc.n_sensors or len(xhat[0][0]) != sc.n)):
        raise CliError(f"{run_dir}/trace.parquet: its vectors do not fit {sc.name} ({sc.n} states, "
                       f"{sc.n_sensors} sensors): not this scenario's run")


def _reaudit(sc, run_dir: Path, summary: dict, trace) -> int:
    """The certificate again from what the trace says now (model/certificate.py); summary.json is brought up to
    date if it changed.  Returns EXIT_UNSAFE for a run that switched by event outside its target ball, EXIT_UNSOUND
    for one whose tight bound was below the truth, else 0."""
    import json

    from tasknet.deploy.results.certify import recertify
    from tasknet.deploy.results.finish import EXIT_UNSAFE, EXIT_UNSOUND, certificate_outcome, outcome_code, outcome_kind
    from tasknet.deploy.results.records import json_safe
    from tasknet.model.certificate import describe

    try:
        cert = recertify(sc, trace, summary)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise CliError(f"{run_dir}: its trace cannot be audited ({exc.__class__.__name__}: "
                       f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    runs = int(summary.get("runs") or 1)
    which = f" (run {summary.get('first_run', 0)} of {runs}, from its trace)" if runs > 1 else ""
    print(f"  certificate{which}: {describe(cert)}")
    outcome = summary.get("outcome", "complete")
    code = 0 if outcome in ("unsafe", "unsound") else outcome_code(outcome)   # (the verdict is made again)
    code, reason = certificate_outcome(code, summary.get("reason", outcome), cert)
    verdict = code in (EXIT_UNSAFE, EXIT_UNSOUND)
    before = summary.get("certificate") or {}
    if before.get("unsafe_switches") != cert["unsafe_switches"] and (runs == 1 or cert["unsafe_switches"]) or \
            (runs == 1 and "certificate" not in summary) or (verdict and outcome != outcome_kind(code)):
        summary["certificate"] = cert   # (a batch's own numbers stand unless the verdict changed)
        if verdict:
            summary.update(outcome=outcome_kind(code), reason=reason, complete=False)
        (run_dir / "summary.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    if verdict:
        print(f"  outcome: {outcome_kind(code)}: {reason}")
        return code
    return 0


def _sweep_namespaces() -> None:
    """Remove the emulated hosts of launchers that were killed (deploy/hosts/netns.py), saying so."""
    from tasknet.deploy.hosts.netns import sweep, unavailable

    if unavailable() is None:
        gone = sweep()
        if gone:
            print(f"tasknet: removed {len(gone)} namespaces left by launchers that died: {', '.join(gone)}")


def _report_orphan(run_dir: Path) -> int:
    """A cluster run whose launcher died before it wrote the summary: merge what the nodes recorded."""

    from tasknet.bus.records import read_rows
    from tasknet.deploy.results.finish import EXIT_FAILED, RunEnd, RunInfo, finish_run, orphaned
    from tasknet.deploy.results.merge import counters
    from tasknet.deploy.results.run_folder import read_run_file

    busy = orphaned(run_dir)   # (run.json checked: one line naming what is wrong, deploy/results/run_folder.py)
    if busy:
        raise CliError(f"{run_dir}: the run is not over ({busy}); report it when it has ended")
    sc = _load(str(run_dir / "scenario.toml"))
    info = RunInfo.from_run_file(run_dir / "run.json", sc)
    run_file = read_run_file(run_dir / "run.json")
    started = float(run_file.get("started_at") or 0.0)
    center = run_dir / "records" / "center"
    last_wall = max((r["wall"] for r in read_rows(center)), default=started) if center.is_dir() else started
    lost = tuple(sorted(name.replace("-", "/") for name, c in counters(run_dir / "records").items()
                        if c is None and name.startswith("sensor-")))
    wall = max(0.0, last_wall - started) if started else 0.0
    if run_file.get("planned"):   # tasknet plan: no launcher at all
        found = counters(run_dir / "records")
        ended = [r for r in ("plant", "center") if found.get(r) is not None]
        print(f"tasknet report: {run_dir} is a planned run (tasknet plan): merging the nodes' records")
        end = RunEnd(0, "complete (a planned run; records merged by tasknet report)", wall, lost=lost) \
            if len(ended) == 2 else RunEnd(EXIT_FAILED, "the plant or the center did not finish", wall, lost=lost)
    else:
        print(f"tasknet report: {run_dir} has no summary (its launcher died): merging the nodes' records")
        end = RunEnd(EXIT_FAILED, "the launcher died before the run ended (merged afterwards by tasknet report)",
                     wall, lost=lost)
    code = finish_run(sc, run_dir, info, end)
    return 0 if (run_dir / "summary.json").is_file() else code or 1   # (merged: the report did its job)
