"""`tasknet compare BASELINE RUN`: a fault run against its fault-free baseline (issue 13).

Side by side: the switch ticks and causes; the estimation error of s(t) and the tracking error of both
runs over time with the run's faults marked (a figure); and a table of the worst ratio run / baseline,
where it happened, and the sensors whose own estimates suffered most.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tasknet.deploy.results.files import FileError, read_toml
from tasknet.deploy.results.records import missing_run_file
from tasknet.deploy.results.run_folder import RunFolderError, read_run
from tasknet.model.certificate import describe as describe_certificate

FLOOR = 1e-9   # ratios only where the baseline's error is at least this (the errors fall over decades)


class CompareError(ValueError):
    """Two runs that cannot be compared: one line."""


@dataclass
class Side:
    path: Path
    summary: dict
    t: np.ndarray
    est: np.ndarray          # ||xhat_s(t) - x(t)||, first run
    track: np.ndarray        # ||x(t) - r(t)||
    sensors: np.ndarray      # (ticks, N): ||xhat_i(t) - x(t)||


@dataclass
class Worst:
    ratio: float
    t: int
    base: float
    run: float


def _check_dir(path: Path) -> None:
    if not path.is_dir():
        raise CompareError(f"{path}: no such run folder")
    missing = missing_run_file(path)
    if missing:
        raise CompareError(f"{path}: not a run directory (no {missing})")


def _side(path: Path) -> Side:
    try:
        summary, trace = read_run(path)
    except RunFolderError as exc:
        raise CompareError(str(exc)) from None
    cols = {c: np.array(trace.column(c).to_pylist(), dtype=float) for c in ("t", "x", "xhat_s", "r", "xhat")}
    x = cols["x"]
    return Side(path, summary, cols["t"].astype(int), np.linalg.norm(cols["xhat_s"] - x, axis=-1),
                np.linalg.norm(x - cols["r"], axis=-1), np.linalg.norm(cols["xhat"] - x[:, None, :], axis=-1))


def _system(path: Path) -> dict:
    """The scenario without its scripted faults (a fault run may add them to the same system)."""
    try:
        data = read_toml(path / "scenario.toml", "scenario")
    except FileError as exc:
        raise CompareError(str(exc)) from None
    data.pop("faults", None)
    return data


def check_comparable(base: Path, run: Path) -> None:
    """Raises CompareError for runs of two different scenarios (scripted faults aside)."""
    a, b = _system(base), _system(run)
    if a != b:
        na, nb = a.get("name"), b.get("name")
        differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        what = f"{na!r} and {nb!r}" if na != nb else f"both {na!r}, but their {', '.join(differ)} differ"
        raise CompareError(f"{base} and {run} are runs of different scenarios ({what}): compare a run with "
                           "the fault-free run of the same scenario")


def worst(base: np.ndarray, run: np.ndarray, t: np.ndarray) -> Worst | None:
    """The largest run / base over the ticks both have (a tick where either has no value is left out)."""
    n = min(len(base), len(run))
    ok = (base[:n] >= FLOOR) & np.isfinite(run[:n])
    if not ok.any():
        return None
    ratio = np.where(ok, run[:n] / np.where(ok, base[:n], 1.0), -np.inf)
    k = int(np.argmax(ratio))
    return Worst(float(ratio[k]), int(t[k]), float(base[k]), float(run[k]))


@dataclass
class Comparison:
    base: Side
    run: Side
    notes: list[str]

    @property
    def faults(self) -> list[dict]:
        return [e for e in self.run.summary.get("events", []) if e.get("action")]

    def sensor_ratios(self) -> list[tuple[int, Worst]]:
        """Each sensor's worst ratio of its own estimation error, the worst first."""
        out = []
        for i in range(min(self.base.sensors.shape[1], self.run.sensors.shape[1])):
            w = worst(self.base.sensors[:, i], self.run.sensors[:, i], self.base.t)
            if w is not None:
                out.append((i + 1, w))
        return sorted(out, key=lambda iw: -iw[1].ratio)


def compare(base: Path, run: Path) -> Comparison:
    _check_dir(base)
    _check_dir(run)
    if base.resolve() == run.resolve():
        raise CompareError(f"{base} and {run} are the same run: compare a fault run with its fault-free baseline")
    check_comparable(base, run)
    notes: list[str] = []
    b, r = _side(base), _side(run)
    for key in ("first_run", "seed"):
        if b.summary.get(key) != r.summary.get(key):
            notes.append(f"note: different noise ({key} {b.summary.get(key)} against {r.summary.get(key)}): "
                         "differences are not the faults' alone")
    return Comparison(b, r, notes)


def _switches(summary: dict) -> dict[int, str]:
    return {w["to_eta"]: f"t={w['t']} {w['cause']}" for w in summary.get("switches", [])}


def format_comparison(c: Comparison, figure: Path | None) -> str:
    lines = [f"tasknet compare: {c.run.path} against the baseline {c.base.path} "
             f"({c.base.summary.get('scenario')}, {len(c.base.t)} / {len(c.run.t)} ticks)", *c.notes]
    sb, sr = _switches(c.base.summary), _switches(c.run.summary)
    lines.append(f"  {'switch':10s} {'baseline':>18s} {'run':>18s}")
    for eta in sorted(set(sb) | set(sr)):
        mark = "" if sb.get(eta) == sr.get(eta) else "   <- differs"
        lines.append(f"  to eta {eta:<3d} {sb.get(eta, '-'):>18s} {sr.get(eta, '-'):>18s}{mark}")
    faults = "; ".join(f"t={e['t']} {e['action']} {e.get('target', '')}".rstrip() for e in c.faults)
    lines.append(f"  faults in the run: {faults or 'none'}")
    for label, side in (("baseline", c.base), ("run", c.run)):
        cert = side.summary.get("certificate")
        lines.append(f"  certificate of the {label}: " + (describe_certificate(cert) if cert else "not audited "
                                                          "(a run recorded before the certificate audit)"))
        lines.append(f"    outcome: {side.summary.get('outcome', '-')}")
    lines.append(f"  {'error':22s} {'final baseline':>14s} {'final run':>10s} {'worst ratio':>12s} {'at tick':>8s}")
    for label, b, r in (("estimation of s(t)", c.base.est, c.run.est), ("tracking", c.base.track, c.run.track)):
        w = worst(b, r, c.base.t)
        ratio = f"{w.ratio:.3g}x" if w else "-"
        lines.append(f"  {label:22s} {b[-1]:14.4g} {r[-1]:10.4g} {ratio:>12s} {w.t if w else '-':>8}")
    ranked = c.sensor_ratios()[:5]
    if ranked:
        lines.append("  sensors hit hardest (own estimation error, worst ratio): " +
                     ", ".join(f"sensor/{i} {w.ratio:.3g}x at t={w.t}" for i, w in ranked))
    blind = np.isnan(c.run.sensors).sum(axis=0)
    if blind.any():   # ticks a sensor recorded no estimate (dead, partitioned, resynchronising)
        lines.append("  sensors without an estimate: " + ", ".join(
            f"sensor/{i + 1} {int(k)} ticks" for i, k in sorted(enumerate(blind), key=lambda ik: -ik[1]) if k)[:400])
    if figure is not None:
        lines.append(f"  figure: {figure}")
    return "\n".join(lines)


def draw_comparison(c: Comparison, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tasknet.deploy.results.figures import FAULT_COLORS

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, gridspec_kw={"height_ratios": [3, 3, 2]})
    for ax, label, b, r in ((axes[0], "estimation error of s(t)", c.base.est, c.run.est),
                            (axes[1], "tracking error ||x - r||", c.base.track, c.run.track)):
        ax.semilogy(c.base.t, np.maximum(b, 1e-300), color="0.45", lw=1.2, label="baseline")
        ax.semilogy(c.run.t, np.maximum(r, 1e-300), color="tab:red", lw=1.0, label="run")
        for w in c.run.summary.get("switches", []):
            ax.axvline(w["t"], color="tab:red", lw=0.6, ls=":")
        for w in c.base.summary.get("switches", []):
            ax.axvline(w["t"], color="0.45", lw=0.6, ls=":")
        seen: set[str] = set()
        for e in c.faults:
            ax.axvline(e["t"], color=FAULT_COLORS.get(e["action"], "0.4"), lw=1.0, ls="-.",
                       label=e["action"] if e["action"] not in seen else None)
            seen.add(e["action"])
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    n = min(len(c.base.est), len(c.run.est))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(c.base.est[:n] >= FLOOR, c.run.est[:n] / c.base.est[:n], np.nan)
    axes[2].semilogy(c.base.t[:n], ratio, color="tab:red", lw=0.8)
    axes[2].axhline(1.0, color="0.45", lw=0.8)
    for e in c.faults:
        axes[2].axvline(e["t"], color=FAULT_COLORS.get(e["action"], "0.4"), lw=1.0, ls="-.")
    axes[2].set_ylabel("estimation error\nrun / baseline")
    axes[2].grid(True, which="both", alpha=0.3)
    axes[2].set_xlabel("tick t (dotted: switches)")
    axes[0].set_title(f"{c.run.path.name} against {c.base.path.name}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
