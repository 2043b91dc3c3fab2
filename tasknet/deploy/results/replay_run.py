"""`tasknet replay RUN`: a cluster run again in the engine, from what it recorded, and the largest difference.

A cluster run's records say, tick by tick, what each sensor summed and used (model/realised.py, I24: the
neighbours of each round, whether y_i(t) was used, the tick it stepped on, how a rejoin seeded it), where the
center's estimate came from, and which u the plant applied.  model/replay.py runs Algorithm 2, law (5) and
system (1) under exactly that structure with the run's own noise (model/noise.draw_run, as the plant drew it),
so the run's x, every sensor's estimate, the center's estimate and u must come out again to rounding: lock-step
and realtime alike, whatever the faults, because a fault whose tick depended on the wall clock (a pause by
seconds, a freeze, a deadline) is in the recorded structure, not in the replay's timing.  The center's
decisions (eta, t_eta per tick) are taken from its records, not decided again.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tasknet.bus.record_rows import RowLimits
from tasknet.bus.records import read_records
from tasknet.deploy.results.certify import realised_from_records
from tasknet.deploy.results.merge import merge_cluster
from tasknet.model.noise import draw_run
from tasknet.model.replay import Replayed, replay
from tasknet.model.system import Scenario

TOLERANCE = 1e-9
QUANTITIES = ("x", "xhat", "xhat_s", "u")   # the plant's state, every sensor's estimate, the center's, u(t) sent


@dataclass
class ReplayReport:
    ticks: int
    assumed: int                      # sensor steps whose record was lost, taken as reported or as before
    worst: dict[str, float] = field(default_factory=dict)        # quantity -> largest |cluster - engine|
    worst_at: dict[str, tuple[int, str]] = field(default_factory=dict)   # quantity -> (tick, where)
    compared: dict[str, int] = field(default_factory=dict)        # quantity -> values compared
    gaps: list[str] = field(default_factory=list)                 # what could not be compared, and why

    @property
    def largest(self) -> float:
        return max(self.worst.values(), default=0.0)

    def held(self, tolerance: float = TOLERANCE) -> bool:
        """Equal to the tolerance on everything the run should have recorded (a gap is no equality)."""
        return self.largest <= tolerance and not self.gaps

    def as_dict(self, tolerance: float = TOLERANCE) -> dict:
        return {"ticks": self.ticks, "steps_assumed": self.assumed, "tolerance": tolerance,
                "held": self.held(tolerance), "largest": self.largest, "worst": self.worst,
                "worst_at": {q: {"t": t, "where": w} for q, (t, w) in self.worst_at.items()},
                "compared": self.compared, "not_compared": self.gaps}


def held_from(u_sent: np.ndarray, u_applied: np.ndarray, held: list[bool]) -> list[int]:
    """For each tick k the tick of the u the plant applied: k, or (held) the newest earlier u(k') equal to it."""
    out = []
    for k in range(len(u_applied)):
        if not held[k] or np.array_equal(u_sent[k], u_applied[k]):
            out.append(k)
            continue
        back = next((j for j in range(k - 1, -1, -1) if np.array_equal(u_sent[j], u_applied[k])), None)
        if back is None:
            raise ValueError(f"the plant's u at tick {k} is none the center sent")
        out.append(back)
    return out


def replay_run(sc: Scenario, run_dir: Path, first_run: int, seed: int) -> tuple[ReplayReport, Replayed | None]:
    """The cluster run in `run_dir` (its records) replayed in the engine, and how far apart the two are."""
    records = run_dir / "records"
    limits = RowLimits.of(sc)
    gaps = _gaps(sc, records, limits)
    res, _ = merge_cluster(sc, records, first_run, seed)
    if gaps and any(g.startswith("the center") for g in gaps):   # (its ticks are the replay's: none to compare)
        return ReplayReport(ticks=res.ticks, assumed=0, gaps=gaps), None
    realised, assumed = realised_from_records(sc, records, res)
    plant = read_records(records / "plant", limits).to_pylist()
    by_t = {int(r["t"]): r for r in plant}
    T = res.ticks
    u_sent = res.u[:, 0]
    u_applied = np.array([by_t[k]["u"] if k in by_t else u_sent[k] for k in range(T)], dtype=float)
    held = [bool(by_t[k].get("held")) if k in by_t else False for k in range(T)]
    rep = replay(sc, realised, draw_run(sc, first_run, seed), held_from(u_sent, u_applied, held))
    report = ReplayReport(ticks=T, assumed=assumed, gaps=gaps)
    _compare(report, "x", res.x[:, 0], rep.x, "the plant")
    _compare(report, "xhat_s", res.xhat_s[:, 0], rep.xhat_c, "the center")
    _compare(report, "u", u_sent, rep.u, "the center")
    _compare(report, "xhat", res.xhat_first, rep.xhat, "sensor")
    return report, rep


def _gaps(sc: Scenario, records: Path, limits: RowLimits) -> list[str]:
    """What the run should have recorded and did not: a tick of the center's or the plant's with no row (every one
    of 0 .. the center's last has one), said as ranges."""
    from tasknet.bus.records import read_rows

    center = {int(r["t"]) for r in read_rows(records / "center", limits)}
    plant = {int(r["t"]) for r in read_rows(records / "plant", limits)}
    last = max(center, default=-1)
    out = []
    for who, have in (("the center", center), ("the plant", plant)):
        missing = [t for t in range(last + 1) if t not in have]
        if missing:
            out.append(f"{who}'s rows of ticks {_ranges(missing)} are missing")
    return out


def _ranges(ticks: list[int]) -> str:
    spans, start = [], ticks[0]
    for a, b in zip(ticks, ticks[1:] + [None]):
        if b != a + 1:
            spans.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(spans[:6]) + (" ..." if len(spans) > 6 else "")


def _compare(report: ReplayReport, name: str, cluster: np.ndarray, engine: np.ndarray, where: str) -> None:
    """Largest difference where the cluster recorded a value (a dead sensor's ticks are NaN: not compared)."""
    diff = np.abs(cluster - engine)
    known = ~np.isnan(cluster)
    report.compared[name] = int(known.sum())
    diff = np.where(known, diff, 0.0)
    flat = int(np.argmax(diff)) if diff.size else 0
    report.worst[name] = float(diff.flat[flat]) if diff.size else 0.0
    at = np.unravel_index(flat, diff.shape) if diff.size else (0,)
    report.worst_at[name] = (int(at[0]), f"sensor/{int(at[1]) + 1}" if where == "sensor" else where)


def format_report(report: ReplayReport, tolerance: float = TOLERANCE) -> str:
    lines = [f"replayed {report.ticks} ticks in the engine from the run's records"
             + (f" ({report.assumed} sensor steps whose record was lost taken as reported)" if report.assumed else "")]
    lines += [f"  not compared: {gap}" for gap in report.gaps]
    if not report.worst:   # (nothing could be replayed)
        lines.append("replay: NOT COMPARED: the records do not cover the run")
        return "\n".join(lines)
    labels = {"x": "x (the plant)", "xhat": "xhat_i (every sensor)", "xhat_s": "xhat_s (the center)",
              "u": "u (the center)"}
    for q in QUANTITIES:
        t, where = report.worst_at[q]
        lines.append(f"  {labels[q]:<24} largest difference {report.worst[q]:.3g}"
                     + (f" (t={t}, {where})" if report.worst[q] > 0 else ""))
    verdict = "equal" if report.held(tolerance) else "DIFFERENT" if not report.gaps else \
        "NOT COMPARED in full" if report.largest <= tolerance else "DIFFERENT"
    lines.append(f"replay: {verdict} to {tolerance:g} (largest {report.largest:.3g}"
                 + (f"; {len(report.gaps)} gap(s) above" if report.gaps else "") + ")")
    return "\n".join(lines)
