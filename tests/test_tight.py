"""The tight bound (model/tight.py): its derivation, its soundness, how close it is to the worst case,
and Theorem 4.1's chi(t) where (7) holds (issue 5)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from conftest import SMALL, raw
from tasknet.model.bounds import theorem_bounds
from tasknet.model.noise import draw_run
from tasknet.model.simulate import simulate
from tasknet.model.system import ScenarioError, scenario_from_dict
from tasknet.model.tight import ErrorSystem, TightBound, bounds_along, timeout_history, worst_case_noise


def errors(res, run: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """||xhat_s - x|| and ||x - r|| per tick of one run."""
    return (np.linalg.norm(res.xhat_s[:, run] - res.x[:, run], axis=-1),
            np.linalg.norm(res.x[:, run] - res.r[:, run], axis=-1))


def assert_sound(res) -> None:
    for run in range(res.runs):
        est, track = errors(res, run)
        live = np.isfinite(est)
        assert np.all(est[live] <= res.chi[live, run]), np.max(est[live] / res.chi[live, run])
        assert np.all(track[live] <= res.phi[live, run]), np.max(track[live] / res.phi[live, run])


@pytest.mark.parametrize("name", ["small", "paper"])
def test_the_error_dynamics_are_the_stacked_linear_map(name, small, paper):
    """xi = (e, x - r) one tick on: M(s(t), t >= T_u) xi + N (w, v) + (0, d(t)), against the simulated errors."""
    sc = small if name == "small" else paper
    res = simulate(sc, runs=1)
    nz = draw_run(sc, 0, sc.seed)
    system = ErrorSystem.build(sc)
    n, N = sc.n, sc.n_sensors
    worst = 0.0
    for t in range(min(res.ticks - 1, 400)):
        on = t >= sc.T_u
        xi = np.concatenate([(res.xhat_first[t] - res.x[t, 0]).ravel(), res.x[t, 0] - res.r[t, 0]])
        xi_next = np.concatenate([(res.xhat_first[t + 1] - res.x[t + 1, 0]).ravel(), res.x[t + 1, 0] - res.r[t + 1, 0]])
        u_ff = res.u[t, 0] - sc.K @ (res.xhat_s[t, 0] - res.r[t, 0]) if on else np.zeros(sc.p)
        pred = system.transition(int(res.s[t, 0]), on) @ xi
        for fam in system.noise.values():
            for k, (_, source) in enumerate(fam.labels):
                inp = nz.w[t] if source == 0 else nz.v[t, source - 1, : fam.X.shape[1]]
                pred += fam.X[:, :, k] @ inp
        pred[N * n:] += sc.A @ res.r[t, 0] + sc.B @ u_ff - res.r[t + 1, 0]
        worst = max(worst, float(np.abs(pred - xi_next).max() / max(1.0, np.abs(xi_next).max())))
    assert worst < 1e-9


def test_tight_bounds_hold_and_switch_by_the_event_on_the_paper_scenario(paper):
    res = simulate(paper, runs=3, bound="tight")
    assert_sound(res)
    for sw in res.switches:
        assert [w.cause for w in sw] == ["event", "event", "event"]
        assert [w.t for w in sw] == [w.t for w in res.switches[0]]
    assert 700 < res.switches[0][0].t < 899 and res.switches[0][1].t < res.switches[0][0].t + 200
    theorem = theorem_bounds(paper)
    assert theorem.chi(800) / res.chi[800, 0] > 1e4


def test_worst_case_noise_meets_the_bound(paper):
    """At t* = 800 (before any switch) the aligned noise attains sum_g q_g ||T_g^T d||, and chi_tight is
    the largest of these over the directions: the bound is within 1 % of what the noise can do."""
    tb = TightBound(paper)
    history = timeout_history(paper)
    t_star = 800
    chi_t = bounds_along(tb, history, np.array([t_star]))[0, 0]
    best, best_dir = 0.0, None
    for angle in np.linspace(0, np.pi, 36, endpoint=False):   # (5 degrees: cos 2.5 deg loses < 0.1 %)
        d = np.array([np.cos(angle), np.sin(angle)])
        _, value = worst_case_noise(paper, history, t_star, d, tb)
        if value > best:
            best, best_dir = value, d
    noise, predicted = worst_case_noise(paper, history, t_star, best_dir, tb)
    res = simulate(paper, noise=[noise], bound="tight")
    e_star = res.xhat_s[t_star, 0] - res.x[t_star, 0]
    achieved = float(best_dir @ e_star)
    assert achieved == pytest.approx(predicted, rel=1e-6)
    assert achieved <= np.linalg.norm(e_star) <= res.chi[t_star, 0]
    assert res.chi[t_star, 0] == pytest.approx(chi_t)
    assert 1.0 <= chi_t / np.linalg.norm(e_star) < 1.05
    assert_sound(res)


def _random_scenario(seed: int, L: int, q_w: float, q_v: float, gain: float):
    rng = np.random.default_rng(seed)
    data = raw(SMALL)
    data["plant"]["A"] = (np.array(data["plant"]["A"]) + rng.uniform(-0.03, 0.03, (3, 3))).tolist()
    for block in data["sensors"]:
        block["G"] = (np.array(block["G"]) * gain * rng.uniform(0.8, 1.2)).tolist()
    data["estimator"]["L"] = L
    data["noise"].update(q_w=q_w, q_v=q_v)
    data["tasks"]["stage_lengths"] = [30, 25]
    data["tasks"]["balls"][1]["radius"] = 1e-6      # no event: every run follows the timeout history
    return scenario_from_dict(data, "random")


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), L=st.integers(1, 3), q_w=st.floats(1e-5, 1e-2), q_v=st.floats(1e-5, 1e-2),
       gain=st.floats(0.6, 1.1), t_star=st.integers(1, 54), angle=st.floats(0, 2 * np.pi))
def test_tight_bounds_are_sound_on_random_scenarios(seed, L, q_w, q_v, gain, t_star, angle):
    try:
        sc = _random_scenario(seed, L, q_w, q_v, gain)
    except ScenarioError:
        assume(False)
    tb = TightBound(sc)
    history = timeout_history(sc)
    direction = np.array([np.cos(angle), np.sin(angle), 0.3])
    direction /= np.linalg.norm(direction)
    noise, predicted = worst_case_noise(sc, history, t_star, direction, tb)
    res = simulate(sc, runs=2, bound="tight")
    worst = simulate(sc, noise=[noise], bound="tight")
    for r in (res, worst):
        assert [w.cause for w in r.switches[0]] == ["timeout", "timeout"]
        assert_sound(r)
    e_star = worst.xhat_s[t_star, 0] - worst.x[t_star, 0]
    assert direction @ e_star == pytest.approx(predicted, rel=1e-6, abs=1e-12)
    assert np.linalg.norm(e_star) <= worst.chi[t_star, 0]


def test_theorem_4_1_holds_where_L_meets_7():
    """A complete graph (alpha = 0.15, L = 2 >= ceil(L_0) = 2): ||e_i(t)|| <= chi(t) of (6) for every sensor
    and tick, with random and with worst-case noise."""
    data = raw(SMALL)
    data["graph"]["edges"] = [[i, j] for i in range(1, 7) for j in range(i + 1, 7)]
    data["graph"]["alpha"] = 0.15
    data["tasks"]["stage_lengths"] = [60, 40]
    data["tasks"]["balls"][1]["radius"] = 1e-6
    sc = scenario_from_dict(copy.deepcopy(data), "complete")
    tb = theorem_bounds(sc)
    assert sc.L >= tb.L0_ceil == 2
    tight = TightBound(sc)
    history = timeout_history(sc)
    runs = [simulate(sc, runs=3)]
    for t_star, sensor in ((10, 0), (40, 3), (80, 5)):
        d = np.array([1.0, -1.0, 0.5]) / 1.5
        runs.append(simulate(sc, noise=[worst_case_noise(sc, history, t_star, d, tight, sensor)[0]]))
    ratios = []
    for res in runs:
        for run in range(res.runs):
            # every sensor's error, not only s(t)'s: xhat_first holds all of them for the first run
            if run == 0:
                e = np.linalg.norm(res.xhat_first - res.x[:, :1], axis=-1)           # (T, N)
                assert np.all(e <= tb.chi(np.arange(res.ticks))[:, None])
                with np.errstate(divide="ignore"):     # an error can be exactly 0 (x(0) = xhat(0))
                    ratios.append(float(np.min(tb.chi(np.arange(res.ticks))[1:, None] / e[1:])))
            est, _ = errors(res, run)
            assert np.all(est <= res.chi[:, run])
    assert min(ratios) > 1.0
