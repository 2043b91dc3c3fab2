"""Constants and bounds of Theorems 4.1 and 4.2: eq. (6), (8), (10), (12), Lemma 3.1.

Every function is one formula of the paper, named after it.  Notation:
N sensors, state dimension n, Gbar = diag(G_1..G_N), Cbar = diag(C_1..C_N)
(block diagonal, paper-notes "G-bar, C-bar"), P_Nn the averaging projector.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from tasknet.model.system import Scenario


def spectral_radius(m: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m)))) if m.size else 0.0


def is_schur(m: np.ndarray) -> bool:
    """All eigenvalues strictly inside the unit circle (Assumption 2.1 (ii), (iii))."""
    return spectral_radius(m) < 1.0


def norm2(m: np.ndarray) -> float:
    """Induced 2-norm ||M|| (the paper's matrix norm)."""
    return float(np.linalg.norm(np.atleast_2d(m), 2))


def block_diag(*blocks: np.ndarray) -> np.ndarray:
    """diag(B_1, ..., B_N) for rectangular blocks."""
    rows, cols = sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def lyapunov(f: np.ndarray) -> np.ndarray:
    """P solving F^T P F + I = P, i.e. P = sum_i (F^i)^T F^i (Lemma 4.1, Theorem 4.2)."""
    from scipy.linalg import solve_discrete_lyapunov  # imported here: node processes never need scipy

    p = solve_discrete_lyapunov(f.T, np.eye(len(f)))
    return (p + p.T) / 2.0


def collective_gain(gains: list[np.ndarray], outputs: list[np.ndarray]) -> np.ndarray:
    """GC = (1/N) sum_i G_i C_i, eq. (2)."""
    return sum(g @ c for g, c in zip(gains, outputs)) / len(gains)


def stacked_gains(gains: list[np.ndarray], outputs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(Gbar, Cbar) = (diag(G_1..G_N), diag(C_1..C_N)) as used in (6)."""
    return block_diag(*gains), block_diag(*outputs)


def averaging_projector(n_sensors: int, n: int) -> np.ndarray:
    """P_Nn = (1/N)(1_N (x) I_n)(1_N (x) I_n)^T, eq. (6)."""
    ones = np.kron(np.ones((n_sensors, 1)), np.eye(n))
    return ones @ ones.T / n_sensors


def lambda_c(lap: np.ndarray, alpha: float, n: int) -> float:
    """lambda_c = ||I_Nn - alpha (L (x) I_n) - P_Nn||, eq. (6).

    L is symmetric with the 1 vector in its null space (a simple eigenvalue: the graph is connected),
    and P_Nn removes exactly that direction, so the norm is max over the other eigenvalues of
    |1 - alpha lambda_k(L)| (the Kronecker factor I_n repeats them): an N x N eigenproblem, not Nn x Nn."""
    ev = np.linalg.eigvalsh(lap)
    return lambda_c_of(float(ev[1]), float(ev[-1]), alpha) if len(ev) > 1 else 0.0


def lambda_c_of(lambda2: float, lambda_max: float, alpha: float) -> float:
    """lambda_c of eq. (6) from the ends of L's spectrum: |1 - alpha lambda| is convex in lambda, so its
    maximum over lambda_2(L) .. lambda_max(L) is at one end."""
    return max(abs(1.0 - alpha * lambda2), abs(1.0 - alpha * lambda_max))


def disagreement_norm(blocks: list[np.ndarray]) -> float:
    """||(I_Nn - P_Nn) diag(B_1, ..., B_N)|| for n-row blocks B_i: kappa and ||(I - P_Nn) Gbar|| in (6).

    Its square is lambda_max(D - V V^T / N), D = diag(B_i^T B_i), V = [B_1^T; ...; B_N^T]: dense for a
    few hundred columns, else Lanczos on that operator (no Nn x Nn matrix; N = 1000 in well under a second)."""
    from scipy.sparse import block_diag as sparse_block_diag

    n_sensors = len(blocks)
    v = np.vstack([b.T for b in blocks])
    size = v.shape[0]
    if size <= DENSE_MAX:
        d = block_diag(*[b.T @ b for b in blocks])
        return float(np.sqrt(max(np.linalg.eigvalsh(d - v @ v.T / n_sensors)[-1], 0.0)))
    from scipy.sparse.linalg import LinearOperator, eigsh

    d = sparse_block_diag([b.T @ b for b in blocks], format="csr")
    op = LinearOperator((size, size), matvec=lambda x: d @ x - v @ (v.T @ x) / n_sensors, dtype=float)
    top = eigsh(op, k=1, which="LA", tol=0, return_eigenvectors=False)[0]
    return float(np.sqrt(max(top, 0.0)))


DENSE_MAX = 400   # disagreement_norm: columns up to which the dense eigenproblem is the faster one


def kappa(gains: list[np.ndarray], outputs: list[np.ndarray]) -> float:
    """kappa = ||(I_Nn - P_Nn) Gbar Cbar||, eq. (6)."""
    return disagreement_norm([g @ c for g, c in zip(gains, outputs)])


def default_rho_tau(lambda_max_p: float) -> float:
    """rho = tau = sqrt(1 + 1/(3(lambda_max(P) - 1))) - 1: equality in (8) (paper-notes)."""
    if lambda_max_p <= 1.0 + 1e-12:
        return float("inf")
    # expm1/log1p: for a huge lambda_max(P) (a gain of 1e7, fuzzed) sqrt(1 + x) - 1 rounds to 0 in float64
    return float(np.expm1(0.5 * np.log1p(1.0 / (3.0 * (lambda_max_p - 1.0)))))


def condition_8_holds(rho: float, tau: float, lambda_max_p: float) -> bool:
    """(1 + rho)(1 + tau) <= 1 + 1/(3(lambda_max(P) - 1)), eq. (8), with a 1e-12 slack."""
    if lambda_max_p <= 1.0 + 1e-12:
        return True
    return (1 + rho) * (1 + tau) <= (1 + 1 / (3 * (lambda_max_p - 1))) * (1 + 1e-12)


def m_bar_block(s: int, control_on: bool, bk: np.ndarray, gbar: np.ndarray, cbar: np.ndarray,
                n_sensors: int, n: int) -> np.ndarray:
    """X with Mbar(s, t) = 1_N (x) X, X = BK I_{t>=T_u} (m_s (x) I_n) + (1/N)(1_N^T (x) I_n) Gbar Cbar (6)."""
    selector = np.zeros((1, n_sensors))
    selector[0, s] = 1.0
    x = np.kron(np.ones((1, n_sensors)), np.eye(n)) @ gbar @ cbar / n_sensors
    if control_on:
        x = x + bk @ np.kron(selector, np.eye(n))
    return x


def gamma0(rho: float, tau: float, p: np.ndarray, bk: np.ndarray, gbar: np.ndarray, cbar: np.ndarray,
           n_sensors: int, n: int, indicator_values: tuple[bool, ...]) -> float:
    """gamma_0 = sqrt(3(1+rho)(1+1/tau) sup_{s,t} lambda_max(Mbar^T (I_N (x) P) Mbar)), eq. (6).

    Mbar = 1_N (x) X gives Mbar^T (I_N (x) P) Mbar = N X^T P X (Nn x Nn, rank <= n); with P = R R^T its
    nonzero eigenvalues are those of N R^T X X^T R (n x n), and X X^T needs only X's common part
    (the Gbar Cbar term) and its s-th block: O(n^2) per sensor instead of an Nn x Nn eigenproblem.
    The sup runs over every sensor s in V and the values the indicator I_{t>=T_u} takes.
    """
    chol = np.linalg.cholesky(p)
    common = m_bar_block(0, False, bk, gbar, cbar, n_sensors, n)        # (n, Nn): the part without BK
    gram = common @ common.T
    worst = 0.0
    for control_on in indicator_values:
        for s in range(n_sensors):
            xxt = gram
            if control_on:   # X = common + BK at block s
                block = common[:, s * n:(s + 1) * n]
                xxt = gram + block @ bk.T + bk @ block.T + bk @ bk.T
            worst = max(worst, float(np.linalg.eigvalsh(n_sensors * chol.T @ xxt @ chol)[-1]))
            if not control_on:
                break   # without BK, X is the same for every s
    return float(np.sqrt(3 * (1 + rho) * (1 + 1 / tau) * worst)) if tau > 0 else float("inf")


def varpi(lambda_max_p: float) -> float:
    """varpi = 1 - 1/(3 lambda_max(P)), eq. (6)."""
    return 1.0 - 1.0 / (3.0 * lambda_max_p)


def d0(rho: float, lambda_max_p: float, n_sensors: int, q_w: float, q_v: float, gain_norm_sum: float,
       gamma: float, lam_c: float, spread_gain_norm: float) -> float:
    """d_0 = (1+1/rho) lmax(P) N ((q_w + q_v sum||G_i||)^2 + q_v^2 gamma^2 lambda_c^2 ||(I-P_Nn)Gbar||^2), eq. (6)."""
    return (1 + 1 / rho) * lambda_max_p * n_sensors * (
        (q_w + q_v * gain_norm_sum) ** 2 + q_v**2 * gamma**2 * lam_c**2 * spread_gain_norm**2
    )


def chi(t: np.ndarray | int, lambda_max_p: float, lambda_min_p: float, n_sensors: int, q_x: float,
        gamma: float, d_0: float) -> np.ndarray:
    """chi(t) of eq. (6): the bound on every ||e_i(t)|| of Theorem 4.1 (i)."""
    w = varpi(lambda_max_p)
    wt = w ** np.asarray(t, dtype=float)
    inner = lambda_max_p * n_sensors * q_x**2 * (1 + 4 * gamma**2) * wt + d_0 * (1 - wt) / (1 - w)
    return np.sqrt(2.0 / (min(n_sensors, gamma**2) * lambda_min_p) * inner)


def chi_limit(d_0: float, lambda_max_p: float, lambda_min_p: float, n_sensors: int, gamma: float) -> float:
    """limsup ||e_i(t)|| <= sqrt(6 d_0 lambda_max(P) / (min{N, gamma^2} lambda_min(P))), eq. (10)."""
    return float(np.sqrt(6 * d_0 * lambda_max_p / (min(n_sensors, gamma**2) * lambda_min_p)))


def l0(gamma: float, kap: float, rho: float, tau: float, lam_c: float, norm_abk: float, norm_a: float) -> float:
    """L_0 of eq. (6); Theorem 4.1 needs L >= ceil(L_0), eq. (7).

    lambda_c = 0 (one sensor, or two with alpha = 1/2): one round reaches consensus exactly, L_0 = 0."""
    if lam_c <= 0:
        return 0.0
    denominator = np.log(1.0 / lam_c)
    first = np.log(gamma * kap * np.sqrt(3 * (1 + rho) * (1 + tau))) if gamma * kap > 0 else -np.inf
    second = np.log((max(norm_abk, norm_a) + kap) * np.sqrt(3 * (1 + rho) * (1 + 1 / tau))) if tau > 0 else np.inf
    return float(max(first, second) / denominator)


def initial_tracking_radius(a: np.ndarray, t_u: int, q_r: float, r01_first: np.ndarray, q_w: float) -> float:
    """R(T_u) = ||A^T_u|| q_r + ||(A^T_u - I) r_01(1)|| + sum_{j<T_u} ||A^j|| q_w, Lemma 3.1."""
    powers = [np.linalg.matrix_power(a, j) for j in range(t_u + 1)]
    a_tu = powers[t_u]
    noise = sum(norm2(pj) for pj in powers[:t_u]) * q_w
    return float(norm2(a_tu) * q_r + np.linalg.norm((a_tu - np.eye(len(a))) @ r01_first) + noise)


def phi_rate(lambda_max_pstar: float) -> float:
    """lambda = 1 - 1/(2 lambda_max(P_*)), Theorem 4.2."""
    return 1.0 - 1.0 / (2.0 * lambda_max_pstar)


def phi_beta(p_star: np.ndarray, a_bk: np.ndarray) -> float:
    """beta = ||P_*|| + 2 ||P_* (A+BK)||^2, Theorem 4.2."""
    return norm2(p_star) + 2.0 * norm2(p_star @ a_bk) ** 2


def phi(start_radius: np.ndarray, decay: np.ndarray, noise_sum: np.ndarray, lambda_max_pstar: float,
        lambda_min_pstar: float, beta: float) -> np.ndarray:
    """phi(t) of eq. (6), from its incremental state (see PhiAccumulator).

    decay = lambda^(t - t_eta), noise_sum = sum_{l=0}^{t-t_eta-1} lambda^(t-t_eta-1-l) (||BK|| chi(t_eta+l) + q_w)^2.
    """
    return np.sqrt(lambda_max_pstar * start_radius**2 * decay / lambda_min_pstar + beta * noise_sum / lambda_min_pstar)


def phi_limit(beta: float, norm_bk: float, chi_inf: float, q_w: float, lambda_min_pstar: float, lam: float) -> float:
    """Limit of phi(t): sqrt of the right side of (12).

    Interpretation (ours): (12) as printed has no square root, but it is the
    t -> infinity limit of phi(t)^2 in (6); we report its square root so that
    it bounds ||x - r|| like phi(t) does.  `phi_inf_printed` keeps (12) as printed.
    """
    return float(np.sqrt(beta * (norm_bk * chi_inf + q_w) ** 2 / (lambda_min_pstar * (1 - lam))))


@dataclass(frozen=True)
class TheoremBounds:
    """Every constant of (6)-(12) for one scenario (`bounds.kind = "theorem"`)."""

    kind: str
    lambda_max_P: float
    lambda_min_P: float
    lambda_max_Pstar: float
    lambda_min_Pstar: float
    lambda_c: float
    kappa: float
    rho: float
    tau: float
    gamma0: float
    gamma: float
    d0: float
    varpi: float
    L0: float
    L0_ceil: int
    chi_0: float
    chi_inf: float
    R_Tu: float
    lam: float
    beta: float
    norm_BK: float
    q_w: float
    phi_inf: float
    phi_inf_printed: float
    n_sensors: int
    q_x: float

    def chi(self, t: np.ndarray | int) -> np.ndarray:
        """chi(t) of (6) with this scenario's constants."""
        return chi(t, self.lambda_max_P, self.lambda_min_P, self.n_sensors, self.q_x, self.gamma, self.d0)

    def phi_increment(self, chi_t: np.ndarray | float) -> np.ndarray | float:
        """(||BK|| chi(t) + q_w)^2: the term phi's sum adds at each tick."""
        return (self.norm_BK * chi_t + self.q_w) ** 2

    def phi(self, start_radius: np.ndarray, decay: np.ndarray, noise_sum: np.ndarray) -> np.ndarray:
        return phi(start_radius, decay, noise_sum, self.lambda_max_Pstar, self.lambda_min_Pstar, self.beta)

    def as_dict(self) -> dict:
        return asdict(self)


def theorem_bounds(sc: Scenario) -> TheoremBounds:
    """Evaluate every constant of (6) for a scenario, with its rho, tau, gamma or the defaults."""
    n, n_sensors = sc.n, sc.n_sensors
    p = lyapunov(sc.A - collective_gain(sc.G, sc.C))
    a_bk = sc.A + sc.B @ sc.K
    p_star = lyapunov(a_bk)
    ev_p, ev_ps = np.linalg.eigvalsh(p), np.linalg.eigvalsh(p_star)
    gbar, cbar = stacked_gains(sc.G, sc.C)
    lam_c = lambda_c(sc.laplacian, sc.alpha, n)
    kap = kappa(list(sc.G), list(sc.C))
    rho = sc.rho if sc.rho is not None else default_rho_tau(ev_p[-1])
    tau = sc.tau if sc.tau is not None else default_rho_tau(ev_p[-1])
    bk = sc.B @ sc.K
    indicator_values = (True,) if sc.T_u == 0 else (False, True)
    g0 = gamma0(rho, tau, p, bk, gbar, cbar, n_sensors, n, indicator_values)
    gamma = sc.gamma if sc.gamma is not None else g0
    spread = disagreement_norm(list(sc.G))
    gain_sum = sum(norm2(g) for g in sc.G)
    d_0 = d0(rho, ev_p[-1], n_sensors, sc.q_w, sc.q_v, gain_sum, gamma, lam_c, spread)
    l_0 = l0(gamma, kap, rho, tau, lam_c, norm2(a_bk), norm2(sc.A))
    chi_inf = chi_limit(d_0, ev_p[-1], ev_p[0], n_sensors, gamma)
    lam = phi_rate(ev_ps[-1])
    beta = phi_beta(p_star, a_bk)
    norm_bk = norm2(bk)
    return TheoremBounds(
        kind="theorem",
        lambda_max_P=float(ev_p[-1]), lambda_min_P=float(ev_p[0]),
        lambda_max_Pstar=float(ev_ps[-1]), lambda_min_Pstar=float(ev_ps[0]),
        lambda_c=lam_c, kappa=kap, rho=float(rho), tau=float(tau), gamma0=g0, gamma=float(gamma),
        d0=float(d_0), varpi=varpi(ev_p[-1]), L0=l_0, L0_ceil=int(np.ceil(l_0)),
        chi_0=float(chi(0, ev_p[-1], ev_p[0], n_sensors, sc.q_x, gamma, d_0)), chi_inf=chi_inf,
        R_Tu=initial_tracking_radius(sc.A, sc.T_u, sc.q_r, sc.ball_centers[0], sc.q_w),
        lam=lam, beta=beta, norm_BK=norm_bk, q_w=sc.q_w,
        phi_inf=phi_limit(beta, norm_bk, chi_inf, sc.q_w, ev_ps[0], lam),
        phi_inf_printed=float(beta * (norm_bk * chi_inf + sc.q_w) ** 2 / (ev_ps[0] * (1 - lam))),
        n_sensors=n_sensors, q_x=sc.q_x,
    )


def assumption_report(sc: Scenario, tb: TheoremBounds) -> dict:
    """Which assumptions hold (Assumption 2.1 (ii)-(iv), alpha range, (7)), with the numbers behind them."""
    from tasknet.model.graph import alpha_max, is_connected, spectrum

    lambda2, lambda_max = spectrum(sc.laplacian)
    rho_abk = spectral_radius(sc.A + sc.B @ sc.K)
    rho_agc = spectral_radius(sc.A - collective_gain(list(sc.G), list(sc.C)))
    return {
        "A_plus_BK_schur": rho_abk < 1, "A_plus_BK_spectral_radius": rho_abk,
        "A_minus_GC_schur": rho_agc < 1, "A_minus_GC_spectral_radius": rho_agc,
        "graph_connected": is_connected(sc.adjacency),
        "alpha_in_range": bool(0 < sc.alpha < alpha_max(sc.laplacian)), "alpha_max": alpha_max(sc.laplacian),
        "condition_8": condition_8_holds(tb.rho, tb.tau, tb.lambda_max_P), "gamma_ge_gamma0": tb.gamma >= tb.gamma0,
        "L_ge_L0": sc.L >= tb.L0_ceil, "L": sc.L, "L0_ceil": tb.L0_ceil,
        "error_map_radius": error_map_radii(sc),
    }


def stage_reach(sc: Scenario, tb: TheoremBounds) -> list[dict]:
    """Whether f(t) <= R_{eta+1} is possible in each stage when every earlier stage timed out.

    chi(t) falls monotonically, so the chi branch needs chi(t) < R_{eta+1} by the
    stage's timeout tick; the phi branch needs phi(t) < R_{eta+1}, and phi(t) >=
    its noise floor sqrt(beta (||BK|| chi(t) + q_w)^2 / lambda_min(P_*)) at every t.
    """
    out, start = [], sc.T_u
    for k, length in enumerate(sc.stage_lengths):
        timeout_tick = start + int(length) - 1
        chi_end = float(tb.chi(timeout_tick))
        phi_floor = float(np.sqrt(tb.beta * tb.phi_increment(chi_end) / tb.lambda_min_Pstar))
        radius = float(sc.ball_radii[k + 1])
        out.append({"stage": k, "target_ball": k + 1, "target_radius": radius, "timeout_tick": timeout_tick,
                    "chi_at_timeout": chi_end, "phi_floor": phi_floor,
                    "event_possible": bool(chi_end < radius or phi_floor < radius)})
        start = timeout_tick + 1
    return out


def error_map(sc: Scenario, s: int, rounds: int | None = None) -> np.ndarray:
    """The linear map of the stacked estimation errors e = (e_1..e_N) over one tick, sensor s as s(t).

    From Algorithm 2 and system (1): e_i <- (A + BK - G_i C_i) e_i - BK e_s (+ noise),
    then L consensus rounds: e(t+1) = (W (x) I_n) A_s e(t), W = (I - alpha L)^L.
    Its spectral radius decides whether the errors converge at this L.
    """
    n, n_sensors = sc.n, sc.n_sensors
    rounds = sc.L if rounds is None else rounds
    mixing = np.kron(np.linalg.matrix_power(np.eye(n_sensors) - sc.alpha * sc.laplacian, rounds), np.eye(n))
    bk = sc.B @ sc.K
    local = block_diag(*[sc.A + bk - g @ c for g, c in zip(sc.G, sc.C)])
    local[:, s * n:(s + 1) * n] -= np.tile(bk, (n_sensors, 1))
    return mixing @ local


ARNOLDI_FROM = 600   # error_map_radius: past this many states (N n) Arnoldi on the operator beats dense eig


def error_map_radius(sc: Scenario, s: int) -> float:
    """Spectral radius of error_map(sc, s); for large N by Arnoldi on the map as an operator.

    Applying the map costs N small products and L sparse consensus rounds, against an (Nn)^3 dense
    eigenproblem (N = 1000: ~1.5 s each); if ARPACK does not converge, the dense form decides."""
    n, n_sensors = sc.n, sc.n_sensors
    if n * n_sensors <= ARNOLDI_FROM:
        return spectral_radius(error_map(sc, s))
    from scipy.sparse import csr_matrix
    from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs

    bk = sc.B @ sc.K
    local = np.stack([sc.A + bk - g @ c for g, c in zip(sc.G, sc.C)])   # (N, n, n)
    step = csr_matrix(np.eye(n_sensors) - sc.alpha * sc.laplacian)

    def apply(x: np.ndarray) -> np.ndarray:
        e = np.asarray(x).reshape(n_sensors, n)
        y = np.einsum("ijk,ik->ij", local, e) - e[s] @ bk.T
        for _ in range(sc.L):
            y = step @ y
        return y.ravel()

    size = n * n_sensors
    try:
        top = eigs(LinearOperator((size, size), matvec=apply, dtype=float), k=1, which="LM", tol=1e-12,
                   maxiter=20 * size, return_eigenvectors=False)
        return float(np.abs(top).max())
    except ArpackNoConvergence:
        return spectral_radius(error_map(sc, s))


def error_map_radii(sc: Scenario, sensors: np.ndarray | None = None) -> dict[int, float]:
    """Spectral radius of error_map per sensor (1-based keys), by default for the scheduled ones."""
    chosen = np.unique(sc.schedule) if sensors is None else sensors
    return {int(s) + 1: error_map_radius(sc, int(s)) for s in chosen}
