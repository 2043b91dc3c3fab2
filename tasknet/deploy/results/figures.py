"""The paper's figures, drawn from a run's records (so `tasknet report DIR` can redraw them)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

from tasknet.model.faults import FAULT_KINDS
from tasknet.model.system import Scenario  # noqa: E402

STAGE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _col(trace: pa.Table, name: str) -> np.ndarray:
    return np.asarray(trace.column(name).to_numpy(zero_copy_only=False))


def _vec(trace: pa.Table, name: str) -> np.ndarray:
    return np.array(trace.column(name).to_pylist(), dtype=float)


def _switch_ticks(summary: dict) -> list[tuple[int, str]]:
    return [(s["t"], s["cause"]) for s in summary.get("switches", [])]


def _mark_switches(ax: plt.Axes, summary: dict) -> None:
    for k, (t, cause) in enumerate(_switch_ticks(summary)):
        ax.axvline(t, color="grey", ls="--" if cause == "timeout" else "-", lw=0.8,
                   label="switch (timeout)" if cause == "timeout" and k == 0 else None)


def state_plane(sc: Scenario, trace: pa.Table, ax: plt.Axes) -> None:
    """Fig. 1: balls, reference trajectories, the true state and xhat_s of the first run."""
    if sc.n == 1:
        return _state_line(sc, trace, ax)
    for k, (c, rad) in enumerate(zip(sc.ball_centers, sc.ball_radii)):
        ax.add_patch(plt.Circle(c[:2], rad, fill=False, color="k" if k == 0 else STAGE_COLORS[k % 6], lw=1.2))
        ax.annotate(f"ball {k}", c[:2], ha="center", va="center", fontsize=9)
    for k, ref in enumerate(sc.references):
        ax.plot(ref.r[:, 0], ref.r[:, 1], ls=":", color=STAGE_COLORS[(k + 1) % 6], lw=1.2,
                label="references" if k == 0 else None)
    x, xh = _vec(trace, "x"), _vec(trace, "xhat_s")
    ax.plot(x[:, 0], x[:, 1], color="k", lw=1.0, label="state x(t)")
    ax.plot(xh[:, 0], xh[:, 1], color="tab:red", lw=0.7, alpha=0.7, label="estimate xhat_s(t)")
    ax.plot(*x[0, :2], "ko", ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.legend(fontsize=8, loc="best")
    ax.set_title("State plane (Fig. 1)")


def _state_line(sc: Scenario, trace: pa.Table, ax: plt.Axes) -> None:
    """Fig. 1 for a 1-D plant: there is no plane, so x(t) and xhat_s(t) over t, each ball an interval."""
    t = trace.column("t").to_numpy()
    for k, (c, rad) in enumerate(zip(sc.ball_centers, sc.ball_radii)):
        ax.axhspan(c[0] - rad, c[0] + rad, color="0.85" if k == 0 else STAGE_COLORS[k % 6], alpha=0.3,
                   label=f"ball {k}")
    ax.plot(t, _vec(trace, "x")[:, 0], color="k", lw=1.0, label="state x(t)")
    ax.plot(t, _vec(trace, "xhat_s")[:, 0], color="tab:red", lw=0.7, alpha=0.7, label="estimate xhat_s(t)")
    ax.set_xlabel("t")
    ax.set_ylabel("x")
    ax.legend(fontsize=8, loc="best")
    ax.set_title("State over time (Fig. 1; n = 1)")


def sensor_graph(sc: Scenario, ax: plt.Axes) -> None:
    """Fig. 3: the sensor network; scheduled sensors s(t) are filled."""
    pos = sc.positions
    for i, j in sc.edges:
        ax.plot(pos[[i, j], 0], pos[[i, j], 1], color="0.6", lw=0.8, zorder=1)
    scheduled = set(int(s) for s in sc.schedule)
    colors = ["tab:red" if i in scheduled else "white" for i in range(sc.n_sensors)]
    ax.scatter(pos[:, 0], pos[:, 1], s=260, c=colors, edgecolors="k", zorder=2)
    for i, (px, py) in enumerate(pos):
        ax.annotate(str(i + 1), (px, py), ha="center", va="center", fontsize=7, zorder=3)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(f"Sensor network, N = {sc.n_sensors} (Fig. 3); red: s(t)")


def error_band(trace: pa.Table, summary: dict, ax: plt.Axes, prefix: str, title: str, ylabel: str) -> None:
    """Fig. 4: run-averaged error with its 5-95 percentile band over the Monte Carlo runs."""
    t = _col(trace, "t")
    ax.fill_between(t, _col(trace, f"{prefix}_p5"), _col(trace, f"{prefix}_p95"), alpha=0.3, label="5-95 %")
    ax.plot(t, _col(trace, f"{prefix}_mean"), lw=1.0, label=f"mean over {summary['runs']} runs")
    _mark_switches(ax, summary)
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)


def switching_bound(trace: pa.Table, summary: dict, ax: plt.Axes) -> None:
    """Fig. 5b: f(t), g(t) = phi(t) + ||r(t) - c_{eta+1}||, the target radius and the switch ticks."""
    t = _col(trace, "t")
    ax.plot(t, _col(trace, "f"), lw=1.0, label="f(t)")
    ax.plot(t, _col(trace, "g"), lw=1.0, ls="--", label="g(t)")
    ax.step(t, _col(trace, "target_radius"), where="post", color="k", lw=1.0, label="target radius R_eta+1")
    _mark_switches(ax, summary)
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_title(f"Event-triggered bound, {summary['bounds']['kind']} bound (Fig. 5b)")
    ax.legend(fontsize=8)


FAULT_COLORS = {name: kind.color for name, kind in FAULT_KINDS.items()}


def fault_events(summary: dict) -> list[dict]:
    """The faults the launcher applied (scripted or requested), from the run's events."""
    return [e for e in summary.get("events", []) if e.get("action")]


def fault_timeline(trace: pa.Table, summary: dict, ax: plt.Axes) -> None:
    """Estimation error of s(t) and of every faulted sensor over time, the fault events marked."""
    t = _col(trace, "t")
    x = _vec(trace, "x")
    ax.plot(t, np.linalg.norm(_vec(trace, "xhat_s") - x, axis=1), color="k", lw=1.0, label="||xhat_s - x||")
    xhat = np.array(trace.column("xhat").to_pylist(), dtype=float)    # (T, N, n)
    applied = fault_events(summary)
    faulted = sorted({int(e["target"].split("/")[1]) for e in applied if e["target"].startswith("sensor/")})
    for k, i in enumerate(faulted[:6]):
        ax.plot(t, np.linalg.norm(xhat[:, i - 1] - x, axis=1), lw=0.8, alpha=0.8, color=f"C{k}",
                label=f"||xhat_{i} - x|| (sensor {i})")
    seen = set()
    for e in applied:
        action = e["action"]
        ax.axvline(e["t"], color=FAULT_COLORS.get(action, "0.4"), lw=1.0, ls="-.",
                   label=action if action not in seen else None)
        ax.annotate(e["text"].split(" (")[0].replace("'s outgoing messages", ""), (e["t"], 1.0),
                    xycoords=("data", "axes fraction"), rotation=90, fontsize=6, va="top", ha="right")
        seen.add(action)
    _mark_switches(ax, summary)
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("estimation error")
    ax.set_title(f"Estimation error under faults ({summary.get('time_mode', 'lockstep')})")
    ax.legend(fontsize=7, loc="lower left")


def draw_all(sc: Scenario, trace: pa.Table, summary: dict, out: Path) -> list[Path]:
    """Write every figure of the run into out/ and return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    made = []
    jobs = {
        "fig1_state_plane.png": lambda ax: state_plane(sc, trace, ax),
        "fig3_sensor_graph.png": lambda ax: sensor_graph(sc, ax),
        "fig4a_tracking_error.png": lambda ax: error_band(trace, summary, ax, "track_err",
                                                          "Tracking error tau(t) (Fig. 4a)", "||x - r||"),
        "fig4b_estimation_error.png": lambda ax: error_band(trace, summary, ax, "est_err",
                                                            "Estimation error eta(t) of s(t) (Fig. 4b)",
                                                            "||xhat_s - x||"),
        "fig5b_switching.png": lambda ax: switching_bound(trace, summary, ax),
    }
    if summary.get("faults") or summary.get("lost"):
        jobs["faults.png"] = lambda ax: fault_timeline(trace, summary, ax)
    if "chi_sound" in trace.column_names:
        jobs["certificate.png"] = lambda ax: certificate_plot(trace, summary, ax)
    for name, draw in jobs.items():
        fig, ax = plt.subplots(figsize=(7, 5) if "fig1" in name or "fig3" in name else
                               (10, 5) if name == "faults.png" else (8, 4))
        draw(ax)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        made.append(out / name)
    return made


def certificate_plot(trace: pa.Table, summary: dict, ax: plt.Axes, title: str | None = None) -> None:
    """||xhat_s - x|| against the chi the center used and the chi sound for the run's network (model/certificate.py):
    where the error is above the bound in use, the certificate was false."""
    t = trace.column("t").to_numpy()
    err = np.linalg.norm(_vec(trace, "xhat_s") - _vec(trace, "x"), axis=1)
    chi, sound = _col(trace, "chi").astype(float), _col(trace, "chi_sound").astype(float)
    bound = (summary.get("certificate") or {}).get("bound", summary.get("bound", "?"))
    ax.semilogy(t, np.where(np.isfinite(chi), chi, np.nan), color="tab:blue", lw=1.2,
                label=f"chi in use ({bound})")
    ax.semilogy(t, sound, color="tab:green", lw=1.0, ls="--", label="chi sound for the run's network")
    ax.semilogy(t, err, color="k", lw=0.8, label="||xhat_s - x|| (the truth)")
    over = np.isfinite(chi) & (err > chi)
    if over.any():
        ax.fill_between(t, err, np.where(over, chi, err), where=over, color="tab:red", alpha=0.35,
                        label=f"certificate false ({int(over.sum())} ticks)")
    uncertified = ~np.isfinite(chi)
    if uncertified.any():
        ax.plot(t[uncertified], err[uncertified], "|", color="tab:orange", ms=6, label="uncertified (timeout only)")
    for e in summary.get("events", []):
        if e.get("action"):
            ax.axvline(e["t"], color="tab:red", lw=0.6, alpha=0.5)
    for w in (summary.get("certificate") or {}).get("switches", []):
        ax.axvline(w["t"], color="grey" if w["inside"] else "tab:red", lw=1.0 if w["inside"] else 2.0,
                   ls="-" if w["cause"] == "event" else "--")
    ax.set_xlabel("tick t")
    ax.set_ylabel("error and bound")
    ax.set_title(title or f"Certificate: ||xhat_s - x|| <= chi ({summary.get('outcome', '')})")
    ax.legend(fontsize=8, loc="upper right")


def certificate_comparison(runs: list[tuple[str, pa.Table, dict]], path: Path) -> Path:
    """The certificate of several runs one above the other (README: the nominal and the sound bound under a cut)."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 3.6 * len(runs)), sharex=True)
    for ax, (title, trace, summary) in zip(np.atleast_1d(axes), runs):
        certificate_plot(trace, summary, ax, title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bound_comparison(sc: Scenario, runs: dict, path: Path) -> Path:
    """Fig. 5b for both bounds (f(t), g(t), target radius, switch ticks), and chi_theorem / chi_tight.

    runs: {"theorem": SimResult, "tight": SimResult}, one run each (the same noise)."""
    fig, (ax, ax_ratio) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    colors = {"theorem": "tab:blue", "tight": "tab:red"}
    for kind, res in runs.items():
        t = np.arange(res.ticks)
        eta = res.eta[:, 0]
        target = np.clip(eta + 1, 1, sc.n_stages)
        g = res.phi[:, 0] + np.linalg.norm(res.r[:, 0] - sc.ball_centers[target], axis=-1)
        ax.plot(t, res.f[:, 0], color=colors[kind], lw=1.0, label=f"f(t), {kind}")
        ax.plot(t, g, color=colors[kind], lw=0.8, ls="--", label=f"g(t), {kind}")
        ax.step(t, sc.ball_radii[target], where="post", color="k" if kind == "theorem" else "0.5", lw=0.8,
                label="target radius" if kind == "theorem" else None)
        for k, sw in enumerate(res.switches[0]):
            for a in (ax, ax_ratio):
                a.axvline(sw.t, color=colors[kind], lw=0.8, ls=":" if sw.cause == "timeout" else "-",
                          label=(f"switches, {kind} ({', '.join(f'{w.t} {w.cause}' for w in res.switches[0])})"
                                 if k == 0 and a is ax else None))
    ax.set_yscale("log")
    ax.set_title(f"Event-triggered switching with both bounds ({sc.name}, run {runs['tight'].first_run})")
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    th, ti = runs["theorem"], runs["tight"]
    ticks = min(th.ticks, ti.ticks)
    ax_ratio.plot(np.arange(ticks), th.chi[:ticks, 0] / ti.chi[:ticks, 0], color="k", lw=1.0)
    ax_ratio.set_yscale("log")
    ax_ratio.set_ylabel("chi_theorem / chi_tight")
    ax_ratio.set_xlabel("t")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figure(sweep: dict, path: Path) -> Path:
    """Each number of a sweep (deploy/results/sweep.py) against its first varied parameter: median and 5-95 % band,
    one line per value of a second varied parameter; the points checked as clusters ringed."""
    names = list(sweep["vary"])
    x_name, by = names[0], (names[1] if len(names) > 1 else None)
    groups: dict = {}
    for p in sweep["points"]:
        groups.setdefault(p["params"][by] if by else None, []).append(p)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    panels = [("est_final", "final estimation error ||xhat_s - x||", True),
              ("est_peak", f"peak estimation error (from tick {sweep['peak_from']})", True)]
    for ax, (key, title, log) in zip(axes[0], panels):
        for value, pts in groups.items():
            xs = [p["params"][x_name] for p in pts]
            med = [p[key]["median"] for p in pts]
            line, = ax.plot(xs, med, "o-", label=f"{by}={value:g}" if by else "median")
            ax.fill_between(xs, [p[key]["p5"] for p in pts], [p[key]["p95"] for p in pts], alpha=0.2,
                            color=line.get_color())
            ringed = [(x, m) for x, m, p in zip(xs, med, pts) if p["cluster"] is not None]
            if ringed:
                ax.plot(*zip(*ringed), "o", mfc="none", mec="black", ms=11,
                        label="also run as a cluster" if value == next(iter(groups)) else None)
        ax.set_yscale("log" if log else "linear")
        ax.set_title(title)
        ax.set_xlabel(x_name)
        ax.legend(fontsize=8)
    ax = axes[1][0]
    for value, pts in groups.items():
        xs = [p["params"][x_name] for p in pts]
        for k in range(len(pts[0]["switches"])):
            med = [p["switches"][k]["t_median"] for p in pts]
            line, = ax.plot(xs, [np.nan if m is None else m for m in med], "o-",
                            label=f"to eta {k + 1}" + (f", {by}={value:g}" if by else ""))
            ax.fill_between(xs, [_nan(p["switches"][k]["t_p5"]) for p in pts],
                            [_nan(p["switches"][k]["t_p95"]) for p in pts], alpha=0.15, color=line.get_color())
    ax.set_title("switch ticks (median, 5-95 %)")
    ax.set_xlabel(x_name)
    ax.legend(fontsize=7)
    ax = axes[1][1]
    for value, pts in groups.items():
        xs = [p["params"][x_name] for p in pts]
        suffix = f", {by}={value:g}" if by else ""
        ax.plot(xs, [p["runs_unsafe"] / p["runs"] for p in pts], "o-", label="runs with an unsafe switch" + suffix)
        ax.plot(xs, [p["runs_bound_violated"] / p["runs"] for p in pts], "s--",
                label=f"runs whose {sweep['bound']} bound was false" + suffix)
        if all(p.get("sound") for p in pts):
            ax.plot(xs, [p["sound"]["runs_false"] / p["sound"]["runs"] for p in pts], "^:",
                    label=f"runs whose sound bound was false ({pts[0]['sound']['runs']} audited)" + suffix)
            ax.plot(xs, [1 - p["sound"]["certified"] / max(p["sound"]["event_switches"], 1) for p in pts], "v-.",
                    label="event switches the sound bound would not certify" + suffix)
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("the certificate: shares of runs (and of event switches)")
    ax.set_xlabel(x_name)
    ax.legend(fontsize=7)
    fig.suptitle(f"tasknet sweep {sweep['scenario']}: {sweep['runs']} runs a point, faults from tick {sweep['at']}, "
                 f"{sweep['bound']} bound")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _nan(value: float | None) -> float:
    return np.nan if value is None else value
