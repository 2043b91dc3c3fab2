"""The realised error map (model/realised.py) against the algorithm run under the same faults (model/replay.py).

Random fault patterns: iterates lost one- and two-way, y lost, stale ticks, cuts, kills, rejoins seeded from
neighbours or from the initial estimate, the center reading a backup, predicting open loop or from a late
estimate, and the plant holding u.  The map must *be* the algorithm (to rounding), its bound must hold on every
tick with random and with aimed noise, and the windowed online form must never fall below the exact one.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tasknet.model.graph import neighbours
from tasknet.model.noise import RunNoise, draw_run
from tasknet.model.realised import (
    CHAIN,
    CenterTick,
    ErrorModel,
    Realised,
    Step,
    WindowedBound,
    errors_from_noise,
    exact_bounds,
    nominal_realised,
    timeout_decisions,
    worst_case_noise,
)
from tasknet.model.replay import replay
from tasknet.model.simulate import simulate


def random_pattern(sc, seed: int, ticks: int, rate: float = 0.05) -> tuple[Realised, list[int]]:
    """A random realised network and the plant's held inputs (u_from): every fault kind tasknet knows."""
    rng = np.random.default_rng(seed)
    N, L = sc.n_sensors, sc.L
    nbrs = [[int(j) for j in row] for row in neighbours(sc.adjacency)]
    decisions = timeout_decisions(sc, ticks)
    dead: set[int] = set()
    cut: set[tuple[int, int]] = set()          # (i, j): i does not sum j (one-way where only one is in)
    steps: dict[tuple[int, int], Step] = {}
    for k in range(ticks):
        if rng.random() < 0.01:
            i = int(rng.integers(N))
            j = nbrs[i][int(rng.integers(len(nbrs[i])))]
            cut |= {(i, j)} if rng.random() < 0.5 else {(i, j), (j, i)}
        if rng.random() < 0.005:
            cut.clear()   # heal
        if rng.random() < 0.004 and len(dead) < N // 3:
            dead.add(int(rng.integers(N)))
        stale = decisions[max(k - 1, 0)][:2]
        for i in range(N):
            if i in dead:
                steps[(k, i)] = Step(running=False)
                continue
            r = rng.random()
            if r < rate / 10:   # rejoin
                seeds = tuple(j for j in nbrs[i] if j not in dead)
                steps[(k, i)] = Step(seed=seeds if seeds and rng.random() < 0.7 else "initial")
                continue
            lossy = r < rate
            summed = tuple(tuple(j for j in nbrs[i] if j not in dead and (i, j) not in cut
                                 and not (lossy and rng.random() < 0.4)) for _ in range(L))
            if all(len(s) == len(nbrs[i]) for s in summed):
                summed = ()
            y = not (lossy and rng.random() < 0.5)
            tick = stale if lossy and rng.random() < 0.3 else None
            step = Step(summed=summed, y=y, tick=tick)
            if not step.nominal:
                steps[(k, i)] = step
    center = []
    for k, (eta, t_eta, s) in enumerate(decisions):
        r = rng.random()
        live = sorted(set(range(N)) - dead)
        if k == 0 or r < 0.85:
            src = (s if s not in dead else live[0], k)
        elif r < 0.9:
            src = (int(live[int(rng.integers(len(live)))]), k)   # a backup
        elif r < 0.96:
            src = (CHAIN, center[-1].source[1])                  # open loop
        else:
            src = (int(live[int(rng.integers(len(live)))]), max(0, k - int(rng.integers(2, 6))))   # late
        center.append(CenterTick(eta, t_eta, src, np.zeros(sc.p), np.zeros(sc.p)))
    u_from = [k if k == 0 or rng.random() < 0.95 else k - 1 for k in range(ticks)]
    return Realised(steps, center), u_from


def truth(model: ErrorModel, realised: Realised, rep) -> tuple[np.ndarray, np.ndarray]:
    r_c = np.array([model.reference(c, k)[0] for k, c in enumerate(realised.center)])
    return rep.estimation_error(), np.linalg.norm(rep.x - r_c, axis=1)


@pytest.mark.parametrize("name", ["small", "paper"])
def test_fault_free_the_realised_bound_is_the_tight_bound(name, small, paper):
    sc = small if name == "small" else paper
    res = simulate(sc, runs=1, bound="tight")
    decisions, eta, t_eta = [], 0, sc.T_u
    switched = {s.t for s in res.switches[0]}
    ticks = res.ticks if name == "small" else 1100   # (paper: the first two switches, by event at 836 and 1031;
    for k in range(ticks):                          # the sweep's cost grows with the square of the ticks)
        decisions.append((eta, t_eta, int(res.s[k, 0])))
        if k in switched:
            eta, t_eta = eta + 1, k + 1
    assert len(switched & set(range(ticks))) >= 2
    realised = nominal_realised(sc, decisions, res.u[:ticks, 0])
    assert not realised.faulted
    got = exact_bounds(ErrorModel(sc), realised)
    np.testing.assert_allclose(got[:, 0], res.chi[:ticks, 0], rtol=1e-9)
    np.testing.assert_allclose(got[:, 1], res.phi[:ticks, 0], rtol=1e-9)


def test_the_windowed_form_is_sound_and_close_fault_free(paper):
    sc = paper
    ticks = 1000   # (four anchors and their tails; the first stage switch at 899)
    realised = nominal_realised(sc, timeout_decisions(sc, ticks), np.zeros((ticks, sc.p)))
    model = ErrorModel(sc)
    exact = exact_bounds(model, realised)
    online = WindowedBound(model, realised)
    ratio = np.array([online.bound(t) for t in range(ticks)]) / exact
    assert ratio.min() >= 1 - 1e-12
    assert ratio.max() <= 1.2   # (1.030 measured: H = 200, 100 ticks at least between target and anchor)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31 - 1), rate=st.sampled_from([0.02, 0.08, 0.2]))
def test_the_map_is_the_algorithm_under_random_faults(small, seed, rate):
    sc = small
    realised, u_from = random_pattern(sc, seed, sc.horizon, rate)
    noise = draw_run(sc, seed % 7)
    rep = replay(sc, realised, noise, u_from)
    model = ErrorModel(sc)
    xi = errors_from_noise(model, realised, noise.x0, noise.w, noise.v)
    N, n = sc.n_sensors, sc.n
    np.testing.assert_allclose(xi[:, : N * n].reshape(-1, N, n), rep.xhat - rep.x[:, None, :], atol=1e-9)
    est, track = truth(model, realised, rep)
    np.testing.assert_allclose(np.linalg.norm(xi[:, model.c_at: model.z_at], axis=1), est, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(xi[:, model.z_at:], axis=1), track, atol=1e-9)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31 - 1), rate=st.sampled_from([0.02, 0.08, 0.2]), aimed=st.booleans(),
       t_star=st.integers(10, 139), window=st.sampled_from([17, 40]))
def test_the_realised_bound_holds_on_every_tick_and_the_window_never_below(small, seed, rate, aimed, t_star,
                                                                          window):
    sc = small
    realised, u_from = random_pattern(sc, seed, sc.horizon, rate)
    model = ErrorModel(sc)
    noise = draw_run(sc, seed % 11)
    replay(sc, realised, noise, u_from)   # (fills in u and the u applied: the known part of the map)
    if aimed:   # the worst direction of the map at t_star, for the u's just computed
        x0, w, v, reach = worst_case_noise(model, realised, t_star)
        noise = RunNoise(x0=x0, w=w, v=v)
    rep = replay(sc, realised, noise, u_from)
    exact = exact_bounds(model, realised)
    est, track = truth(model, realised, rep)
    assert np.all(est <= exact[:, 0] * (1 + 1e-9) + 1e-12)
    assert np.all(track <= exact[:, 1] * (1 + 1e-9) + 1e-12)
    online = WindowedBound(model, realised, window=window)
    for t in range(0, sc.horizon, 3):
        chi, phi = online.bound(t)
        assert chi >= exact[t, 0] * (1 - 1e-9) and phi >= exact[t, 1] * (1 - 1e-9)


def test_aimed_noise_attains_the_realised_bound_under_a_cut(paper):
    """Link 17-30 cut at tick 1100 (sensor 30 is s(t) in the last stage): sound *and* tight."""
    sc = paper
    ticks = 1600   # (the last stage from 1099, the cut from 1100: 500 ticks of it)
    decisions = timeout_decisions(sc, ticks)
    steps = {}
    nbrs = [[int(j) for j in row] for row in neighbours(sc.adjacency)]
    for k in range(1100, ticks):
        steps[(k, 29)] = Step(summed=(tuple(j for j in nbrs[29] if j != 16),))
        steps[(k, 16)] = Step(summed=(tuple(j for j in nbrs[16] if j != 29),))
    center = [CenterTick(eta, t_eta, (s, k), np.zeros(sc.p), np.zeros(sc.p))
              for k, (eta, t_eta, s) in enumerate(decisions)]
    realised = Realised(steps, center)
    model = ErrorModel(sc)
    exact = exact_bounds(model, realised, np.array([1300, 1599]))
    for idx, t_star in enumerate((1300, 1599)):
        x0, w, v, _ = worst_case_noise(model, realised, t_star)
        rep = replay(sc, realised, RunNoise(x0=x0, w=w, v=v))
        reached = rep.estimation_error()[t_star]
        assert 0.95 * exact[idx, 0] <= reached <= exact[idx, 0] * (1 + 1e-9), (t_star, reached, exact[idx, 0])


@settings(max_examples=200, deadline=None)
@given(summed=st.lists(st.lists(st.integers(0, 29), max_size=5).map(tuple), min_size=0, max_size=3).map(tuple),
       y=st.booleans(), tick=st.none() | st.tuples(st.integers(0, 4), st.integers(0, 1200)),
       seed=st.none() | st.just("initial") | st.lists(st.integers(0, 29), min_size=1, max_size=4).map(tuple))
def test_a_steps_record_reads_back_as_the_same_step(summed, y, tick, seed):
    """The one form records and reports carry a step's structure in (1-based): written and read back unchanged;
    a report's P is kept only with one entry per round."""
    from tasknet.model.realised import seeded_of, step_of, step_record

    step = Step(summed=summed, y=y, tick=tick)
    record = step_record(step)
    assert step_of(record) == step and (record == {}) == step.nominal
    assert step_of(record, rounds=len(summed)) == step
    assert step_of(record, rounds=len(summed) + 1).summed == ()
    assert seeded_of(record) is None and seeded_of({**record, "seed": "own"}) is None
    if seed is not None:
        wire = "initial" if seed == "initial" else [j + 1 for j in seed]
        assert seeded_of({"seed": wire}) == Step(seed=seed)
