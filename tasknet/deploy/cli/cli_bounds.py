"""`tasknet bounds SCENARIO`: every constant of eq. (6), the assumptions, and both bounds side by side
(the tight one where the scenario's size allows it, model/validate.tight_cost)."""

from __future__ import annotations

import argparse
import json

import numpy as np

from tasknet.deploy.cli.cli_args import CliError, _figure_path, _fmt, _load


def tight_limit(sc) -> str | None:
    """Why the tight bound cannot be computed for this scenario's size (model/validate.tight_cost)."""
    from tasknet.model.validate import tight_cost

    return tight_cost(sc.horizon, sc.n_sensors, sc.n, int(sum(c.shape[0] for c in sc.C)))


def check_bound(sc, kind: str | None) -> None:
    """--bound tight on a scenario too large for it: one line."""
    why = tight_limit(sc) if kind in ("tight", "nominal") else None
    if why:
        raise CliError(f"--bound {kind}: {why}; use --bound theorem at this size")


def side_by_side(sc) -> list[dict]:
    """chi and phi of both bounds at a few ticks of a run in which every stage times out (the tight
    ones NaN where the scenario is too large for the tight bound: tight_limit)."""
    from tasknet.model.law import CenterLaw
    from tasknet.model.tight import TightBound, bounds_along, timeout_history

    ends = [int(sc.T_u + c - 1) for c in np.cumsum(sc.stage_lengths)]
    ticks = [t for t in sorted({0, sc.T_u, 10, 100, *ends}) if t < sc.horizon]
    law = CenterLaw(sc, 1)     # the theorem's phi restarts at each switch: drive it through timeouts
    far = np.full((1, sc.n), 1e12)
    theorem = {}
    for t in range(max(ticks) + 1):
        d = law.tick(t, far)
        theorem[t] = (float(d.chi[0]), float(d.phi[0]))
    tight = np.full((len(ticks), 2), np.nan) if tight_limit(sc) else \
        bounds_along(TightBound(sc), timeout_history(sc), np.array(ticks))
    return [{"t": t, "chi_theorem": theorem[t][0], "chi_tight": float(ct), "phi_theorem": theorem[t][1],
             "phi_tight": float(pt)} for t, (ct, pt) in zip(ticks, tight)]


def cmd_bounds(args: argparse.Namespace) -> int:
    from tasknet.model.bounds import assumption_report, stage_reach, theorem_bounds

    sc = _load(args.scenario)
    figure = _figure_path(args.figure) if args.figure else None
    tb = theorem_bounds(sc)
    data = {"scenario": sc.name, "theorem": tb.as_dict(), "assumptions": assumption_report(sc, tb),
            "task_radii": sc.ball_radii[1:].tolist(),
            "stages": stage_reach(sc, tb),
            "side_by_side": side_by_side(sc), "tight_skipped": tight_limit(sc)}
    if args.json:
        from tasknet.deploy.results.records import json_safe

        print(json.dumps(json_safe(data), indent=2))
        return 0
    print(f"{sc.source}: bounds of eq. (6) (kind = theorem)")
    for key, value in tb.as_dict().items():
        print(f"  {key:18s} {_fmt(value)}")
    print("  assumptions")
    for key, value in data["assumptions"].items():
        print(f"    {key:26s} {_fmt(value)}")
    radii = ", ".join(f"{r:g}" for r in sc.ball_radii[1:])
    print(f"  task radii         {radii}")
    print(f"  chi_inf = {tb.chi_inf:.4g} (10), phi_inf = {tb.phi_inf:.4g} (12), against radii {radii}")
    for st in data["stages"]:
        verdict = "may fire" if st["event_possible"] else "cannot fire"
        print(f"  stage {st['stage']} -> ball {st['target_ball']} (R = {st['target_radius']:g}): event {verdict}; "
              f"chi at its timeout tick {st['timeout_tick']} = {st['chi_at_timeout']:.4g}, "
              f"phi floor {st['phi_floor']:.4g}")
    if args.figure:
        check_bound(sc, "tight")
        from tasknet.deploy.results.figures import bound_comparison
        from tasknet.model.simulate import simulate

        runs = {kind: simulate(sc, runs=1, bound=kind) for kind in ("theorem", "tight")}
        bound_comparison(sc, runs, figure)
        for kind, res in runs.items():
            print(f"  run 0 with the {kind} bound: switches "
                  + ", ".join(f"t={w.t} by {w.cause}" for w in res.switches[0]))
        print(f"  figure: {args.figure}")
    print("  both bounds along a run whose stages all time out (tight: model/tight.py, bounds.kind = \"tight\")")
    if data["tight_skipped"]:
        print(f"    tight: not computed: {data['tight_skipped']}")
    print(f"    {'t':>6s} {'chi theorem':>12s} {'chi tight':>11s} {'ratio':>9s} {'phi theorem':>12s} "
          f"{'phi tight':>11s}")
    for row in data["side_by_side"]:
        ratio = row["chi_theorem"] / row["chi_tight"] if row["chi_tight"] else float("inf")   # q_x = 0: 0 at t = 0
        print(f"    {row['t']:6d} {row['chi_theorem']:12.4g} {row['chi_tight']:11.4g} "
              f"{ratio:9.3g} {row['phi_theorem']:12.4g} {row['phi_tight']:11.4g}")
    return 0
