"""The audit of a run's certificate: the emulator holds the truth, so it can check what Algorithm 1 assumed.

Algorithm 1 switches by event when f(t) = min{chi(t) + ||xhat_s(t) - c||, phi(t) + ||r(t) - c||} <= R of the
target ball (I1): a claim that x(t) is inside it, resting on ||x(t) - xhat_s(t)|| <= chi(t) and
||x(t) - r(t)|| <= phi(t).  `audit` checks both bounds at every tick against the true x(t) and, at every
switch, whether x(t) was inside the target ball and by what margin.  An event switch with x outside is
*unsafe*: the controller moved on on a false certificate.  A tick whose certificate the center could not
establish (chi = inf: its knowledge of the realised network was incomplete, I25) is not checked; only a
timeout can switch there.
"""

from __future__ import annotations

import numpy as np

from tasknet.model.simulate import SimResult
from tasknet.model.switching import CAUSES

TOLERANCE = 1e-9   # relative: a bound met to rounding is met


def exceeds(value: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """value > bound beyond rounding, where the bound is finite (NaN where either is missing)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(bound) & np.isfinite(value) & (value > bound * (1 + TOLERANCE) + 1e-12)


def ratio(value: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """value / bound where the bound is finite and positive; 0 where both are 0; NaN elsewhere."""
    out = np.full(np.shape(value), np.nan)
    ok = np.isfinite(bound) & np.isfinite(value)
    pos = ok & (bound > 0)
    out[pos] = value[pos] / bound[pos]
    out[ok & (bound == 0)] = np.where(value[ok & (bound == 0)] > 0, np.inf, 0.0)
    return out


def switch_check(sc, t: int, to_eta: int, cause: str, x: np.ndarray) -> dict:
    """Whether x(t) was inside the target ball O(c_{to_eta}, R_{to_eta}) at a switch, and the margin R - ||x - c||."""
    distance = float(np.linalg.norm(x - sc.ball_centers[to_eta]))
    radius = float(sc.ball_radii[to_eta])
    return {"t": int(t), "to_eta": int(to_eta), "cause": cause, "inside": bool(distance <= radius),
            "margin": radius - distance, "distance": distance, "radius": radius}


def bound_report(est: np.ndarray, track: np.ndarray, chi: np.ndarray, phi: np.ndarray) -> dict:
    """Violations of chi and phi over (ticks, runs) arrays, the first one and the worst ratios."""
    over_chi, over_phi = exceeds(est, chi), exceeds(track, phi)
    r_chi, r_phi = ratio(est, chi), ratio(track, phi)
    checked = np.isfinite(chi) & np.isfinite(est)
    first = None
    hits = np.argwhere(over_chi | over_phi)
    if len(hits):
        t, run = (int(v) for v in hits[np.lexsort((hits[:, 1], hits[:, 0]))][0])
        which = "chi" if over_chi[t, run] else "phi"
        first = {"t": t, "run": run, "bound": which,
                 "ratio": float(r_chi[t, run] if which == "chi" else r_phi[t, run])}
    return {"ticks_checked": int(checked.sum()),
            "uncertified_ticks": int((np.isinf(chi) & np.isfinite(est)).sum()),
            "chi_violations": int(over_chi.sum()), "phi_violations": int(over_phi.sum()),
            "first_violation": first,
            "worst_ratio": _max(r_chi), "worst_phi_ratio": _max(r_phi)}


def _max(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)] if np.size(values) else values
    if np.size(values) and np.isinf(values).any():
        return float("inf")
    return float(np.max(finite)) if np.size(finite) else None


def audit(res: SimResult, sound: np.ndarray | None = None, sound_method: str | None = None) -> dict:
    """summary.json's `certificate` for a run (or a Monte Carlo batch): the bound in use checked at every tick,
    every switch checked against its target ball; sound: (chi, phi) of the bound sound for the first run's
    network (model/realised.py), checked the same way."""
    sc = res.scenario
    est, track = res.estimation_error, res.tracking_error
    out = {"bound": res.bound, **bound_report(est, track, res.chi, res.phi)}
    checks = []
    unsafe = 0
    for run, switches in enumerate(res.switches):
        for sw in switches:
            x = res.x[sw.t, run]
            if not np.all(np.isfinite(x)):
                continue
            check = switch_check(sc, sw.t, sw.to_eta, sw.cause, x)
            if sw.cause == CAUSES[1] and not check["inside"]:
                unsafe += 1
            if run == 0:
                checks.append(check)
    out["unsafe_switches"] = unsafe
    out["switches"] = checks
    if sound is not None:
        report = bound_report(est[:, :1], track[:, :1], sound[:, :1], sound[:, 1:2])
        with np.errstate(invalid="ignore", divide="ignore"):
            looser = res.chi[:, 0] / sound[:, 0]
        out["realised"] = {"method": sound_method, **report,
                           "in_use_over_sound_min": _min(looser), "in_use_over_sound_max": _max(looser)}
    return out


def _min(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(np.min(finite)) if np.size(finite) else None


def unsafe_switches(certificate: dict | None) -> int:
    return int((certificate or {}).get("unsafe_switches") or 0)


def describe(certificate: dict) -> str:
    """The summary's one `certificate:` line."""
    checked, uncertified = certificate["ticks_checked"], certificate.get("uncertified_ticks", 0)
    bound = certificate["bound"]
    violations = certificate["chi_violations"]
    worst = certificate.get("worst_ratio")
    parts = []
    if violations or certificate["phi_violations"]:
        first = certificate["first_violation"]
        parts.append(f"{bound} bound VIOLATED: chi on {violations} and phi on {certificate['phi_violations']} of "
                     f"{checked} ticks (first t={first['t']}, {first['bound']} x{first['ratio']:.3f}; worst chi "
                     f"x{worst:.3g})")
    else:
        parts.append(f"{bound} bound held on {checked} ticks (worst ||xhat_s - x|| / chi = "
                     f"{'n/a' if worst is None else f'{worst:.3g}'})")
    if uncertified:
        parts.append(f"{uncertified} ticks uncertified (timeout only)")
    events = [s for s in certificate["switches"] if s["cause"] == CAUSES[1]]
    bad = [s for s in events if not s["inside"]]
    if certificate["unsafe_switches"]:
        s = bad[0] if bad else None
        parts.append(f"{certificate['unsafe_switches']} UNSAFE switch(es)" + (
            f" (t={s['t']}: x {s['distance']:.4g} from ball {s['to_eta']}'s centre, radius {s['radius']:.4g})"
            if s else ""))
    elif events:
        parts.append(f"{len(events)} event switch(es), x inside each target ball (least margin "
                     f"{min(s['margin'] for s in events):.4g})")
    real = certificate.get("realised")
    if real:
        held = not (real["chi_violations"] or real["phi_violations"])
        parts.append(f"sound bound of the run's network ({real['method']}): "
                     + ("held" if held else f"VIOLATED on {real['chi_violations'] + real['phi_violations']} ticks")
                     + (f", worst x{real['worst_ratio']:.3g}" if real.get("worst_ratio") is not None else ""))
    return "; ".join(parts)
