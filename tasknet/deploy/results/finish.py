"""The end of a cluster run: merge the per-process records into summary.json, trace.parquet and figures.

`tasknet up` calls it when its cluster has stopped; `tasknet report RUN` calls
it for a run whose launcher died (the nodes ended with it, deploy/launch/lifeline.py,
and kept their records), so nothing recorded is lost either way.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from tasknet.deploy.launch.audit import denials, describe
from tasknet.deploy.launch.keepup import keep_up
from tasknet.deploy.results.certify import certify
from tasknet.deploy.results.merge import counters, merge_cluster, read_events, steady_ticks_per_s
from tasknet.deploy.results.records import read_run, write_run
from tasknet.model.certificate import describe as describe_certificate
from tasknet.model.system import Scenario

EXIT_FAILED = 1
EXIT_OVERLOADED = 4     # realtime: the run went to its end but did not keep up with its period (launch/keepup.py)
EXIT_UNSAFE = 5         # Algorithm 1 switched by event while x(t) was outside the target ball (model/certificate.py)
EXIT_UNSOUND = 6        # --bound tight: chi or phi in use was below the truth at some tick (tasknet's own promise)
EXIT_INTERRUPTED = 130
SECURITY_OFF = "OFF (--insecure: plain TCP, anyone who reaches the endpoint may speak as any role)"


@dataclass
class RunEnd:
    """What is known of how a run ended: from the launcher that ran it, or from the run directory."""
    code: int
    reason: str
    wall_s: float
    startup_s: float | None = None
    lost: tuple[str, ...] = ()
    restarted: tuple[str, ...] = ()
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    recorder_dropped: int = 0


@dataclass
class RunInfo:
    """How the run was started (run.json holds it for `tasknet report`)."""
    run_id: str
    topology: str
    run: int
    seed: int
    bound: str
    period_ms: float | None = None
    faults: tuple[str, ...] = ()
    secure: bool = True      # TLS, logins and access control (False: tasknet up --insecure)
    audit: bool = False      # every access-control decision logged: the summary counts the denials
    tls: bool = False        # the links are mutual TLS (peer and graph always; router with --tls)
    hosts: int = 0           # emulated hosts (--hosts): their routers link by mutual TLS
    figures: bool = True     # False: --no-figures (records and summary only)

    @property
    def security(self) -> str:
        if not self.secure:
            return SECURITY_OFF
        who = "certificates" if self.topology != "router" else "logins and certificates" if self.tls else "logins"
        between = ", mutual TLS between hosts" if self.hosts > 1 and not self.tls else ""
        return f"{who}, access control{', mutual TLS' if self.tls else ', plain TCP on loopback'}{between}"

    @classmethod
    def from_run_file(cls, path: Path, sc: Scenario) -> RunInfo:
        from tasknet.deploy.results.run_folder import read_run_file

        info = read_run_file(path)
        return cls(run_id=info["run_id"], topology=info.get("topology", "router"), run=int(info.get("run", 0)),
                   seed=int(info.get("seed", sc.seed) if info.get("seed") is not None else sc.seed),
                   bound=info.get("bound") or sc.bound_kind, period_ms=info.get("period_ms"),
                   faults=tuple(info.get("faults", ())), secure=bool(info.get("credentials")),
                   audit=bool(info.get("audit")), tls=str(info.get("endpoint", "")).startswith("tls/"),
                   hosts=len((info.get("hosts") or {}).get("names", [])))


def outcome_kind(code: int) -> str:
    """complete (0), failed (1), overloaded (4), unsafe (5), unsound (6), interrupted (130): the one word for a
    run's end."""
    return {0: "complete", EXIT_OVERLOADED: "overloaded", EXIT_UNSAFE: "unsafe", EXIT_UNSOUND: "unsound",
            EXIT_INTERRUPTED: "interrupted"}.get(code, "failed")


def outcome_code(kind: str) -> int:
    """The exit code of an outcome word (failed for anything else)."""
    return {"complete": 0, "overloaded": EXIT_OVERLOADED, "unsafe": EXIT_UNSAFE, "unsound": EXIT_UNSOUND,
            "interrupted": EXIT_INTERRUPTED}.get(kind, EXIT_FAILED)


def certificate_outcome(code: int, reason: str, certificate: dict) -> tuple[int, str]:
    """A run that went to its end (complete or overloaded) but switched by event outside its target ball is unsafe;
    one whose bound in use was tight (sound by tasknet's promise) and below the truth at some tick is unsound, a
    defect of tasknet itself; other bounds' violations without an unsafe switch are reported and do not change the
    outcome (the theorem's and the nominal bound are not sound under faults, docs/bounds.md)."""
    if code not in (0, EXIT_OVERLOADED):
        return code, reason
    if certificate.get("unsafe_switches"):
        bad = [s for s in certificate["switches"] if s["cause"] == "event" and not s["inside"]]
        where = f" (first at t={bad[0]['t']}: x {bad[0]['distance']:.4g} from ball {bad[0]['to_eta']}'s centre, " \
                f"radius {bad[0]['radius']:.4g})" if bad else ""
        return EXIT_UNSAFE, f"{certificate['unsafe_switches']} switch(es) by event with x outside the target ball" \
                            f"{where}, on a certificate that was false"
    violations = (certificate.get("chi_violations") or 0) + (certificate.get("phi_violations") or 0)
    if certificate.get("bound") == "tight" and violations:
        first = certificate.get("first_violation") or {}
        at = f" (first at t={first['t']}: {first['bound']} x{first['ratio']:.3g})" if first.get("t") is not None \
            else ""
        return EXIT_UNSOUND, f"the tight bound was below the truth on {certificate.get('chi_violations') or 0} " \
                             f"(chi) and {certificate.get('phi_violations') or 0} (phi) tick(s){at}: a defect of " \
                             "tasknet's own certificate"
    return code, reason


def finish_run(sc: Scenario, out: Path, info: RunInfo, end: RunEnd) -> int:
    """Merge, write and print the run's summary; returns the exit status (the outcome's)."""
    records = out / "records"
    try:
        res, merged = merge_cluster(sc, records, info.run, info.seed)
    except (FileNotFoundError, ValueError) as exc:
        print(f"tasknet: error: {end.reason}; no records to merge ({exc})", file=sys.stderr)
        return end.code or EXIT_FAILED
    res.wall_s = end.wall_s
    res.bound = info.bound
    messages = counters(records)
    code, reason = end.code, end.reason
    period = info.period_ms
    keep = keep_up(messages, period, len(end.lost)) if period is not None else None
    events = read_events(records)
    faulted = any(e.get("action") for e in events)   # lateness a fault caused is the experiment, not overload
    if keep is not None and code == 0 and not keep.kept_up and not faulted:
        code, reason = EXIT_OVERLOADED, keep.line()
    certificate, certificate_columns = certify(res, records)
    code, reason = certificate_outcome(code, reason, certificate)
    kind = outcome_kind(code)
    not_applied = [e["text"].removeprefix("scripted ") for e in events
                   if str(e.get("text", "")).startswith("scripted ") and " not applied: " in str(e.get("text"))]
    if not_applied and code == 0:   # (what the run was asked to do and did not: the outcome says so)
        reason = f"{reason}, but {len(not_applied)} scripted fault(s) were not applied ({not_applied[0]})"
    extra = {"run_id": info.run_id, "certificate": certificate, "topology": info.topology, "outcome": kind,
             "reason": reason,
             "security": info.security,
             "denied": denials(out / "logs") if info.audit else None,
             "complete": code == 0, "keep_up": keep.as_dict() if keep else None,
             "startup_s": end.startup_s, "lost": list(end.lost),
             "restarted": list(end.restarted), "bound": info.bound,
             "time_mode": "realtime" if period is not None else "lockstep",
             "period_ms": period, "faults": list(info.faults), "faults_not_applied": not_applied,
             "ticks_per_s": steady_ticks_per_s(merged["walls"]), "processes": 2 + sc.n_sensors,
             "messages": {**messages, "recorder": {"dropped_invalid": end.recorder_dropped}},
             "exit_codes": end.exit_codes, "events": events,
             "recording": str(out / "recording.rrd") if (out / "recording.rrd").exists() else None}
    summary = write_run(res, out, "cluster", extra, {**merged["columns"], **certificate_columns})
    drawn = code != EXIT_FAILED and info.figures
    if drawn:   # (matplotlib is imported here only: a launcher's start does not wait for it)
        from tasknet.deploy.results.figures import draw_all

        _, trace = read_run(out)
        draw_all(sc, trace, summary, out / "figures")
    _print_summary(sc, out, summary, res.ticks, end, keep, messages)
    if not drawn:   # (matplotlib took 2-3 s of a failed run's exit, which must come within seconds)
        why = "not asked for (--no-figures)" if code != EXIT_FAILED else "not drawn for a failed run"
        print(f"  figures: {why}; `tasknet report {out}` draws them from its records")
    print(f"  security: {info.security}" + (f"; {describe(summary['denied'])}" if info.audit else ""))
    if code != 0:
        print(f"tasknet: error: {reason}", file=sys.stderr)
    return code


def _print_summary(sc: Scenario, out: Path, summary: dict, ticks: int, end: RunEnd, keep, messages: dict) -> None:
    causes = ", ".join(f"t={s['t']} -> eta {s['to_eta']} by {s['cause']}" for s in summary["switches"])
    tps = summary.get("ticks_per_s")
    print(f"{sc.name}: {ticks} ticks in {end.wall_s:.1f} s ({tps or float('nan'):.0f} ticks/s steady, "
          f"tick 0 after {end.startup_s or float('nan'):.2f} s) -> {out}")
    if summary["complete"] and summary.get("faults_not_applied"):
        print(f"  outcome: {summary['reason']}")   # ("complete, but 1 scripted fault(s) were not applied ...")
    else:
        print(f"  outcome: {summary['outcome']}" + ("" if summary["complete"] else f": {summary['reason']}"))
    if keep is not None:
        print(f"  realtime: {keep.line()}")
    open_loop = (messages.get("center") or {}).get("open_loop", 0)
    if open_loop:
        reseeded = (messages.get("center") or {}).get("reseeded", 0)
        print(f"  open loop: {open_loop} of {ticks} ticks predicted without any estimate in time"
              + (f" ({reseeded} from one that came late)" if reseeded else ""))
    print(f"  switches: {causes or 'none'}")
    print(f"  certificate: {describe_certificate(summary['certificate'])}")
    err = summary["errors"]
    print(f"  final errors: estimation {err['estimation_final']:.4g}, tracking {err['tracking_final']:.4g}")

    def total(counter: str) -> int:
        return sum((c or {}).get(counter, 0) for c in summary["messages"].values())

    lost = total("impaired_lost")
    recovered = total("recovered")
    print(f"  messages: {total('dropped_invalid')} dropped as invalid, {total('late')} late"
          + (f", {lost} lost by loss faults" if lost else "")
          + (f", {recovered} asked again after a pause or reconnect" if recovered else ""))
    if end.lost:
        print(f"  lost during the run: {', '.join(end.lost)} (left out by their neighbours)")
    if end.restarted:
        print(f"  restarted: {', '.join(end.restarted)}")
    if summary.get("events"):
        print(f"  events: {len(summary['events'])} in summary.json, "
              f"{sum(1 for e in summary['events'] if e.get('action'))} of them faults applied")


def orphaned(out: Path) -> str | None:
    """Why the run in `out` cannot be reported yet (its launcher still runs), or None."""
    from tasknet.deploy.cli.remote import launcher_alive
    from tasknet.deploy.results.run_folder import read_run_file

    info = read_run_file(out / "run.json")
    return f"its launcher (pid {info['launcher_pid']}) is still running" if launcher_alive(info) else None
