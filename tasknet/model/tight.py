"""A tight bound on the same errors as eq. (6), just as sound under Assumption 2.1 (`bounds.kind = "tight"`).

The error dynamics of Algorithm 2 and system (1) are linear and do not depend on
r(t) or u_r(t).  With e_i = xhat_i - x stacked as e = (e_1..e_N) and z = x - r,
one tick is (derivation: docs/interpretations.md, I20)

    e(t+1) = W (A_s e(t) + Gbar v(t)) - 1 (x) w(t),       W = (I - alpha L)^L (x) I_n
    z(t+1) = A_z z(t) + BK_on E_s e(t) + w(t) + d(t),     d(t) = A r(t) + B u_ff(t) - r(t+1)

with A_s = diag(A + BK - G_i C_i) - 1 (x) BK E_s from T_u on (diag(A - G_i C_i)
before), A_z = A + BK from T_u on (A before), u_ff = u_r from T_u on (0 before).
So xi = (e, z) obeys xi(t+1) = M(t) xi(t) + N (w(t), v(t)) + (0, d(t)), and M(t)
only changes at T_u, at switches and at failovers.  For y = E xi(t):

    ||y(t)|| <= ||E xi_det(t)|| + sum over noise groups g of q_g ||E Phi(t, k_g + 1) N_g||

the sum of induced norms of the maps from e(0) (radius q_x), z(0) (q_r), each
w(k) (q_w) and each v_i(k) (q_v); in any one direction the bound is attained by
aligned noise (worst_case_noise).  chi_tight(t) takes E = E_{s(t)} (the e block
of s(t)), phi_tight(t) the z block.  The bound is computed per segment of
constant M: at its start the maps of every earlier noise group are stacked
(`X`, D x groups x width), and within it the groups of the segment itself are
summed incrementally.  Segments are cached by history, so Monte Carlo runs with
the same switch ticks share them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tasknet.model.bounds import block_diag
from tasknet.model.noise import RunNoise
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario

CHUNK = 16          # ticks of a segment evaluated per batch
SAFETY = 1 + 1e-9   # rounding of the norms


def max_eig_sym(g: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of symmetric PSD matrices (..., n, n); closed forms for n <= 3."""
    n = g.shape[-1]
    if n == 1:
        return g[..., 0, 0]
    if n == 2:
        a, b, c = g[..., 0, 0], g[..., 0, 1], g[..., 1, 1]
        return 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
    if n == 3:
        q = np.trace(g, axis1=-2, axis2=-1) / 3.0
        p1 = g[..., 0, 1] ** 2 + g[..., 0, 2] ** 2 + g[..., 1, 2] ** 2
        p2 = (g[..., 0, 0] - q) ** 2 + (g[..., 1, 1] - q) ** 2 + (g[..., 2, 2] - q) ** 2 + 2 * p1
        p = np.sqrt(p2 / 6.0)
        safe = np.where(p > 0, p, 1.0)
        b = (g - q[..., None, None] * np.eye(3)) / safe[..., None, None]
        r = np.clip(np.linalg.det(b) / 2.0, -1.0, 1.0)
        return np.where(p > 0, q + 2.0 * p * np.cos(np.arccos(r) / 3.0), q)
    return np.linalg.eigvalsh(g)[..., -1]


def block_norms(y: np.ndarray) -> np.ndarray:
    """Spectral norms of the blocks y[..., :, :, g] (rows x width) -> (..., groups)."""
    n, width = y.shape[-3], y.shape[-2]
    if width == 1 or n == 1:   # vectors: the Euclidean norm
        return np.sqrt(np.square(y).sum(axis=(-3, -2)))
    gram = np.empty(y.shape[:-3] + (y.shape[-1], n, n))
    for r in range(n):
        for c in range(r, n):
            gram[..., r, c] = gram[..., c, r] = np.einsum("...kg,...kg->...g", y[..., r, :, :], y[..., c, :, :])
    return np.sqrt(np.maximum(max_eig_sym(gram), 0.0))


@dataclass
class Family:
    """Noise groups of one width: maps X (D, width, groups), radii q (groups,), labels (groups, 2).

    label = (tick, source): tick -1 for the initial groups; source -2 e(0), -1 z(0), 0 w(tick), i+1 v_i(tick).
    """

    X: np.ndarray
    q: np.ndarray
    labels: np.ndarray

    def mapped(self, m: np.ndarray) -> Family:
        d = self.X.shape[0]
        return Family((m @ self.X.reshape(d, -1)).reshape(self.X.shape), self.q, self.labels)

    def contribution(self, rows: np.ndarray) -> np.ndarray:
        """sum_g q_g ||P X_g|| for each P in rows (..., 2, n, D) -> (..., 2)."""
        d, width, groups = self.X.shape
        y = (rows.reshape(-1, d) @ self.X.reshape(d, -1)).reshape(rows.shape[:-1] + (width, groups))
        return block_norms(y) @ self.q


def _concat(families: list[dict[int, Family]]) -> dict[int, Family]:
    """Join the groups of several family sets, width by width, in order (one copy per width)."""
    parts: dict[int, list[Family]] = {}
    for fams in families:
        for width, f in fams.items():
            parts.setdefault(width, []).append(f)
    return {w: Family(np.concatenate([f.X for f in fs], axis=2), np.concatenate([f.q for f in fs]),
                      np.concatenate([f.labels for f in fs])) for w, fs in parts.items()}


def _with_tick(fams: dict[int, Family], tick: int) -> dict[int, Family]:
    return {w: Family(f.X, f.q, np.column_stack([np.full(len(f.q), tick), f.labels[:, 1]])) for w, f in fams.items()}


@dataclass
class ErrorSystem:
    """The scenario's pieces of xi(t+1) = M xi(t) + N noise: D = N n + n states."""

    sc: Scenario
    n: int
    n_sensors: int
    noise: dict[int, Family]       # one tick's groups N, by width: w(k) (width n), v_i(k) (width M_i)
    initial: dict[int, Family]     # e(0) = 1 (x) eps (q_x, equal initial estimates: I20), z(0) (q_r)
    mixing: np.ndarray             # W (x) I_n
    _maps: dict = field(default_factory=dict)

    @classmethod
    def build(cls, sc: Scenario) -> ErrorSystem:
        n, N = sc.n, sc.n_sensors
        D = N * n + n
        mixing = np.kron(np.linalg.matrix_power(np.eye(N) - sc.alpha * sc.laplacian, sc.L), np.eye(n))
        w = np.zeros((D, n, 1))
        w[: N * n, :, 0] = -np.tile(np.eye(n), (N, 1))     # -1 (x) w(t) in e ...
        w[N * n:, :, 0] = np.eye(n)                         # ... and + w(t) in z
        parts = [{n: Family(w, np.array([sc.q_w]), np.array([[0, 0]]))}]
        for i, g in enumerate(sc.G):                        # W Gbar v(t), sensor by sensor
            col = np.zeros((N * n, g.shape[1]))
            col[i * n:(i + 1) * n] = g
            x = np.zeros((D, g.shape[1], 1))
            x[: N * n, :, 0] = mixing @ col
            parts.append({g.shape[1]: Family(x, np.array([sc.q_v]), np.array([[0, i + 1]]))})
        init = np.zeros((D, n, 2))
        init[: N * n, :, 0] = np.tile(np.eye(n), (N, 1))
        init[N * n:, :, 1] = np.eye(n)
        initial = {n: Family(init, np.array([sc.q_x, sc.q_r]), np.array([[-1, -2], [-1, -1]]))}
        return cls(sc, n, N, _concat(parts), initial, mixing)

    @property
    def dim(self) -> int:
        return self.n_sensors * self.n + self.n

    def transition(self, s: int, control_on: bool) -> np.ndarray:
        """M for sensor s as s(t) (0-based), with control on or off."""
        key = (int(s), bool(control_on))
        if key not in self._maps:
            sc, n, N = self.sc, self.n, self.n_sensors
            bk = sc.B @ sc.K if control_on else np.zeros((n, n))
            local = block_diag(*[sc.A + bk - g @ c for g, c in zip(sc.G, sc.C)])
            local[:, s * n:(s + 1) * n] -= np.tile(bk, (N, 1))
            m = np.zeros((self.dim, self.dim))
            m[: N * n, : N * n] = self.mixing @ local
            m[N * n:, s * n:(s + 1) * n] = bk
            m[N * n:, N * n:] = sc.A + bk
            self._maps[key] = m
        return self._maps[key]

    def selectors(self, s: int) -> np.ndarray:
        """(2, n, D): rows picking e_s (chi) and z (phi)."""
        n, N = self.n, self.n_sensors
        e = np.zeros((2, n, self.dim))
        e[0, :, s * n:(s + 1) * n] = np.eye(n)
        e[1, :, N * n:] = np.eye(n)
        return e


class Segment:
    """Ticks start.. with one M (sensor s, control on/off, one reference stage): chi_tight, phi_tight."""

    def __init__(self, system: ErrorSystem, table: ReferenceTable, start: int, s: int, eta: int, t_eta: int,
                 parent: Segment | None = None) -> None:
        sc = system.sc
        self.system, self.table = system, table
        self.start, self.s, self.eta, self.t_eta = start, int(s), int(eta), int(t_eta)
        self.control_on = start >= sc.T_u
        self.M = system.transition(s, self.control_on)
        self.E = system.selectors(s)
        if parent is None:     # e(0) and z(0) are all noise: ||e_i(0)|| <= q_x, ||x(0) - r(1)|| <= q_r
            self.pre, self.xi_det = system.initial, np.zeros(system.dim)
        else:
            self.pre, self.xi_det = parent.state_at(start, self.reference(start))
        self._power = np.eye(system.dim)            # M^j for the next j to evaluate
        self._inseg = np.zeros(2)                   # sum_{i<j} a(i): the segment's own noise so far
        self._own = system.noise                    # M^i N for the next i
        self._own_maps: list[dict[int, Family]] = []  # M^i N, i = 0.. (for the next segment)
        self._det = [self.xi_det]                   # xi_det(start + j)
        self._rows: list[np.ndarray] = []           # E M^j (2, n, D): what the earlier groups reach tick j by
        self._inseg_at: list[np.ndarray] = []       # the segment's own noise at tick j (2,)
        self._values: dict[int, np.ndarray] = {}    # (chi, phi) at start + j, evaluated on demand

    def reference(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(r(t), u_ff(t)) of this segment's stage."""
        r, u = self.table.lookup(np.array([self.eta]), t, np.array([self.t_eta]))
        return r[0], (u[0] if t >= self.system.sc.T_u else np.zeros_like(u[0]))

    def bound(self, t: int) -> tuple[float, float]:
        """(chi_tight(t), phi_tight(t)), evaluating the segment up to t if needed.

        The earlier groups' part (the costly one: every noise group before the segment) is evaluated
        for CHUNK ticks at once when the ticks are asked in order (the center), else for t alone
        (`tasknet bounds` asks for a few ticks)."""
        j = t - self.start
        if j not in self._values:
            block = range(j, j + CHUNK) if j - 1 in self._values or j == 0 else range(j, j + 1)
            self._advance(block[-1] + 1)
            self._evaluate(list(block))
        chi, phi = self._values[j]
        return float(chi), float(phi)

    def _advance(self, ticks: int) -> None:
        """The per-tick state (rows, the segment's own noise, xi_det) for ticks 0..ticks-1 of the segment."""
        sys_, sc, n = self.system, self.system.sc, self.system.n
        while len(self._rows) < ticks:
            j = len(self._rows)
            self._rows.append(self.E @ self._power)
            if j >= len(self._det):
                r_t, u_t = self.reference(self.start + j - 1)
                d = np.zeros(sys_.dim)
                d[-n:] = sc.A @ r_t + sc.B @ u_t - self.reference(self.start + j)[0]
                self._det.append(self.M @ self._det[j - 1] + d)
            self._inseg_at.append(self._inseg.copy())
            # the segment's own noise: the groups of tick start + i reach tick start + j through M^(j-1-i)
            self._own_maps.append(self._own)
            self._inseg = self._inseg + sum(f.contribution(self.E) for f in self._own.values())
            self._own = {w: f.mapped(self.M) for w, f in self._own.items()}
            self._power = self.M @ self._power

    def _evaluate(self, js: list[int]) -> None:
        n = self.system.n
        p = np.stack([self._rows[j] for j in js])                 # (J, 2, n, D)
        pre = sum(f.contribution(p) for f in self.pre.values())   # (J, 2)
        for k, j in enumerate(js):
            det_norm = np.array([0.0, np.linalg.norm(self._det[j][-n:])])
            self._values[j] = (pre[k] + self._inseg_at[j]) * SAFETY + det_norm

    def state_at(self, t: int, next_reference: tuple[np.ndarray, np.ndarray]) -> tuple[dict[int, Family],
                                                                                           np.ndarray]:
        """(every earlier noise group's map to tick t, xi_det(t)) where the next segment begins at t."""
        sys_, sc, n = self.system, self.system.sc, self.system.n
        j = t - self.start
        self._advance(j)
        power = np.linalg.matrix_power(self.M, j)
        carried = {w: f.mapped(power) for w, f in self.pre.items()}
        own = [_with_tick(self._own_maps[j - 1 - i], self.start + i) for i in range(j)]   # oldest first
        r_prev, u_prev = self.reference(t - 1)
        d = np.zeros(sys_.dim)
        d[-n:] = sc.A @ r_prev + sc.B @ u_prev - next_reference[0]
        return _concat([carried] + own), self.M @ self._det[j - 1] + d


class TightBound:
    """chi_tight and phi_tight along each run's own history of segments (cached across runs)."""

    def __init__(self, sc: Scenario, table: ReferenceTable | None = None) -> None:
        self.sc = sc
        self.system = ErrorSystem.build(sc)
        self.table = table or ReferenceTable.build(sc.references, sc.A, sc.B)
        self._cache: dict[tuple, Segment] = {}

    def segment(self, history: tuple[tuple[int, int, int, int], ...]) -> Segment:
        """The segment at the end of `history` = ((start, s, eta, t_eta), ...), built on its parents."""
        if history not in self._cache:
            parent = self.segment(history[:-1]) if len(history) > 1 else None
            start, s, eta, t_eta = history[-1]
            self._cache[history] = Segment(self.system, self.table, start, s, eta, t_eta, parent)
        return self._cache[history]


def worst_case_noise(sc: Scenario, history: tuple[tuple[int, int, int, int], ...], t_star: int,
                     direction: np.ndarray, tb: TightBound | None = None, sensor: int | None = None
                     ) -> tuple[RunNoise, float]:
    """The noise that maximises <direction, e_i(t*)> along `history`, within Assumption 2.1 (i).

    i = sensor (0-based), by default s(t*).

    For a linear map each group's worst input is q_g T_g^T d / ||T_g^T d||, T_g = E Phi(t*, k_g+1) N_g, and
    the maximum is sum_g q_g ||T_g^T d||.  Returns the noise (x(0) = xhat(0) - eps for e(0) = 1 (x) eps;
    w, v zero after t*) and that maximum.
    """
    tb = tb or TightBound(sc)
    system, n, N = tb.system, sc.n, sc.n_sensors
    seg = tb.segment(tuple(h for h in history if h[0] <= t_star))
    fams = seg.pre if t_star == seg.start else seg.state_at(t_star, seg.reference(t_star))[0]
    rows = system.selectors(seg.s if sensor is None else sensor)[0]   # (n, D)
    m_max = int(max(c.shape[0] for c in sc.C))
    x0 = np.array(sc.initial_estimate, dtype=float)
    w, v = np.zeros((sc.horizon, n)), np.zeros((sc.horizon, N, m_max))
    best = 0.0
    for fam in fams.values():
        g = np.einsum("r,rd,dkg->gk", direction, rows, fam.X)      # T_g^T d per group
        norms = np.linalg.norm(g, axis=1)
        best += float(norms @ fam.q)
        unit = g / np.where(norms > 0, norms, 1.0)[:, None] * fam.q[:, None]
        for (tick, source), u in zip(fam.labels, unit):
            if source == -2:
                x0 = x0 - u[:n]
            elif source == 0:
                w[tick] = u[:n]
            elif source > 0:
                v[tick, source - 1, : len(u)] = u
    return RunNoise(x0=x0, w=w, v=v), best


def timeout_history(sc: Scenario) -> tuple[tuple[int, int, int, int], ...]:
    """The segments of a run in which every stage ends by timeout (no event): T_u, then each stage start."""
    hist = [(0, int(sc.schedule[0]), 0, sc.T_u)]
    if sc.T_u > 0:
        hist.append((sc.T_u, int(sc.schedule[0]), 0, sc.T_u))
    start = sc.T_u
    for k, length in enumerate(sc.stage_lengths[:-1]):
        start += int(length)
        hist.append((start, int(sc.schedule[k + 1]), k + 1, start))
    return tuple(hist)


def bounds_along(tb: TightBound, history: tuple[tuple[int, int, int, int], ...], ticks: np.ndarray
                 ) -> np.ndarray:
    """(chi_tight, phi_tight) at the given ticks along a history: (len(ticks), 2)."""
    out = []
    for t in ticks:
        seg = tb.segment(tuple(h for h in history if h[0] <= t))
        out.append(seg.bound(int(t)))
    return np.array(out)
