"""`tasknet chaos SCENARIO --seed S`: a random fault schedule (model/chaos.py) applied to a real cluster,
then the invariants every run must keep, each printed with what was found.

    outcome    the summary's outcome is the one the table gives for this schedule (complete, or failed
               when it kills every sensor for good)
    processes  no process of the run is left
    namespaces no network namespace of the run is left (with --hosts)
    records    the plant's and the center's rows cover every tick, and every sensor alive at the end
               has rows to the end; the recording holds the same rows
    recovery   100 ticks after the last fault, or after the last rejoin if that came later (a restarted
               process rejoins when it is up, a second of wall time: 100-200 ticks of a fast lock-step run
               that does not wait for it; but at least the run's last 20 ticks), the estimation error of
               s(t) is within 10x of the
               fault-free run's (the in-process engine, same noise, the same sensor read), on average;
               the fault-free run goes without the sensors killed for good (fault_free, I21)
    certificate no switch by event with x(t) outside its target ball, and ||xhat_s - x|| and ||x - r|| within
               the bound sound for the network the run had (model/realised.py) on every tick -- and, with
               `--bound tight`, within the bound in use on every tick it certified (I34)

`--realtime --period MS`: the same on the wall clock, with freezes of the plant and the center just before the
fault-free run's switches among what is drawn (model/chaos.py).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tasknet.bus.records import read_records
from tasknet.deploy.launch.lifeline import pid_alive
from tasknet.deploy.launch.up import UpOptions, new_run_id, run_cluster
from tasknet.deploy.results.finish import RunEnd, RunInfo, finish_run
from tasknet.model.chaos import SETTLE, chaos_schedule, drawn, fault_kind, killed_for_good
from tasknet.model.faults import Fault
from tasknet.model.system import Scenario

RECOVERY_TICKS = 100
RECOVERY_LAST_TICKS = 20   # ... but at least the run's last this many ticks, after a late rejoin
RECOVERY_FACTOR = 10.0


@dataclass
class Check:
    name: str
    ok: bool
    detail: str


def run_chaos(sc: Scenario, seed: int, faults_per_100: float, out: Path | None, stop, hosts=None,
              as_json: bool = False, bound: str | None = None, period_s: float | None = None,
              figures: bool = True) -> int:
    """Draw the schedule, run it, check the invariants; 0 when every one held.  hosts: --hosts N's placement;
    as_json: one JSON document on stdout (the run's own summary goes to stderr); period_s: realtime."""
    placed = {h: hosts.nodes_on(h) for h in hosts.names} if hosts else None
    drew = chaos_schedule(sc, seed, faults_per_100, {h: [n for n in nodes if n.startswith("sensor/")]
                                                     for h, nodes in placed.items()} if placed else None,
                          switches=fault_free_switches(sc, bound) if period_s is not None else ())
    # (the scenario's own [[faults]] are applied too, with what was drawn: they are part of the experiment)
    faults = tuple(sorted(sc.faults + drew, key=lambda f: f.tick))
    say = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if as_json else print
    kinds = drawn(drew)
    mode = f", realtime at {1000 * period_s:g} ms" if period_s is not None else ""
    say(f"tasknet chaos: {sc.name}, seed {seed}, {len(faults)} faults over {sc.horizon} ticks (the last {SETTLE} "
        f"fault-free){f', {len(hosts.names)} hosts' if hosts else ''}{mode}; drew "
        + (", ".join(f"{n} {k}" for k, n in kinds.items()) or "nothing")
        + (f", and the scenario's own {len(sc.faults)}" if sc.faults else "") + ":")
    own = set(sc.faults)
    for f in faults:
        say(f"  tick {f.tick:5d}  {f.describe()}" + ("  (the scenario's)" if f in own else ""))
    if not drew:   # (nothing broken by chaos: its invariants would say nothing about surviving faults)
        why = "the schedule drew no fault; raise --faults-per-100-ticks or use a longer scenario"
        print(f"tasknet chaos: error: {why}", file=sys.stderr)
        if as_json:
            print(json.dumps({"scenario": sc.name, "seed": seed, "error": why}))
        return 2
    run_id = new_run_id(sc)
    out = out or Path("runs") / f"{run_id}-chaos{seed}"
    out.mkdir(parents=True, exist_ok=True)
    # (its kills, restarts and pauses stay live: SIGKILL and SIGSTOP at their ticks, the rejoin by wall time)
    opts = UpOptions(out=out, faults=faults, hosts=hosts, bound=bound, exact_outages=False, period_s=period_s)
    started = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr) if as_json else contextlib.nullcontext():
        cluster, outcome, dropped = run_cluster(sc, opts, out, run_id, stop)
        info = RunInfo(run_id=run_id, topology=opts.topology, run=0, seed=sc.seed, bound=bound or sc.bound_kind,
                       period_ms=None if period_s is None else 1000 * period_s,
                       faults=tuple(f.describe() + f" at tick {f.tick}" for f in faults),
                       hosts=len(hosts.names) if hosts else 0, figures=figures)
        end = RunEnd(outcome.code, outcome.message, time.perf_counter() - started, outcome.startup_s,
                     outcome.lost, outcome.restarted, cluster.exit_codes(), dropped)
        finish_run(sc, out, info, end)
    checks = invariants(sc, faults, out)
    held = sum(c.ok for c in checks)
    if as_json:
        print(json.dumps({"scenario": sc.name, "seed": seed, "hosts": len(hosts.names) if hosts else 0,
                          "period_ms": None if period_s is None else 1000 * period_s,
                          "faults": [{"tick": f.tick, "fault": f.describe(), "kind": fault_kind(f),
                                      "scenario": f in own} for f in faults],
                          "drawn": kinds, "invariants": [{"name": c.name, "ok": c.ok, "detail": c.detail}
                                                         for c in checks],
                          "held": held, "out": str(out)}, indent=2))
    else:
        print(f"tasknet chaos: invariants of seed {seed}:")
        for c in checks:
            print(f"  {'ok  ' if c.ok else 'FAIL'}  {c.name}: {c.detail}")
        print(f"tasknet chaos: {held}/{len(checks)} invariants held, {len(faults)} faults applied -> {out}")
    return 0 if held == len(checks) else 1


def invariants(sc: Scenario, faults: tuple[Fault, ...], out: Path) -> list[Check]:
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    if summary is None:
        return [Check("outcome", False, "no summary.json: the run left nothing to check")]
    gone = killed_for_good(faults)
    every = {f"sensor/{i}" for i in range(1, sc.n_sensors + 1)}
    expected = "failed" if gone >= every else "complete"
    checks = [Check("outcome", summary["outcome"] == expected,
                    f"{summary['outcome']} ({summary['reason']}); expected {expected}")]
    info = json.loads((out / "run.json").read_text())
    left = [name for name, pid in info["pids"].items() if pid_alive(pid)]
    checks.append(Check("processes", not left, "none left" if not left else f"still running: {', '.join(left)}"))
    if info.get("hosts"):
        checks.append(_namespaces(info))
    checks.append(_records(sc, out, summary, every - gone))
    checks.append(certificate_check(summary))
    if expected == "complete":
        checks.append(_recovery(sc, faults, out, summary))
    return checks


def _namespaces(info: dict) -> Check:
    """No network namespace of this run's launcher is left (deploy/hosts/netns.py names them tasknet-<pid>-<host>)."""
    from tasknet.deploy.hosts.netns import PREFIX, namespaces

    mine = f"{PREFIX}{info.get('launcher_pid')}-"
    left = [ns for ns in namespaces() if ns.startswith(mine)]
    return Check("namespaces", not left, "none left" if not left else f"still there: {', '.join(left)}")


def fault_free_switches(sc: Scenario, bound: str | None) -> tuple[int, ...]:
    """The switch ticks of the fault-free run (the engine, run 0, the run's bound): where realtime chaos freezes the
    plant or the center just before."""
    from tasknet.model.simulate import simulate

    res = simulate(sc, runs=1, bound=bound)
    return tuple(sw.t for sw in res.switches[0])


def certificate_check(summary: dict) -> Check:
    """The invariant `certificate`: no unsafe switch, no violation of the bound sound for the run's network, and
    with `--bound tight` none of the bound in use (tasknet's own promise: unsound otherwise, I34)."""
    cert = summary.get("certificate")
    if not cert:
        return Check("certificate", False, "the run has no certificate audit")
    real = cert.get("realised") or {}
    unsafe = cert.get("unsafe_switches", 0)
    if not real or real.get("ticks_checked") is None:
        return Check("certificate", False, f"{unsafe} unsafe switches; the sound bound was "
                                           f"{real.get('method', 'not computed')}")
    violations = real["chi_violations"] + real["phi_violations"]
    in_use = cert["chi_violations"] + cert["phi_violations"]
    promised = cert["bound"] == "tight"
    worst = "n/a" if real.get("worst_ratio") is None else f"{real['worst_ratio']:.3g}"
    return Check("certificate", unsafe == 0 and violations == 0 and not (promised and in_use),
                 f"{unsafe} unsafe switches; the sound bound ({real['method']}) violated on {violations} of "
                 f"{real['ticks_checked']} ticks (worst ||xhat_s - x|| / chi {worst}); the {cert['bound']} bound in "
                 f"use violated on {in_use} of {cert['ticks_checked']} ticks it certified"
                 f"{' (it must hold: it is the sound one)' if promised else ''}, "
                 f"{cert.get('uncertified_ticks', 0)} uncertified")


def _records(sc: Scenario, out: Path, summary: dict, live: set[str]) -> Check:
    ticks = summary["ticks"]
    rec = out / "records"
    rows = {name: read_records(rec / name.replace("/", "-")) for name in ["plant", "center", *sorted(live)]
            if (rec / name.replace("/", "-")).is_dir()}
    missing = [n for n in ["plant", "center", *sorted(live)] if n not in rows]
    short = [n for n in ("plant", "center") if n in rows and rows[n].num_rows < ticks]
    short += [n for n in sorted(live) if n in rows and max(rows[n].column("t").to_pylist(), default=-1) < ticks - 2]
    recording = _recording_rows(out / "recording.rrd")
    unrecorded = []
    if recording is not None:
        if "plant" in rows and recording.get("/world/x", 0) != rows["plant"].num_rows:
            unrecorded.append("plant")
        if "center" in rows and recording.get("/world/xhat_s", 0) != rows["center"].num_rows:
            unrecorded.append("center")
        for n in sorted(live):
            if n in rows and recording.get(f"/world/sensors/{n.split('/')[1]}", 0) < rows[n].num_rows // 2:
                unrecorded.append(n)
    bad = missing + short + unrecorded
    detail = (f"plant, center and {len(live)} live sensors have their rows to tick {ticks}"
              + ("" if recording is not None else " (no recording to compare)"))
    if bad:
        detail = (f"missing: {missing} " if missing else "") + (f"short: {short} " if short else "") + \
                 (f"not in the recording: {unrecorded}" if unrecorded else "")
    return Check("records", not bad, detail.strip())


def _recording_rows(rrd: Path) -> dict[str, int] | None:
    if not rrd.exists():
        return None
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def _recovery(sc: Scenario, faults: tuple[Fault, ...], out: Path, summary: dict) -> Check:
    import pyarrow.parquet as pq

    from tasknet.model.bounds import theorem_bounds
    from tasknet.model.simulate import simulate

    trace = pq.read_table(out / "trace.parquet")
    rejoined = [e["t"] for e in summary.get("events", []) if str(e.get("text", "")).startswith("rejoined")]
    last_fault = max((f.tick for f in faults), default=0)
    last = max([last_fault, *rejoined])
    start = max(last_fault + RECOVERY_TICKS, min(last + RECOVERY_TICKS, summary["ticks"] - RECOVERY_LAST_TICKS))
    since = f" (the last rejoin, at {last}, + {start - last})" if last > last_fault else ""
    ticks = summary["ticks"]
    if start >= ticks:
        return Check("recovery", False, f"the run ended at tick {ticks}, before tick {start}")
    x = np.array(trace.column("x").to_pylist(), dtype=float)
    xhat_s = np.array(trace.column("xhat_s").to_pylist(), dtype=float)
    read = np.array(trace.column("s").to_pylist(), dtype=int) - 1   # the sensor the center read at t
    reference, without = fault_free(sc, faults)
    ref = simulate(reference, runs=1, first_run=0, bounds=theorem_bounds(sc))   # (f(t) as the run's)
    err = np.linalg.norm(xhat_s[start:ticks] - x[start:ticks], axis=1).mean()
    # the same sensor's error in the fault-free run (the engine, same noise)
    steps = np.arange(start, ticks)
    base = np.linalg.norm(ref.xhat_first[steps, read[start:ticks]] - ref.x[start:ticks, 0], axis=1).mean()
    ratio = err / base if base > 0 else float("inf")
    network = f" of the network without {', '.join(without)}" if without else ""
    return Check("recovery", bool(ratio <= RECOVERY_FACTOR),
                 f"mean estimation error of s(t) from tick {start}{since}: {err:.3g} against {base:.3g} fault-free"
                 f"{network} ({ratio:.2f}x, at most {RECOVERY_FACTOR:g}x)")


def fault_free(sc: Scenario, faults: tuple[Fault, ...]) -> tuple[Scenario, list[str]]:
    """The fault-free run the recovery is measured against, and the sensors it goes without.

    Interpretation I21 (docs/interpretations.md): a sensor killed for good takes its measurements
    and its edges with it, and no run can recover them; the reference is then the network without it
    (its edges removed from tick 0, alpha kept, as the cluster's rounds keep it on the surviving edges)."""
    gone = sorted(killed_for_good(faults), key=lambda n: int(n.split("/")[1]))
    dead = {int(n.split("/")[1]) - 1 for n in gone}
    if not dead:
        return sc, []
    edges = np.array([e for e in sc.edges.tolist() if not dead & set(e)], dtype=sc.edges.dtype).reshape(-1, 2)
    return sc.with_overrides(edges=edges), gone
