"""Scenario: system (1), sensors, graph, tasks and bound parameters, loaded from TOML.

Every field is type- and shape-checked, and Assumptions 2.1 (ii)-(iv), 2.2 and
condition (8) are verified; each violation is a ScenarioError naming the field
path and the reason (`scenarios/x.toml: tasks.balls[2].radius: must be > 0, got -5`).
The file format is documented in docs/scenarios.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from tasknet.model import bounds as bnd
from tasknet.model.faults import Fault, FaultError, parse_faults
from tasknet.model.graph import adjacency, alpha_max_of, default_alpha_of, is_connected, laplacian, spectrum
from tasknet.model.reference import Reference, UnreachableError, minimum_energy_reference
from tasknet.model.validate import (  # noqa: F401  (ScenarioError is part of this module's API)
    MAX_HORIZON,
    MAX_MEMORY,
    MAX_NAME,
    MAX_ROUNDS,
    MAX_RUNS,
    MAX_SEED,
    MAX_SENSORS,
    Reader,
    ScenarioError,
    int_list,
    memory_estimate,
    missing,
    parse_toml,
    read_text_file,
    show,
    tight_cost,
    validation_cost,
)

# theorem: eq. (6) as printed; nominal: model/tight.py on the whole graph (no fault); tight: the bound sound for
# the network the run actually had (model/realised.py, I24) -- nominal wherever no fault reached the estimates
BOUND_KINDS = ("theorem", "nominal", "tight")
BOUND_HELP = ("bound behind f(t): theorem (eq. 6), nominal (the tight bound of the whole graph) or tight (sound for "
              "the network the run had; default: the scenario's)")
TIGHT_KINDS = ("nominal", "tight")   # computed from exact error maps: their size limit applies
NOISE_DISTRIBUTIONS = ("ball", "none")

@dataclass(frozen=True, eq=False)
class Scenario:
    """The whole setup of one experiment; arrays are read-only, sensors 0-based inside."""

    name: str
    source: str
    A: np.ndarray                 # (n, n)
    B: np.ndarray                 # (n, p)
    K: np.ndarray                 # (p, n), control law (5)
    T_u: int                      # initial control time
    C: tuple[np.ndarray, ...]     # C_i, (M_i, n)
    G: tuple[np.ndarray, ...]     # G_i, (n, M_i)
    positions: np.ndarray         # (N, 2), for drawing only
    edges: np.ndarray             # (E, 2), 0-based
    alpha: float
    L: int                        # consensus rounds per tick
    initial_estimate: np.ndarray  # xhat_i(0), the same for every sensor
    ball_centers: np.ndarray      # (k*+1, n); ball 0 holds x(0)
    ball_radii: np.ndarray        # (k*+1,)
    stage_lengths: np.ndarray     # T_{eta,eta+1}, (k*,)
    dwell: np.ndarray             # desired time in target ball eta+1, (k*,)
    schedule: np.ndarray          # s(t) per stage, 0-based, (k*,)
    q_w: float
    q_v: float
    noise: str                    # "ball" (uniform in the ball of radius q) or "none"
    initial_state: np.ndarray | None  # None: the paper's polar draw in ball 0
    q_x: float
    q_r: float
    bound_kind: str
    rho: float | None
    tau: float | None
    gamma: float | None
    seed: int
    runs: int
    references: tuple[Reference, ...]
    faults: tuple[Fault, ...] = ()    # scripted faults ([[faults]]), applied by the launcher

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def p(self) -> int:
        return self.B.shape[1]

    @property
    def n_sensors(self) -> int:
        return len(self.C)

    @property
    def n_stages(self) -> int:
        return len(self.stage_lengths)

    @cached_property   # (the roles' hot loops read these every tick; a scenario never changes)
    def output_dims(self) -> np.ndarray:
        return np.array([c.shape[0] for c in self.C])

    @property
    def adjacency(self) -> np.ndarray:
        return adjacency(self.n_sensors, self.edges)

    @property
    def laplacian(self) -> np.ndarray:
        return laplacian(self.adjacency)

    @cached_property
    def horizon(self) -> int:
        """Ticks t = 0 .. horizon-1 that a run can last: T_u plus every stage to its timeout."""
        return int(self.T_u + self.stage_lengths.sum())

    def with_overrides(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------- reading


def _read_faults(rd: Reader, data: dict, n_sensors: int, horizon: int) -> tuple[Fault, ...]:
    try:
        return parse_faults(data.get("faults", []), n_sensors, horizon)
    except FaultError as exc:
        raise ScenarioError(f"{rd.source}: {exc}") from None


# the launcher's scenario, by the text it was parsed from: the roles it forks inherit it (deploy/launch/forked.py)
_kept: tuple[str, bool, Scenario] | None = None


def load_scenario(path: str | Path, check_bounds: bool = True, keep: bool = False) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError with a one-line message.

    check_bounds=False skips condition (8) (it needs the Lyapunov solutions): for
    node processes given a scenario the launcher has already validated.
    keep=True (`tasknet up`): a later load of the same text in this process, or in a role forked
    from it, returns this scenario instead of parsing it again -- its references are built tick by
    tick, and at N = 300 the roles' loads were ~40 ms of CPU each, 12 CPU s before tick 0.
    """
    global _kept
    source = str(path)
    text = read_text_file(source)
    if _kept is not None and _kept[0] == text and (_kept[1] or not check_bounds):
        return dataclasses.replace(_kept[2], source=source)
    data = parse_toml(text, source)
    sc = scenario_from_dict(data, source, check_bounds)
    if keep:
        _kept = (text, check_bounds, sc)
    return sc


def kept_text(sc: Scenario) -> str | None:
    """The text sc was parsed from, if it is the kept scenario (load_scenario keep=True), else None."""
    return _kept[0] if _kept is not None and _kept[2] is sc else None


def scenario_from_dict(data: dict, source: str = "<scenario>", check_bounds: bool = True) -> Scenario:
    """Build and validate a Scenario from a parsed TOML tree."""
    rd = Reader(source)
    rd.no_unknown(data, "", {"name", "description", "plant", "noise", "sensors", "graph", "estimator",
                             "control", "tasks", "initial", "bounds", "run", "faults"})
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name or len(name) > MAX_NAME or not name.isprintable():
        raise rd.fail("name", f"must be a non-empty line of at most {MAX_NAME} printable characters")

    plant = rd.table(data, "plant", "", {"A", "B"})
    a = rd.array(plant.get("A"), "plant.A", 2) if "A" in plant else missing(rd, "plant.A")
    n = a.shape[0]
    if a.shape != (n, n):
        raise rd.fail("plant.A", f"must be square, got shape {a.shape}")
    b = rd.array(plant.get("B"), "plant.B", 2, (n, None)) if "B" in plant else missing(rd, "plant.B")
    p = b.shape[1]

    noise = rd.table(data, "noise", "", {"q_w", "q_v", "distribution"})
    q_w = rd.field(noise, "q_w", "noise", nonnegative=True)
    q_v = rd.field(noise, "q_v", "noise", nonnegative=True)
    distribution = noise.get("distribution", "ball")
    if distribution not in NOISE_DISTRIBUTIONS:
        raise rd.fail("noise.distribution",
                      f"must be one of {', '.join(NOISE_DISTRIBUTIONS)}, got {show(distribution)}")

    c_list, g_list = _read_sensors(rd, data, n)
    n_sensors = len(c_list)
    too_costly = validation_cost(n_sensors, n)   # (before the spectrum: refused within a second, not a minute)
    if too_costly:
        raise rd.fail("sensors", too_costly)

    graph = rd.table(data, "graph", "", {"edges", "positions", "alpha"})
    edges = _read_edges(rd, graph, n_sensors)
    if "positions" in graph:
        positions = rd.array(graph["positions"], "graph.positions", 2, (n_sensors, 2))
    else:
        angle = 2 * np.pi * np.arange(n_sensors) / n_sensors
        positions = np.column_stack([np.cos(angle), np.sin(angle)])
    adj = adjacency(n_sensors, edges)
    if not is_connected(adj):
        raise rd.fail("graph.edges", "the graph is not connected (Assumption 2.1 (iv))")
    lap = laplacian(adj)
    lambda2, lambda_max = spectrum(lap)   # (once: N = 300 processes each load the scenario at start-up)
    alpha = rd.field(graph, "alpha", "graph", default=default_alpha_of(lambda2, lambda_max))
    # strictly inside, with room for rounding: at 2/lambda_max, I - alpha L has an eigenvalue of -1
    # (a lone sensor has L = 0: any alpha > 0 leaves its estimate alone)
    limit = alpha_max_of(lambda_max)
    if not 0 < alpha < limit * (1 - 1e-9):
        raise rd.fail("graph.alpha", f"must be in (0, 2/lambda_max(L)) = (0, {limit:.6g}), got {alpha}")
    # lambda_c of eq. (6) is < 1 in exact arithmetic; a tiny alpha rounds it to 1 (no contraction: the
    # theorem's L0 is infinite).  Found by the fuzzer: alpha = 1.6e-64 ended in an OverflowError
    if n_sensors > 1 and bnd.lambda_c_of(lambda2, lambda_max, alpha) >= 1:
        raise rd.fail("graph.alpha", f"too small: lambda_c = ||I - alpha L - P|| rounds to 1 (eq. (6)), "
                      f"so consensus would not contract; got {alpha}")

    est = rd.table(data, "estimator", "", {"L", "initial_estimate"})
    n_rounds = rd.field(est, "L", "estimator", integer=True, nonnegative=True, maximum=MAX_ROUNDS,
                        why="each round is a message per edge per tick")

    control = rd.table(data, "control", "", {"K", "T_u"})
    k_gain = rd.array(control.get("K"), "control.K", 2, (p, n)) if "K" in control else missing(rd, "control.K")
    t_u = rd.field(control, "T_u", "control", default=0, integer=True, nonnegative=True, maximum=MAX_HORIZON,
                   why="ticks of the whole run")
    rho_abk = bnd.spectral_radius(a + b @ k_gain)
    if rho_abk >= 1:
        raise rd.fail("control.K",
                      f"A + BK must be Schur stable (Assumption 2.1 (ii)), its spectral radius is {rho_abk:.6g}")
    rho_agc = bnd.spectral_radius(a - bnd.collective_gain(g_list, c_list))
    if rho_agc >= 1:
        raise rd.fail("sensors",
                      f"A - GC must be Schur stable (Assumption 2.1 (iii)), its spectral radius is {rho_agc:.6g}")

    tasks = rd.table(data, "tasks", "", {"balls", "stage_lengths", "dwell", "schedule"})
    centers, radii = _read_balls(rd, tasks, n)
    n_stages = len(radii) - 1
    stage_lengths = int_list(rd, tasks, "stage_lengths", "tasks", n_stages, minimum=1)
    dwell = int_list(rd, tasks, "dwell", "tasks", n_stages, minimum=1, default=[1] * n_stages)
    schedule = int_list(rd, tasks, "schedule", "tasks", n_stages, minimum=1)
    horizon = t_u + int(stage_lengths.sum())
    if horizon > MAX_HORIZON:
        raise rd.fail("tasks.stage_lengths", f"T_u + the stage lengths = {horizon} ticks; at most {MAX_HORIZON} "
                      f"(the references are built tick by tick when a scenario loads: ~2 s at the limit)")
    for k, (d, length) in enumerate(zip(dwell, stage_lengths)):
        if d > length:
            raise rd.fail(f"tasks.dwell[{k}]", f"must be at most the stage's length {length}, got {d}")
    for k, s in enumerate(schedule):
        if s > n_sensors:
            raise rd.fail(f"tasks.schedule[{k}]", f"names sensor {s}, but the sensors are 1..{n_sensors}")
    initial_estimate = (rd.array(est["initial_estimate"], "estimator.initial_estimate", 1, (n,))
                        if "initial_estimate" in est else centers[0])

    init = rd.table(data, "initial", "", {"state", "q_x", "q_r"}, required=False)
    state = init.get("state", "polar")
    if isinstance(state, str):
        if state != "polar":
            raise rd.fail("initial.state", f"must be \"polar\" or a vector of {n} numbers, got {state!r}")
        initial_state = None
    else:
        initial_state = rd.array(state, "initial.state", 1, (n,))
    q_x = rd.field(init, "q_x", "initial", default=float(radii[0]), nonnegative=True)
    q_r = rd.field(init, "q_r", "initial", default=float(radii[0]), nonnegative=True)

    bounds = rd.table(data, "bounds", "", {"kind", "rho", "tau", "gamma"}, required=False)
    kind = bounds.get("kind", "theorem")
    if kind not in BOUND_KINDS:
        raise rd.fail("bounds.kind", f"must be one of {', '.join(BOUND_KINDS)}, got {show(kind)}")
    rho = rd.field(bounds, "rho", "bounds", default=None, positive=True)
    tau = rd.field(bounds, "tau", "bounds", default=None, positive=True)
    gamma = rd.field(bounds, "gamma", "bounds", default=None, positive=True)

    run = rd.table(data, "run", "", {"seed", "runs"}, required=False)
    seed = rd.field(run, "seed", "run", default=0, integer=True, nonnegative=True, maximum=MAX_SEED)
    runs = rd.field(run, "runs", "run", default=1, integer=True, positive=True, maximum=MAX_RUNS,
                    why="runs of one simulate")
    need = memory_estimate(runs, horizon, n_sensors, n)
    if need > MAX_MEMORY:
        raise rd.fail("run.runs", f"{runs} runs x {horizon} ticks x {n_sensors} sensors would need "
                      f"~{need / 2**30:.1f} GiB; at most {MAX_MEMORY / 2**30:.0f} GiB")
    too_big = tight_cost(horizon, n_sensors, n, int(sum(c.shape[0] for c in c_list))) if kind in TIGHT_KINDS else None
    if too_big:
        raise rd.fail("bounds.kind", f"{too_big}: use \"theorem\" at this size")

    references = []
    for k in range(n_stages):
        try:
            references.append(minimum_energy_reference(a, b, centers[k], centers[k + 1], int(stage_lengths[k])))
        except UnreachableError as exc:
            raise rd.fail(f"tasks.stage_lengths[{k}]", f"ball {k + 1}'s centre is not reachable from ball {k}'s "
                          f"in {stage_lengths[k] - 1} steps: {exc}") from None

    sc = Scenario(
        name=name, source=source, A=a, B=b, K=k_gain, T_u=t_u, C=tuple(c_list), G=tuple(g_list),
        positions=positions, edges=edges, alpha=float(alpha), L=n_rounds, initial_estimate=initial_estimate,
        ball_centers=centers, ball_radii=radii, stage_lengths=stage_lengths, dwell=dwell,
        schedule=schedule - 1, q_w=q_w, q_v=q_v, noise=distribution, initial_state=initial_state,
        q_x=q_x, q_r=q_r, bound_kind=kind, rho=rho, tau=tau, gamma=gamma, seed=seed, runs=runs,
        references=tuple(references),
        faults=_read_faults(rd, data, n_sensors, int(t_u + stage_lengths.sum())),
    )
    if check_bounds:
        _check_bound_parameters(rd, sc)
    return sc


def _read_sensors(rd: Reader, data: dict, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    groups = data.get("sensors")
    if groups is None:
        raise rd.fail("sensors", "missing: give [[sensors]] tables with ids, C and G")
    if not isinstance(groups, list) or not groups or not all(isinstance(g, dict) for g in groups):
        raise rd.fail("sensors", "must be an array of tables ([[sensors]])")
    by_id: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k, group in enumerate(groups):
        path = f"sensors[{k}]"
        rd.no_unknown(group, path, {"ids", "id", "C", "G"})
        ids = _group_ids(rd, group, path)
        if "C" not in group:
            raise rd.fail(f"{path}.C", "missing field")
        c_raw = np.array(group["C"], dtype=object)
        c = rd.array(group["C"], f"{path}.C", 1 if c_raw.ndim == 1 else 2)
        c = c.reshape(1, -1) if c.ndim == 1 else c
        if c.shape[1] != n:
            raise rd.fail(f"{path}.C", f"must have {n} columns (the state dimension), got shape {c.shape}")
        m = c.shape[0]
        if "G" not in group:
            raise rd.fail(f"{path}.G", "missing field")
        g_raw = np.array(group["G"], dtype=object)
        g = rd.array(group["G"], f"{path}.G", 1 if g_raw.ndim == 1 else 2)
        g = g.reshape(-1, 1) if g.ndim == 1 else g
        if g.shape != (n, m):
            raise rd.fail(f"{path}.G", f"must have shape ({n}, {m}) to match C, got {g.shape}")
        for i in ids:
            if i in by_id:
                raise rd.fail(f"{path}.ids", f"sensor {i} is already defined by an earlier group")
            by_id[i] = (c, g)
    expected = set(range(1, len(by_id) + 1))
    if set(by_id) != expected:
        missing = sorted(set(range(1, max(by_id) + 1)) - set(by_id))
        raise rd.fail("sensors", f"ids must cover 1..N without gaps; missing {missing[:5]}")
    ordered = [by_id[i] for i in sorted(by_id)]
    return [c for c, _ in ordered], [g for _, g in ordered]


def _group_ids(rd: Reader, group: dict, path: str) -> list[int]:
    if "id" in group:
        return [rd.number(group["id"], f"{path}.id", integer=True, positive=True, maximum=MAX_SENSORS, why="sensors")]
    if "ids" not in group:
        raise rd.fail(f"{path}.ids", "missing field (give ids = [first, last] or id = i)")
    ids = group["ids"]
    if not isinstance(ids, list) or len(ids) != 2:
        raise rd.fail(f"{path}.ids", "must be [first, last], an inclusive range of 1-based ids")
    first = rd.number(ids[0], f"{path}.ids[0]", integer=True, positive=True, maximum=MAX_SENSORS, why="sensors")
    last = rd.number(ids[1], f"{path}.ids[1]", integer=True, positive=True, maximum=MAX_SENSORS, why="sensors")
    if last < first:
        raise rd.fail(f"{path}.ids", f"last ({last}) must be >= first ({first})")
    return list(range(first, last + 1))


def _read_edges(rd: Reader, graph: dict, n_sensors: int) -> np.ndarray:
    if "edges" not in graph:
        raise rd.fail("graph.edges", "missing field")
    raw = graph["edges"]
    if not isinstance(raw, list):
        raise rd.fail("graph.edges", "must be a list of [i, j] pairs of 1-based sensor ids")
    seen: set[tuple[int, int]] = set()
    for k, edge in enumerate(raw):
        path = f"graph.edges[{k}]"
        if not isinstance(edge, list) or len(edge) != 2:
            raise rd.fail(path, f"must be a pair [i, j], got {show(edge)}")
        i, j = (rd.number(v, path, integer=True, positive=True) for v in edge)
        for v in (i, j):
            if v > n_sensors:
                raise rd.fail(path, f"names sensor {v}, but the sensors are 1..{n_sensors}")
        if i == j:
            raise rd.fail(path, f"self-loop [{i}, {j}]: the network has none (Section 2.1)")
        key = (min(i, j), max(i, j))
        if key in seen:
            raise rd.fail(path, f"duplicate edge [{i}, {j}] (the graph is undirected)")
        seen.add(key)
    edges = np.array(sorted(seen), dtype=int).reshape(-1, 2) - 1
    edges.setflags(write=False)
    return edges


def _read_balls(rd: Reader, tasks: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    balls = tasks.get("balls")
    if not isinstance(balls, list) or len(balls) < 2:
        raise rd.fail("tasks.balls", "must list ball 0 (holding x(0)) and at least one task ball")
    centers, radii = [], []
    for k, ball in enumerate(balls):
        path = f"tasks.balls[{k}]"
        if not isinstance(ball, dict):
            raise rd.fail(path, "must be a table { center = [...], radius = R }")
        rd.no_unknown(ball, path, {"center", "radius"})
        if "center" not in ball:
            raise rd.fail(f"{path}.center", "missing field")
        centers.append(rd.array(ball["center"], f"{path}.center", 1, (n,)))
        radii.append(rd.field(ball, "radius", path, positive=True))
    c = np.array(centers)
    r = np.array(radii)
    c.setflags(write=False)
    r.setflags(write=False)
    return c, r


def _check_bound_parameters(rd: Reader, sc: Scenario) -> None:
    """(8) for the chosen rho, tau and gamma >= gamma_0 (Theorem 4.1)."""
    tb = bnd.theorem_bounds(sc)
    if not bnd.condition_8_holds(tb.rho, tb.tau, tb.lambda_max_P):
        limit = 1 + 1 / (3 * (tb.lambda_max_P - 1))
        raise rd.fail("bounds.rho", f"(1+rho)(1+tau) = {(1 + tb.rho) * (1 + tb.tau):.6g} exceeds "
                      f"1 + 1/(3(lambda_max(P)-1)) = {limit:.6g}, condition (8)")
    if sc.gamma is not None and sc.gamma < tb.gamma0:
        raise rd.fail("bounds.gamma", f"must be >= gamma_0 = {tb.gamma0:.6g} (condition (8)), got {sc.gamma}")
