"""Every constant of (6)-(12) against a direct, literal evaluation of the printed formula."""

import numpy as np
import pytest
from scipy.linalg import block_diag

from tasknet.model import bounds as bnd
from tasknet.model.simulate import simulate


def _literal(sc):
    """The objects of (6) built exactly as printed, with Kronecker products."""
    n, N = sc.n, sc.n_sensors
    G = np.hstack(sc.G) / N                      # (2): G = (1/N)(G_1..G_N)
    C = np.vstack(sc.C)                          # (2): C = (C_1^T..C_N^T)^T
    Gbar, Cbar = block_diag(*sc.G), block_diag(*sc.C)
    ones = np.kron(np.ones((N, 1)), np.eye(n))
    P_Nn = ones @ ones.T / N
    I = np.eye(N * n)
    return G, C, Gbar, Cbar, P_Nn, I


@pytest.mark.parametrize("name", ["paper", "small"])
def test_lyapunov_solutions_satisfy_their_equations_and_series(name, request):
    sc = request.getfixturevalue(name)
    G, C, *_ = _literal(sc)
    for f in (sc.A - G @ C, sc.A + sc.B @ sc.K):
        p = bnd.lyapunov(f)
        np.testing.assert_allclose(f.T @ p @ f + np.eye(sc.n), p, rtol=1e-10, atol=1e-10)
        series, term = np.zeros_like(p), np.eye(sc.n)
        for _ in range(4000):                    # Lemma 4.1: P = sum_i (F^i)^T F^i
            series += term.T @ term
            term = f @ term
        np.testing.assert_allclose(series, p, rtol=1e-8)
        assert np.all(np.linalg.eigvalsh(p) > 0)


@pytest.mark.parametrize("name", ["paper", "small"])
def test_constants_match_literal_formulas(name, request):
    sc = request.getfixturevalue(name)
    tb = bnd.theorem_bounds(sc)
    n, N = sc.n, sc.n_sensors
    G, C, Gbar, Cbar, P_Nn, I = _literal(sc)
    P = bnd.lyapunov(sc.A - G @ C)
    lam_c = np.linalg.norm(I - sc.alpha * np.kron(sc.laplacian, np.eye(n)) - P_Nn, 2)
    assert tb.lambda_c == pytest.approx(lam_c, rel=1e-12)
    # lambda_c is also max_{k>=2} |1 - alpha lambda_k(L)|
    ev = np.linalg.eigvalsh(sc.laplacian)[1:]
    assert tb.lambda_c == pytest.approx(np.abs(1 - sc.alpha * ev).max(), rel=1e-9)
    assert 0 < tb.lambda_c < 1
    assert tb.kappa == pytest.approx(np.linalg.norm((I - P_Nn) @ Gbar @ Cbar, 2), rel=1e-12)
    # gamma_0: sup over s and the indicator of lambda_max(Mbar^T (I_N (x) P) Mbar), Mbar built literally
    worst = 0.0
    for ind in ([1.0] if sc.T_u == 0 else [0.0, 1.0]):
        for s in range(N):
            m_s = np.zeros((1, N))
            m_s[0, s] = 1
            inner = sc.B @ sc.K * ind @ np.kron(m_s, np.eye(n)) + np.kron(np.ones((1, N)), np.eye(n)) @ Gbar @ Cbar / N
            Mbar = np.kron(np.ones((N, 1)), inner)
            worst = max(worst, np.linalg.eigvalsh(Mbar.T @ np.kron(np.eye(N), P) @ Mbar)[-1])
    rho, tau = tb.rho, tb.tau
    assert tb.gamma0 == pytest.approx(np.sqrt(3 * (1 + rho) * (1 + 1 / tau) * worst), rel=1e-9)
    lmax, lmin = np.linalg.eigvalsh(P)[[-1, 0]]
    # default rho = tau: equality in (8)
    assert (1 + rho) * (1 + tau) == pytest.approx(1 + 1 / (3 * (lmax - 1)), rel=1e-12)
    gamma = tb.gamma
    spread = np.linalg.norm((I - P_Nn) @ Gbar, 2)
    d0 = (1 + 1 / rho) * lmax * N * ((sc.q_w + sc.q_v * sum(np.linalg.norm(g, 2) for g in sc.G)) ** 2
                                     + sc.q_v**2 * gamma**2 * lam_c**2 * spread**2)
    assert tb.d0 == pytest.approx(d0, rel=1e-12)
    abk = sc.A + sc.B @ sc.K
    l0 = max(np.log(gamma * tb.kappa * np.sqrt(3 * (1 + rho) * (1 + tau))),
             np.log((max(np.linalg.norm(abk, 2), np.linalg.norm(sc.A, 2)) + tb.kappa)
                    * np.sqrt(3 * (1 + rho) * (1 + 1 / tau)))) / np.log(1 / lam_c)
    assert tb.L0 == pytest.approx(l0, rel=1e-12)
    ps = bnd.lyapunov(abk)
    assert tb.beta == pytest.approx(np.linalg.norm(ps, 2) + 2 * np.linalg.norm(ps @ abk, 2) ** 2, rel=1e-12)
    assert tb.lam == pytest.approx(1 - 1 / (2 * np.linalg.eigvalsh(ps)[-1]), rel=1e-12)
    assert 2 / 3 <= tb.varpi < 1


@pytest.mark.parametrize("name", ["paper", "small"])
def test_chi_matches_direct_evaluation_of_eq6_and_tends_to_eq10(name, request):
    sc = request.getfixturevalue(name)
    tb = bnd.theorem_bounds(sc)
    N, g2 = sc.n_sensors, tb.gamma**2
    w = 1 - 1 / (3 * tb.lambda_max_P)
    for t in (0, 1, 7, 100, 794, 2099):
        direct = np.sqrt(2 / (min(N, g2) * tb.lambda_min_P)
                         * (tb.lambda_max_P * N * sc.q_x**2 * (1 + 4 * g2) * w**t + tb.d0 * (1 - w**t) / (1 - w)))
        assert float(tb.chi(t)) == pytest.approx(direct, rel=1e-12)
    assert float(tb.chi(10**6)) == pytest.approx(tb.chi_inf, rel=1e-9)
    ts = np.arange(3000)
    assert np.all(np.diff(tb.chi(ts)) <= 0)  # chi decreases when the initial term dominates d_0's


@pytest.mark.parametrize("name", ["paper", "small"])
def test_phi_incremental_matches_direct_sum_of_eq6(name, request):
    sc = request.getfixturevalue(name)
    res = simulate(sc, runs=1)
    tb = res.bounds
    t_eta = [sc.T_u] + [s.t + 1 for s in res.switches[0]]
    for stage in range(len(t_eta) - 1):
        start, end = t_eta[stage], min(t_eta[stage + 1], res.ticks)
        radius = tb.R_Tu if stage == 0 else sc.ball_radii[stage]
        for t in range(start, end, max(1, (end - start) // 7)):
            total = sum(tb.lam ** (t - start - 1 - l) * (tb.norm_BK * float(tb.chi(start + l)) + sc.q_w) ** 2
                        for l in range(t - start))
            direct = np.sqrt(tb.lambda_max_Pstar * radius**2 * tb.lam ** (t - start) / tb.lambda_min_Pstar
                             + tb.beta / tb.lambda_min_Pstar * total)
            assert res.phi[t, 0] == pytest.approx(direct, rel=1e-10)


def test_initial_tracking_radius_lemma_3_1(small):
    a, q_r, q_w, t_u = small.A, small.q_r, small.q_w, small.T_u
    r1 = small.ball_centers[0] + np.array([0.3, -0.2, 0.1])
    direct = (np.linalg.norm(np.linalg.matrix_power(a, t_u), 2) * q_r
              + np.linalg.norm((np.linalg.matrix_power(a, t_u) - np.eye(3)) @ r1)
              + sum(np.linalg.norm(np.linalg.matrix_power(a, j), 2) for j in range(t_u)) * q_w)
    assert bnd.initial_tracking_radius(a, t_u, q_r, r1, q_w) == pytest.approx(direct, rel=1e-12)
    assert bnd.initial_tracking_radius(a, 0, q_r, r1, q_w) == pytest.approx(q_r)  # R(0) = q_r


def test_phi_limit_is_the_square_root_of_12_as_printed(paper):
    tb = bnd.theorem_bounds(paper)
    assert tb.phi_inf == pytest.approx(np.sqrt(tb.phi_inf_printed), rel=1e-12)


def test_paper_event_cannot_fire_with_eq6_as_printed(paper):
    """The honest finding of issue 2: chi and phi stay above every target radius in their stage."""
    tb = bnd.theorem_bounds(paper)
    reach = bnd.stage_reach(paper, tb)
    assert [st["event_possible"] for st in reach] == [False, False, False]
    assert tb.chi_inf > paper.ball_radii[1:].max() * 0.9
    assert tb.L0_ceil > paper.L  # (7) fails for L = 1


def test_error_map_matches_simulated_noise_free_errors(small):
    """e(t+1) = error_map e(t) without noise: checked against the engine."""
    sc = small.with_overrides(noise="none")
    res = simulate(sc, runs=1)
    e = res.xhat_first - res.x[:, 0][:, None, :]
    for t in range(sc.T_u, 40):
        s = res.s[t, 0]
        pred = bnd.error_map(sc, s) @ e[t].ravel()
        np.testing.assert_allclose(pred, e[t + 1].ravel(), atol=1e-12)


def test_the_fast_forms_of_lambda_c_and_kappa_equal_their_definitions(paper, small, monkeypatch):
    """eq. (6) as printed (dense Nn x Nn norms) against the N x N and Lanczos forms used at large N."""
    from conftest import ROOT
    from tasknet.model import bounds as b
    from tasknet.model.system import load_scenario

    n100 = load_scenario(ROOT / "scenarios" / "paper-n100.toml", check_bounds=False)
    for sc in (paper, small, n100):
        nn = sc.n_sensors * sc.n
        proj = np.eye(nn) - b.averaging_projector(sc.n_sensors, sc.n)
        gbar, cbar = b.stacked_gains(list(sc.G), list(sc.C))
        dense_lam_c = b.norm2(np.eye(nn) - sc.alpha * np.kron(sc.laplacian, np.eye(sc.n))
                              - b.averaging_projector(sc.n_sensors, sc.n))
        assert abs(b.lambda_c(sc.laplacian, sc.alpha, sc.n) - dense_lam_c) < 1e-9
        for dense_max in (b.DENSE_MAX, 0):   # the dense eigenproblem, then Lanczos
            monkeypatch.setattr(b, "DENSE_MAX", dense_max)
            assert abs(b.kappa(list(sc.G), list(sc.C)) - b.norm2(proj @ gbar @ cbar)) < 1e-9 * max(1, b.norm2(gbar))
            assert abs(b.disagreement_norm(list(sc.G)) - b.norm2(proj @ gbar)) < 1e-9 * max(1, b.norm2(gbar))


def test_the_error_map_radius_by_arnoldi_equals_the_dense_one(monkeypatch):
    from conftest import ROOT
    from tasknet.model import bounds as b
    from tasknet.model.system import load_scenario

    n100 = load_scenario(ROOT / "scenarios" / "paper-n100.toml", check_bounds=False)
    dense = {s: b.spectral_radius(b.error_map(n100, s)) for s in (0, 49, 99)}
    monkeypatch.setattr(b, "ARNOLDI_FROM", 0)
    for s, radius in dense.items():
        assert abs(b.error_map_radius(n100, s) - radius) < 1e-9, s


def test_a_huge_gain_keeps_rho_and_tau_positive():
    """Found by the fuzz: a gain of 4.8e7 makes lambda_max(P) ~1e30, and sqrt(1 + x) - 1 rounded rho = tau to
    0 (a ZeroDivisionError in gamma_0); now they stay positive and the scenario loads."""
    import tomllib

    from conftest import SMALL
    from tasknet.model.bounds import default_rho_tau, theorem_bounds
    from tasknet.model.system import scenario_from_dict

    assert 0 < default_rho_tau(1e31) < 1e-30
    data = tomllib.loads(SMALL.read_text())
    data["sensors"][0]["G"][1][0] = 48428004
    tb = theorem_bounds(scenario_from_dict(data, "huge gain"))
    assert tb.tau > 0 and tb.gamma0 > 0
