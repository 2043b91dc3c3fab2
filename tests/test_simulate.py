"""The in-process engine: agreement with the per-sensor loop, reproducibility, and the paper's behaviour."""

import numpy as np
import pytest

from tasknet.model.noise import draw_run
from tasknet.model.simulate import simulate, simulate_per_sensor


@pytest.mark.parametrize("name", ["paper", "small"])
def test_vectorised_engine_equals_per_sensor_loop(name, request):
    sc = request.getfixturevalue(name)
    vec = simulate(sc, runs=2, first_run=1)
    loop = simulate_per_sensor(sc, run=1)
    assert vec.ticks == loop.ticks
    assert [(s.t, s.cause) for s in vec.switches[0]] == [(s.t, s.cause) for s in loop.switches[0]]
    np.testing.assert_allclose([s.f for s in vec.switches[0]], [s.f for s in loop.switches[0]], rtol=1e-12)
    for attr in ("x", "xhat_s", "r", "u"):
        np.testing.assert_allclose(getattr(vec, attr)[:, 0], getattr(loop, attr)[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(vec.xhat_first, loop.xhat_first, rtol=0, atol=1e-9)


def test_run_r_is_reproducible_alone(small):
    batch = simulate(small, runs=4)
    alone = simulate(small, runs=1, first_run=2)
    # the same numbers up to the last bits that batched BLAS kernels may round differently
    np.testing.assert_allclose(alone.x[:, 0], batch.x[: alone.ticks, 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(alone.u[:, 0], batch.u[: alone.ticks, 2], rtol=0, atol=1e-12)
    assert [(s.t, s.cause) for s in alone.switches[0]] == [(s.t, s.cause) for s in batch.switches[2]]
    other_seed = simulate(small, runs=1, first_run=2, seed=small.seed + 1)
    assert not np.array_equal(other_seed.x[:, 0], alone.x[:, 0])


def test_noise_respects_assumption_2_1_i(paper, small):
    for sc in (paper, small):
        nz = draw_run(sc, 5)
        assert np.linalg.norm(nz.w, axis=-1).max() <= sc.q_w * (1 + 1e-12)
        assert np.linalg.norm(nz.v, axis=-1).max() <= sc.q_v * (1 + 1e-12)
        assert np.linalg.norm(nz.x0 - sc.ball_centers[0]) <= sc.ball_radii[0]
        assert np.linalg.norm(sc.initial_estimate - nz.x0) <= sc.q_x
    # noise fills the ball, not just its surface
    assert np.linalg.norm(draw_run(paper, 0).w, axis=-1).min() < 0.2 * paper.q_w
    # sensor 6 of the small scenario has two outputs; the others' padding stays zero
    v = draw_run(small, 0).v
    assert np.all(v[:, :5, 1] == 0) and np.any(v[:, 5, 1] != 0)


def test_noise_free_exact_start_gives_zero_estimation_error(small):
    sc = small.with_overrides(noise="none", initial_state=small.initial_estimate)
    res = simulate(sc, runs=1)
    assert np.abs(res.estimation_error).max() < 1e-13  # zero up to rounding: e = 0 is a fixed point


def test_paper_run_estimation_converges_and_every_switch_times_out(paper):
    res = simulate(paper, runs=5)
    est = res.estimation_error
    assert res.ticks == 2100
    assert np.nanmean(est[0]) > 10                      # starts off by up to R_0
    assert np.nanmean(est[600:900]) < 0.01              # Fig. 4b: a small neighbourhood of zero
    assert np.nanmean(est[1900:]) < 0.01
    assert np.nanmean(res.tracking_error[2000:]) < 0.01  # Fig. 4a, after the last transient
    for runs in res.switches:
        assert [(s.t, s.cause) for s in runs] == [(899, "timeout"), (1099, "timeout"), (2099, "timeout")]


def test_small_scenario_switches_by_event_after_its_dwell(small):
    res = simulate(small, runs=3)
    first = res.switches[0][0]
    assert first.cause == "event" and first.t < small.T_u + small.stage_lengths[0] - 1
    t = first.t
    radius = small.ball_radii[1]
    assert np.all(res.f[t - small.dwell[0] + 1: t + 1, 0] <= radius)   # dwell 3: three ticks inside
    assert res.f[t - small.dwell[0], 0] > radius
    assert res.switches[0][1].cause == "timeout"
    assert res.ticks == res.switches[0][-1].t + 1                       # I3: the run ends at completion
    assert np.all(res.eta[: small.T_u + 1, 0] == 0)


def test_progress_callback_reaches_the_end(small):
    seen = []
    res = simulate(small, runs=1, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1][0] == res.ticks and seen[-1][1] == small.horizon
