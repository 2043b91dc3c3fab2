"""The error map of the network a run actually had, and the bounds chi, phi sound for it (I24).

model/tight.py bounds the errors of Algorithm 2 on the nominal consensus matrix.  Under faults a
sensor sums only the iterates that came, predicts without correction when y_i(t) did not come,
steps on a stale tick(t), or is reseeded when it rejoins, and the center may read a backup or
predict open loop: the error then runs through other, time-varying maps.  With the state

    xi(k) = (e_1(k), ..., e_N(k), c(k), z(k)),   e_i = xhat_i - x,  c = xhat_c - x,  z = x - r_c

(c the error of the estimate the center used at k, r_c the center's reference) one tick is

    ẽ_i = (A + BK - m_i G_i C_i) e_i - BK c + m_i G_i v_i + B delta_i - w        local update of sensor i
    e(k+1) = W(k) ẽ                        W(k) = prod_l (I - alpha L_{k,l}): the rounds as summed
    z(k+1) = (A + BK) z + BK c + w + d(k) - B du(k)
    c(k+1) = e_j(k+1)                      the center read sensor j's final of tick k+1
           = A c(k) + B du(k) - w(k)       ... or predicted open loop from its last estimate

with L_{k,l} built row by row from the neighbours each sensor summed in round l (directed where a
loss was one-way), m_i = 1 if y_i(k) was used, delta_i = K (r_c - r_i) + u_{r,i} - u_{r,c} + du the
known cost of a stale tick(k) or a held u (du = u_c - u_applied), d(k) = A r_c(k) + B u_r,c(k) -
r_c(k+1) the reference's jumps.  A rejoiner's row is the mean over the neighbours whose round-0
iterates seeded it (a convex combination), or -z + (xhat(0) - r_c): seeded from the initial estimate.
BK, u_r and delta are zero before T_u.  Fault-free this is model/tight.py's map (c a copy of e_s).

For y = E xi(t) (E picks c: chi; z: phi), with xi_det the deterministic part,

    ||y(t)|| <= ||E xi_det(t)|| + q_x ||E Phi(t,0) X_e0|| + q_r ||E Phi(t,0) X_z0||
                + sum_{k<t} [ q_w ||R(k+1) N_w|| + q_v sum_i ||R(k+1) N_{v,i}(k)|| ],   R(k) = E Phi(t, k)

attained in any one direction by aligned noise.  `exact_bounds` evaluates it for every tick by one
backward sweep batched over the targets; `WindowedBound` is the center's online form: exact back to
an anchor a (every H ticks) and a sound tail ||E Phi(t, a)||_2 beta_a, with beta_a a bound on the
noise-driven part of ||xi(a)|| carried from anchor to anchor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tasknet.model.graph import neighbours
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario
from tasknet.model.tight import SAFETY, block_norms

CHAIN = -1     # a center source: predicted open loop from the estimate of the tick before
ANCHOR_TICKS = 200   # WindowedBound's anchor spacing H (with MIN_LAG: 1.00-1.03x the exact bound, fault-free and cut)
MIN_LAG = 100  # ... and the fewest ticks between a target and its anchor: just after one the tail costs most


@dataclass(frozen=True)
class Step:
    """What sensor i did in step k, xhat_i(k) -> xhat_i(k+1), where it was not Algorithm 2 on the whole graph.

    summed: per round l = 1..L, the neighbours (0-based) whose iterate it summed; () every round nominal
    y: y_i(k) used (False: predicted without correction)
    tick: (eta, t_eta) it stepped on, when not the center's decision valid at k (a stale or guessed tick)
    seed: xhat_i(k+1) seeded when it rejoined: the mean of these sensors' round-0 iterates, or "initial"
    running: False where it did not compute the step at all (dead, paused, resynchronising)
    """

    summed: tuple[tuple[int, ...], ...] = ()
    y: bool = True
    tick: tuple[int, int] | None = None
    seed: tuple[int, ...] | str | None = None
    running: bool = True

    @property
    def nominal(self) -> bool:
        return not self.summed and self.y and self.tick is None and self.seed is None and self.running

    def mixing_key(self) -> tuple:
        return (self.summed, self.y, self.seed, self.running)


NOMINAL = Step()

# A step's structure as the records and the reports carry it (agents/, center/certificate.py, deploy/results/
# certify.py): sensor ids 1-based, P the neighbours summed per round, m false where y_i(k) was not used, tk the
# stale (eta, t_eta) stepped on, seed the neighbours whose round-0 iterates seeded it (or "initial").  One form,
# written and read here only.


def step_record(step: Step) -> dict:
    """The record of a step where it was not Algorithm 2's on the whole graph (nominal: {})."""
    row: dict = {}
    if step.summed:
        row["P"] = [[j + 1 for j in p] for p in step.summed]
    if not step.y:
        row["m"] = False
    if step.tick is not None:
        row["tk"] = list(step.tick)
    return row


def step_of(record: dict, rounds: int | None = None) -> Step:
    """A step's structure from its record, its seed aside (`seeded_of`); `rounds`: P kept only with one entry
    per round (a report's)."""
    summed = tuple(tuple(int(j) - 1 for j in p) for p in record.get("P") or ())
    tick = record.get("tk")
    return Step(summed=summed if rounds is None or len(summed) == rounds else (), y=bool(record.get("m", True)),
                tick=tuple(tick) if tick else None)


def seeded_of(record: dict) -> Step | None:
    """The seed a record names as a Step (a rejoiner's, I32), None if none ("own" and "skip" are predictions)."""
    seed = record.get("seed")
    if seed is None or seed in ("own", "skip"):
        return None
    return Step(seed="initial" if seed == "initial" else tuple(int(j) - 1 for j in seed))


@dataclass
class CenterTick:
    """The center at tick k: the decision valid at k, where its estimate came from, u(k) sent and applied.

    source = (j, t'): xhat_c(k) rests on sensor j's (0-based) final estimate of tick t', predicted open
    loop through u(t'), ..., u(k-1) when t' < k.
    """

    eta: int
    t_eta: int
    source: tuple[int, int]
    u: np.ndarray
    u_applied: np.ndarray


@dataclass
class Realised:
    """A run's realised network: each sensor's non-nominal steps and the center's ticks 0..T-1."""

    steps: dict[tuple[int, int], Step] = field(default_factory=dict)    # (k, i) -> Step, deviations only
    center: list[CenterTick] = field(default_factory=list)

    @property
    def ticks(self) -> int:
        return len(self.center)

    def step(self, k: int, i: int) -> Step:
        return self.steps.get((k, i), NOMINAL)

    def deviations_at(self, k: int) -> tuple[tuple[int, Step], ...]:
        return self._by_tick().get(k, ())

    def _by_tick(self) -> dict[int, tuple[tuple[int, Step], ...]]:
        cached = getattr(self, "_index", None)
        if cached is None or cached[0] != len(self.steps):
            index: dict[int, list[tuple[int, Step]]] = {}
            for (k, i), st in sorted(self.steps.items()):
                if not st.nominal:
                    index.setdefault(k, []).append((i, st))
            cached = (len(self.steps), {k: tuple(v) for k, v in index.items()})
            self._index = cached
        return cached[1]

    @property
    def faulted(self) -> bool:
        """Anything but Algorithm 2 on the whole graph with the center reading s(t) fresh and u applied."""
        if any(not st.nominal for st in self.steps.values()):
            return True
        return any(c.source[1] != k or not np.array_equal(c.u, c.u_applied) for k, c in enumerate(self.center))


def timeout_decisions(sc: Scenario, ticks: int) -> list[tuple[int, int, int]]:
    """(eta, t_eta, s) per tick (s 0-based) of a run whose every stage ends by timeout."""
    out, eta, t_eta = [], 0, sc.T_u
    for k in range(ticks):
        out.append((eta, t_eta, int(sc.schedule[min(eta, sc.n_stages - 1)])))
        if eta < sc.n_stages and k == t_eta + sc.stage_lengths[eta] - 1:
            eta, t_eta = eta + 1, k + 1
    return out


def nominal_realised(sc: Scenario, decisions: list[tuple[int, int, int]], u: np.ndarray) -> Realised:
    """A fault-free run: (eta, t_eta, s) per tick (s 0-based) and u(t) sent and applied."""
    return Realised({}, [CenterTick(eta, t_eta, (s, k), u[k], u[k]) for k, (eta, t_eta, s) in enumerate(decisions)])


class ErrorModel:
    """The scenario's pieces of the realised map: per-tick matrices M(k), N_v(k), N_w, b(k), cached by structure."""

    def __init__(self, sc: Scenario, table: ReferenceTable | None = None) -> None:
        self.sc = sc
        self.n, self.N = sc.n, sc.n_sensors
        self.D = (self.N + 2) * self.n
        self.table = table or ReferenceTable.build(sc.references, sc.A, sc.B)
        self.nbrs = [tuple(int(j) for j in row) for row in neighbours(sc.adjacency)]
        self.dims = [int(g.shape[1]) for g in sc.G]
        self.v_cols = np.concatenate([[0], np.cumsum(self.dims)]).astype(int)
        self.bk = sc.B @ sc.K
        n, N = self.n, self.N
        self.c_at, self.z_at = N * n, (N + 1) * n
        nw = np.zeros((self.D, n))
        nw[: self.z_at] = -np.tile(np.eye(n), (N + 1, 1))   # every e_i and c: -w ...
        nw[self.z_at:] = np.eye(n)                           # ... z: +w
        self.NW = nw
        x_e0 = np.zeros((self.D, n))
        x_e0[: self.z_at] = np.tile(np.eye(n), (N + 1, 1))   # e(0) = 1 (x) eps, and c(0) = eps (I20)
        x_z0 = np.zeros((self.D, n))
        x_z0[self.z_at:] = np.eye(n)
        self.X_e0, self.X_z0 = x_e0, x_z0
        self._cache: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        cols = int(self.v_cols[-1])   # (about 256 MB of structures: 4096 at N = 30, 44 at N = 300)
        self._cache_max = max(16, min(4096, int(256e6 // (8 * (self.D * (self.D + cols) + self.N * self.N)))))

    # -------------------------------------------------------------- one tick

    def mixing(self, devs: tuple[tuple[int, Step], ...]) -> tuple[np.ndarray, tuple[int, ...]]:
        """W(k) = prod_l (I - alpha L_{k,l}) as realised (N x N), and the sensors seeded from the initial estimate."""
        sc, N = self.sc, self.N
        rounds = max(sc.L, 1)
        total = np.eye(N)
        special = {i: st for i, st in devs if st.summed or st.seed is not None or not st.running}
        initial = tuple(i for i, st in special.items() if st.seed == "initial")
        for l in range(rounds if sc.L else 0):
            w = np.eye(N) - sc.alpha * sc.laplacian if not special else self._nominal_round()
            if special:
                for i, st in special.items():
                    w[i] = 0.0
                    if st.seed is not None or not st.running:
                        if isinstance(st.seed, tuple) and l == 0:
                            w[i, list(st.seed)] = 1.0 / len(st.seed)
                        else:
                            w[i, i] = 1.0   # (rounds after a seed's, a sensor not running: kept as is)
                        continue
                    got = st.summed[l] if l < len(st.summed) else self.nbrs[i]
                    w[i, i] = 1.0 - len(got) * sc.alpha
                    if got:
                        w[i, list(got)] = sc.alpha
            total = w @ total
        if not sc.L:   # L = 0: no consensus; a mean seed still averages the round-0 iterates
            for i, st in special.items():
                if isinstance(st.seed, tuple):
                    total[i] = 0.0
                    total[i, list(st.seed)] = 1.0 / len(st.seed)
        for i in initial:
            total[i] = 0.0
        return total, initial

    def _nominal_round(self) -> np.ndarray:
        return np.eye(self.N) - self.sc.alpha * self.sc.laplacian

    def matrices(self, k: int, realised: Realised) -> tuple[np.ndarray, np.ndarray, tuple]:
        """(M(k), N_v(k), key): xi(k) -> xi(k+1) and the map of v(k), for the realised structure of tick k."""
        key = self.key(k, realised)
        M, NV, _ = self.by_key(key)
        return M, NV, key

    def key(self, k: int, realised: Realised) -> tuple:
        """What M(k) and N_v(k) depend on: the rounds as summed, the y not used, control on, the center's source."""
        devs = realised.deviations_at(k)
        nxt = realised.center[k + 1].source if k + 1 < realised.ticks else (None, k + 1)
        kind = ("fresh", nxt[0]) if nxt[1] == k + 1 else ("chain",) if nxt[0] == CHAIN else ("reseed",)
        return (tuple((i, st.mixing_key()) for i, st in devs if st.mixing_key() != NOMINAL.mixing_key()),
                tuple(i for i, st in devs if not st.y or not st.running), k >= self.sc.T_u, kind)

    def by_key(self, key: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, N_v, W) of a structure, built once and kept while the cache's memory allows (the oldest go first)."""
        hit = self._cache.get(key)
        if hit is None:
            mixing, y_off, on, kind = key
            devs = tuple((i, Step(summed=m[0], y=m[1], seed=m[2], running=m[3])) for i, m in mixing)
            hit = self._build(devs, y_off, on, kind)
            if len(self._cache) >= self._cache_max:
                del self._cache[next(iter(self._cache))]
            self._cache[key] = hit
        return hit

    def _build(self, devs, y_off, on, kind) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sc, n, N, D = self.sc, self.n, self.N, self.D
        w_tot, initial = self.mixing(devs)
        bk = self.bk if on else np.zeros((n, n))
        used = np.ones(N, dtype=bool)
        used[list(y_off)] = False
        F = np.stack([sc.A + bk - (sc.G[j] @ sc.C[j] if used[j] else 0.0) for j in range(N)])   # (N, n, n)
        M = np.zeros((D, D))
        M[: N * n, : N * n] = (w_tot[:, :, None, None] * F[None]).transpose(0, 2, 1, 3).reshape(N * n, N * n)
        M[: N * n, self.c_at: self.z_at] = -np.tile(bk, (N, 1))
        M[self.z_at:, self.c_at: self.z_at] = bk
        M[self.z_at:, self.z_at:] = sc.A + bk
        NV = np.zeros((D, int(self.v_cols[-1])))
        for j in range(N):
            if used[j]:
                cols = slice(self.v_cols[j], self.v_cols[j + 1])
                NV[: N * n, cols] = np.kron(w_tot[:, j:j + 1], sc.G[j])
        for i in initial:   # e_i(k+1) = xhat(0) - r_c(k+1) - z(k+1)
            rows = slice(i * n, (i + 1) * n)
            M[rows] = -M[self.z_at:]
            NV[rows] = 0.0
        if kind[0] == "fresh":
            j = kind[1]
            M[self.c_at: self.z_at] = M[j * n:(j + 1) * n]
            NV[self.c_at: self.z_at] = NV[j * n:(j + 1) * n]
        elif kind[0] == "chain":
            M[self.c_at: self.z_at, self.c_at: self.z_at] = sc.A
        M.flags.writeable = NV.flags.writeable = False
        return M, NV, w_tot

    def mixing_of(self, key: tuple) -> np.ndarray:
        return self.by_key(key)[2]

    def reference(self, c: CenterTick, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(r_c(k), u_ff,c(k)): the center's reference and its feed-forward (zero before T_u)."""
        r, u = self.table.lookup_one(c.eta, k, c.t_eta)
        return r, (u if k >= self.sc.T_u else np.zeros_like(u))

    def deterministic_input(self, k: int, realised: Realised, key: tuple) -> np.ndarray | None:
        """b(k): the known part of xi(k+1) - M(k) xi(k) (stale ticks, held u, reference jumps, initial seeds);
        None where it is zero."""
        sc, n, N = self.sc, self.n, self.N
        ck = realised.center[k]
        if k + 1 >= realised.ticks:
            return None
        c1 = realised.center[k + 1]
        on = k >= sc.T_u
        r_c, u_c = self.reference(ck, k)
        r_next = self.reference(c1, k + 1)[0]
        du = ck.u - ck.u_applied
        b = np.zeros(self.D)
        b[self.z_at:] = sc.A @ r_c + sc.B @ u_c - r_next - sc.B @ du
        local = np.zeros((N, n))
        if on:
            local[:] = sc.B @ du
        for i, st in realised.deviations_at(k):
            if st.tick is not None and on:
                r_i, u_i = self.table.lookup_one(st.tick[0], k, st.tick[1])
                local[i] = sc.B @ (sc.K @ (r_c - r_i) + u_i - u_c + du)
        w_tot = self.mixing_of(key)
        b[: N * n] = (w_tot @ local).reshape(-1)
        for i in (i for i, st in realised.deviations_at(k) if st.seed == "initial"):
            b[i * n:(i + 1) * n] = np.asarray(sc.initial_estimate, dtype=float) - r_next - b[self.z_at:]
        kind = key[3]
        if kind[0] == "fresh":
            b[self.c_at: self.z_at] = b[kind[1] * n:(kind[1] + 1) * n]
        elif kind[0] == "chain":
            b[self.c_at: self.z_at] = sc.B @ du
        return b if np.any(b) else None

    def selectors(self) -> np.ndarray:
        """(2 n, D): the rows of c (chi) and z (phi)."""
        n = self.n
        e = np.zeros((2 * n, self.D))
        e[:n, self.c_at: self.z_at] = np.eye(n)
        e[n:, self.z_at:] = np.eye(n)
        return e


def reseeds(realised: Realised) -> dict[int, tuple[int, int]]:
    """Ticks k whose center estimate was predicted from a late estimate (j, t') with t' < k - 1 (I23)."""
    cached = getattr(realised, "_reseeds", None)
    start = 0 if cached is None else cached[0]
    out = {} if cached is None else cached[1]
    for k in range(start, realised.ticks):
        j, tp = realised.center[k].source
        if tp != k and j != CHAIN:
            out[k] = (j, tp)
    realised._reseeds = (realised.ticks, out)
    return out


# ------------------------------------------------------------------ the deterministic part, forward


def deterministic(model: ErrorModel, realised: Realised) -> np.ndarray:
    """xi_det(k) for every tick: (ticks, D) (Timeline.forward's first column)."""
    line = Timeline(model, realised)
    return np.array([line.det(k) for k in range(realised.ticks)])


# ------------------------------------------------------------------ the backward sweep


def _carry_back(r: np.ndarray, model: ErrorModel, k: int, late: dict, pend: dict, pend_w: dict) -> None:
    """c(k+1) was predicted from a late estimate (j, t') (I23): move the rows' coefficient on c(k+1) to e_j(t')
    and to each w(t'..k), pending until the sweep reaches those ticks (c(k+1) = A^(k+1-t') e_j(t') + ...)."""
    j, tp = late[k + 1]
    coef = r[:, model.c_at: model.z_at].copy()
    r[:, model.c_at: model.z_at] = 0.0
    power = np.eye(model.n)
    for q in range(k, tp - 1, -1):
        pend_w.setdefault(q, []).append(-coef @ power)
        power = power @ model.sc.A
    pend.setdefault(tp, []).append((coef @ power, j))


def _pending_w(cw: np.ndarray, pend_w: dict, k: int) -> np.ndarray:
    """The coefficients on w(k) with what late reseeds added (to the rows that were there when they were met)."""
    for c in pend_w.pop(k, ()):
        cw[: len(c)] += c
    return cw


def _pending_e(r: np.ndarray, pend: dict, k: int, n: int) -> None:
    for c, j in pend.pop(k, ()):
        r[: len(c), j * n:(j + 1) * n] += c


def sweep(model: ErrorModel, realised: Realised, targets: np.ndarray, stop: int) -> tuple[np.ndarray, np.ndarray]:
    """The noise groups of ticks stop..t-1 mapped to each target t: (sum over groups of q_g ||E Phi N_g||
    per target and block (targets, 2), E Phi(t, stop) stacked (targets, 2 n, D)).

    One backward pass over the ticks, every target's rows stacked: R(k) = R(k+1) M(k)."""
    sc, n = model.sc, model.n
    E = model.selectors()
    order = np.argsort(-np.asarray(targets))
    targets = np.asarray(targets)[order]
    acc = np.zeros((len(targets), 2))
    per = E.shape[0]
    buf = np.zeros((len(targets) * per, model.D))    # every target's rows, the active ones a prefix (sorted)
    owners = np.repeat(np.arange(len(targets)), per)
    blocks = owners[::n] * 2 + (np.arange(len(owners))[::n] // n) % 2   # (target, chi or phi) of each n rows
    late = reseeds(realised)
    pending: dict[int, list[tuple[np.ndarray, int]]] = {}   # tick -> (coef, block j): late reseeds met
    pending_w: dict[int, list[np.ndarray]] = {}
    nxt, rows = 0, 0
    top = int(targets[0]) if len(targets) else stop
    v_widths = model.dims
    for k in range(top - 1, stop - 1, -1):
        while nxt < len(targets) and targets[nxt] == k + 1:
            buf[rows:rows + per] = E
            rows, nxt = rows + per, nxt + 1
        if not rows:
            continue
        stack = buf[:rows]
        if k + 1 in late:
            _carry_back(stack, model, k, late, pending, pending_w)
        M, NV, _ = model.matrices(k, realised)
        cw = _pending_w(stack @ model.NW, pending_w, k)
        owner = blocks[: rows // n]
        _accumulate_blocks(acc, owner, cw, [n], sc.q_w, n)
        if NV.shape[1]:
            _accumulate_blocks(acc, owner, stack @ NV, v_widths, sc.q_v, n)
        buf[:rows] = stack @ M
        _pending_e(buf[:rows], pending, k, n)
    while nxt < len(targets):   # targets at `stop` itself: no noise after it
        buf[rows:rows + per] = E
        rows, nxt = rows + per, nxt + 1
    stack = buf
    out_acc = np.zeros_like(acc)
    out_acc[order] = acc
    maps = np.zeros((len(targets), E.shape[0], model.D))
    maps[order] = stack.reshape(len(targets), E.shape[0], model.D)   # (appended in sorted order)
    return out_acc, maps


def _accumulate_blocks(acc: np.ndarray, block_owner: np.ndarray, coef: np.ndarray, widths: list[int], q: float,
                       n: int) -> None:
    """acc.flat[block_owner] += q * sum over column groups (of the given widths) of each n-row block's norm."""
    blocks = coef.reshape(-1, n, coef.shape[1])        # (blocks, n, cols)
    if len(set(widths)) == 1:
        w = widths[0]
        g = blocks.reshape(blocks.shape[0], n, -1, w).transpose(0, 1, 3, 2)   # (blocks, n, w, groups)
        total = block_norms(g).sum(axis=-1)
    else:
        total, start = np.zeros(blocks.shape[0]), 0
        for w in widths:
            total = total + block_norms(blocks[:, :, start:start + w][..., None])[..., 0]
            start += w
    np.add.at(acc.reshape(-1), block_owner, q * total)


def exact_bounds(model: ErrorModel, realised: Realised, ticks: np.ndarray | None = None,
                 det: np.ndarray | None = None) -> np.ndarray:
    """(chi_realised(t), phi_realised(t)) for the given ticks (default all): (len, 2), exact for the run's network."""
    T = realised.ticks
    ticks = np.arange(T) if ticks is None else np.asarray(ticks)
    det = deterministic(model, realised) if det is None else det
    acc, phis = sweep(model, realised, ticks, 0)
    sc, n = model.sc, model.n
    out = np.zeros((len(ticks), 2))
    for idx, t in enumerate(ticks):
        p = phis[idx]
        init = np.array([sc.q_x * _norm_block(p[:n] @ model.X_e0) + sc.q_r * _norm_block(p[:n] @ model.X_z0),
                         sc.q_x * _norm_block(p[n:] @ model.X_e0) + sc.q_r * _norm_block(p[n:] @ model.X_z0)])
        d = det[t]
        out[idx] = (acc[idx] + init) * SAFETY + [np.linalg.norm(d[model.c_at: model.z_at]),
                                                 np.linalg.norm(d[model.z_at:])]
    return out


def _norm_block(m: np.ndarray) -> float:
    """Spectral norm of a small matrix."""
    return float(np.sqrt(max(np.linalg.eigvalsh(m @ m.T)[-1], 0.0))) if m.size else 0.0


def errors_from_noise(model: ErrorModel, realised: Realised, x0: np.ndarray, w: np.ndarray,
                      v: np.ndarray) -> np.ndarray:
    """xi(k) for k = 0..T-1 driven by the given noise (x(0), w, v padded (T, N, M_max)): the recursion itself,
    for checking it against the algorithm (model/replay.py)."""
    sc, n, N = model.sc, model.n, model.N
    T = realised.ticks
    late = reseeds(realised)
    xi = np.zeros((T, model.D))
    r0 = model.reference(realised.center[0], 0)[0]
    eps = np.asarray(sc.initial_estimate, dtype=float) - x0
    xi[0] = model.X_e0 @ eps + model.X_z0 @ (x0 - r0)
    vs = np.concatenate([v[:, i, : model.dims[i]] for i in range(N)], axis=1)   # (T, sum M_i)
    for k in range(T - 1):
        M, NV, key = model.matrices(k, realised)
        nxt = M @ xi[k] + model.NW @ w[k] + NV @ vs[k]
        b = model.deterministic_input(k, realised, key)
        if b is not None:
            nxt = nxt + b
        if k + 1 in late:
            j, tp = late[k + 1]
            c = xi[tp, j * n:(j + 1) * n].copy()
            for q in range(tp, k + 1):
                cq = realised.center[q]
                c = sc.A @ c + sc.B @ (cq.u - cq.u_applied) - w[q]
            nxt[model.c_at: model.z_at] = c
        xi[k + 1] = nxt
    return xi


# ------------------------------------------------------------------ the online form


def spectral_norms(blocks: np.ndarray) -> np.ndarray:
    """Spectral norms of matrices (..., rows, width), by the smaller Gram matrix."""
    rows, width = blocks.shape[-2], blocks.shape[-1]
    if rows == 1 or width == 1:
        return np.sqrt(np.square(blocks).sum(axis=(-2, -1)))
    if width <= rows:
        return block_norms(np.swapaxes(blocks, -2, -1)[..., None])[..., 0] if width <= 3 else \
            np.sqrt(np.maximum(np.linalg.eigvalsh(np.swapaxes(blocks, -2, -1) @ blocks)[..., -1], 0.0))
    return block_norms(blocks[..., None])[..., 0] if rows <= 3 else \
        np.sqrt(np.maximum(np.linalg.eigvalsh(blocks @ np.swapaxes(blocks, -2, -1))[..., -1], 0.0))


class Timeline:
    """The per-tick matrices of a growing Realised (the center's), kept until the structure of a tick changes."""

    def __init__(self, model: ErrorModel, realised: Realised) -> None:
        self.model, self.realised = model, realised
        self._keys: list[tuple] = []   # each tick's structure (the matrices stay in the model's cache)
        self._fwd: list[np.ndarray] = [np.hstack([np.zeros((model.D, 1)), model.X_e0, model.X_z0])]

    def invalidate(self, k: int) -> None:
        """The structure of tick k (a sensor's step, or the center's source at k + 1) is known anew."""
        k = max(int(k), 0)
        del self._keys[k:]
        del self._fwd[k + 1:]

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, tuple]:
        keys = self._keys
        while len(keys) <= k:
            keys.append(self.model.key(len(keys), self.realised))
        key = keys[k]
        M, NV, _ = self.model.by_key(key)
        return M, NV, key

    def forward(self, t: int) -> np.ndarray:
        """[xi_det(t), Phi(t, 0) X_e0, Phi(t, 0) X_z0]: the known part and the initial groups mapped forward,
        (D, 1 + 2 n), late reseeds included."""
        model, realised, sc, n = self.model, self.realised, self.model.sc, self.model.n
        rows = self._fwd
        if len(rows) <= t:
            late = reseeds(realised)
            for k in range(len(rows) - 1, t):
                M, _, key = self.at(k)
                f = M @ rows[k]
                b = model.deterministic_input(k, realised, key)
                if b is not None:
                    f[:, 0] += b
                if k + 1 in late:   # c(k+1) = A^(k+1-t') e_j(t') + sum_q A^(k-q) (B du(q) - w(q))
                    j, tp = late[k + 1]
                    c = rows[tp][j * n:(j + 1) * n].copy()
                    for q in range(tp, k + 1):
                        cq = realised.center[q]
                        c = sc.A @ c
                        c[:, 0] += sc.B @ (cq.u - cq.u_applied)
                    f[model.c_at: model.z_at] = c
                rows.append(f)
        return rows[t]

    def det(self, t: int) -> np.ndarray:
        """xi_det(t)."""
        return self.forward(t)[:, 0]


def window_sweep(line: Timeline, rows: np.ndarray, t: int, stop: int, block: int, chunk: int = 64
                 ) -> tuple[np.ndarray, np.ndarray]:
    """For one target: sum over the noise groups of ticks stop..t-1 of q_g ||P R(k+1) N_g|| for each block P of
    `block` rows of `rows` (len(rows) // block,), and R(stop) = rows Phi(t, stop).

    The rows are swept back and kept `chunk` ticks at a time, whose norms are then taken all at once."""
    model, sc = line.model, line.model.sc
    late = {k: v for k, v in reseeds(line.realised).items() if stop < k <= t}
    acc = np.zeros(len(rows) // block)
    r = rows.copy()
    pend: dict[int, list[tuple[np.ndarray, int]]] = {}
    pend_w: dict[int, list[np.ndarray]] = {}
    kept: list[tuple[int, np.ndarray]] = []

    def flush() -> None:
        if not kept:
            return
        ks = [k for k, _ in kept]
        stack = np.stack([m for _, m in kept])                       # (K, rows, D): R(k+1)
        cw = stack @ model.NW
        for idx, k in enumerate(ks):
            if k in pend_w:
                cw[idx] = _pending_w(cw[idx], pend_w, k)
        acc[:] += sc.q_w * spectral_norms(cw.reshape(len(ks), -1, block, cw.shape[-1])).sum(axis=0)
        groups: dict[tuple, list[int]] = {}
        for idx, k in enumerate(ks):
            groups.setdefault(line.at(k)[2], []).append(idx)
        uniform = len(set(model.dims)) == 1
        for idx in groups.values():
            NV = line.at(ks[idx[0]])[1]
            cv = stack[idx] @ NV                                     # (K', rows, sum M)
            cv = cv.reshape(len(idx), -1, block, cv.shape[-1])
            if uniform:   # every sensor's columns at once: (K', blocks, N, block, M)
                w = model.dims[0]
                parts = cv.reshape(cv.shape[0], cv.shape[1], block, model.N, w).transpose(0, 1, 3, 2, 4)
                acc[:] += sc.q_v * spectral_norms(parts).sum(axis=(0, 2))
                continue
            start = 0
            for w in model.dims:
                acc[:] += sc.q_v * spectral_norms(cv[..., start:start + w]).sum(axis=0)
                start += w
        kept.clear()

    n = model.n
    for k in range(t - 1, stop - 1, -1):
        if k + 1 in late:
            _carry_back(r, model, k, late, pend, pend_w)
        kept.append((k, r))
        r = r @ line.at(k)[0]
        _pending_e(r, pend, k, n)
        if len(kept) >= chunk:
            flush()
    flush()
    return acc, r


class WindowedBound:
    """chi and phi of the realised map online: exact back to an anchor a = m H, with a sound tail before it.

    The initial groups (e(0), z(0): q_x and q_r are large) are carried exactly, Phi(a, 0) X_0 mapped forward
    (Timeline.forward).  The noise groups before a are bounded per block of the state (each e_i, c, z): beta_a[i] >= the
    noise-driven part of ||xi_i(a)||, beta_0 = 0 and

        beta_{m+1}[i] = sum_g q_g ||E_i Phi(a_{m+1}, k_g+1) N_g||_2 + sum_j ||E_i Phi(a_{m+1}, a_m) E_j'||_2 beta_m[j]

    over the window's groups g, so the tail sum_j ||E Phi(t, a) E_j'||_2 beta_a[j] is sound (the triangle
    inequality over blocks, and ||P X|| <= ||P|| ||X||).  Never below exact_bounds."""

    def __init__(self, model: ErrorModel, realised: Realised, window: int = ANCHOR_TICKS) -> None:
        self.model, self.realised, self.window = model, realised, window
        self.line = Timeline(model, realised)
        self.blocks = model.N + 2
        self._beta: dict[int, np.ndarray] = {0: np.zeros(self.blocks)}
        self._E = model.selectors()

    def invalidate(self, k: int) -> None:
        self.line.invalidate(k)
        for a in [a for a in self._beta if a > k]:
            del self._beta[a]

    def anchor(self, t: int) -> int:
        """The anchor of tick t's window: MIN_LAG ticks back at least, no late reseed in (a, t] reaching behind it."""
        return self._safe(t, (max(t - MIN_LAG, 0) // self.window) * self.window)

    def _safe(self, t: int, a: int) -> int:
        late = reseeds(self.realised)
        while a > 0 and any(a < k <= t and tp < a for k, (_, tp) in late.items()):
            a -= self.window
        return max(a, 0)

    def beta(self, a: int) -> np.ndarray:
        """Per block of the state, a bound on the part of xi(a) - xi_det(a) that the noise after tick 0 drives."""
        if a not in self._beta:
            prev = self._safe(a, a - self.window)
            D, n = self.model.D, self.model.n
            acc, r = window_sweep(self.line, np.eye(D), a, prev, n, chunk=max(4, 4096 // D))
            self._beta[a] = acc + self._block_norms(r) @ self.beta(prev)
        return self._beta[a]

    def _block_norms(self, r: np.ndarray) -> np.ndarray:
        """||P_o Phi E_j'||_2 for each block o of the rows and each block j of the state: (rows // n, N + 2)."""
        n = self.model.n
        return spectral_norms(r.reshape(-1, n, self.blocks, n).transpose(0, 2, 1, 3))

    def bound(self, t: int) -> tuple[float, float]:
        """(chi(t), phi(t)) for the structure known up to t (the center's source at t included)."""
        model, sc, n = self.model, self.model.sc, self.model.n
        a = self.anchor(t)
        acc, r = window_sweep(self.line, self._E, t, a, n)
        y = r @ self.line.forward(a)[:, 1:]                      # (2 n, 2 n): both outputs, both initial groups
        blocks = y.reshape(2, n, 2, n)
        init = sc.q_x * spectral_norms(blocks[:, :, 0]) + sc.q_r * spectral_norms(blocks[:, :, 1])
        tail = self._block_norms(r) @ self.beta(a) if a else 0.0
        noise = (acc + init + tail) * SAFETY
        d = self.line.det(t)
        return (float(noise[0] + np.linalg.norm(d[model.c_at: model.z_at])),
                float(noise[1] + np.linalg.norm(d[model.z_at:])))


# ------------------------------------------------------------------ attaining it


def group_maps(model: ErrorModel, realised: Realised, t: int, block: int = 0
               ) -> tuple[list[tuple[int, int, np.ndarray]], np.ndarray]:
    """The maps of every noise group to block `block` (0: c, chi; 1: z, phi) of xi(t): [(tick, source, T_g)] with
    source -2 e(0), -1 z(0), 0 w(tick), i+1 v_i(tick), T_g (n, width); and xi_det's part of that block."""
    n = model.n
    line = Timeline(model, realised)
    late = reseeds(realised)
    rows = model.selectors()[block * n:(block + 1) * n]
    out: list[tuple[int, int, np.ndarray]] = []
    r = rows.copy()
    pend, pend_w = {}, {}
    for k in range(t - 1, -1, -1):
        if k + 1 in late:
            _carry_back(r, model, k, late, pend, pend_w)
        M, NV, _ = line.at(k)
        out.append((k, 0, _pending_w(r @ model.NW, pend_w, k)))
        cv = r @ NV
        for i in range(model.N):
            part = cv[:, model.v_cols[i]: model.v_cols[i + 1]]
            if np.any(part):
                out.append((k, i + 1, part))
        r = r @ M
        _pending_e(r, pend, k, n)
    out.append((-1, -2, r @ model.X_e0))
    out.append((-1, -1, r @ model.X_z0))
    d = line.det(t)[model.c_at + block * n: model.c_at + (block + 1) * n]
    return out, d


def worst_case_noise(model: ErrorModel, realised: Realised, t: int, block: int = 0, angles: int = 720
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Noise within Assumption 2.1 (i) that pushes block `block` of xi(t) furthest along its worst direction:
    (x(0), w (T, n), v (T, N, M_max), the value it reaches along that direction, <= the bound).

    For a direction d each group's worst input is q_g T_g^T d / ||T_g^T d||, reaching <d, det> + sum_g q_g
    ||T_g^T d||; d is searched over `angles` directions (n = 2) or the top singular vectors (n > 2)."""
    sc, n = model.sc, model.n
    maps, det = group_maps(model, realised, t, block)
    q = {-2: sc.q_x, -1: sc.q_r, 0: sc.q_w}
    if n == 2:
        th = np.linspace(0, 2 * np.pi, angles, endpoint=False)
        cands = np.stack([np.cos(th), np.sin(th)], axis=1)
    else:
        rng = np.random.default_rng(0)
        cands = rng.standard_normal((angles, n))
        cands /= np.linalg.norm(cands, axis=1, keepdims=True)
    score = cands @ det
    for _, src, m in maps:
        score = score + q.get(src, sc.q_v) * np.linalg.norm(cands @ m, axis=1)
    d = cands[int(np.argmax(score))]
    m_max = max(model.dims)
    x0 = np.array(sc.initial_estimate, dtype=float)
    w = np.zeros((realised.ticks, n))
    v = np.zeros((realised.ticks, model.N, m_max))
    for tick, src, m in maps:
        g = m.T @ d
        norm = np.linalg.norm(g)
        if norm == 0:
            continue
        u = q.get(src, sc.q_v) * g / norm
        if src == -2:
            x0 = x0 - u              # e(0) = xhat(0) - x(0) = eps
        elif src == 0:
            w[tick] = u
        elif src > 0:
            v[tick, src - 1, : len(u)] = u
    return x0, w, v, float(np.max(score))
