"""Scenario: system (1), sensors, graph, tasks and bound parameters, loaded from TOML.

Every field is type- and shape-checked, and Assumptions 2.1 (ii)-(iv), 2.2 and
condition (8) are verified; each violation is a ScenarioError naming the field
path and the reason (`scenarios/x.toml: tasks.balls[2].radius: must be > 0, got -5`).
The file format is documented in docs/scenarios.md.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model import bounds as bnd
from model.faults import Fault, FaultError, parse_faults
from model.graph import adjacency, alpha_max, default_alpha, is_connected, laplacian, spectrum
from model.reference import Reference, UnreachableError, minimum_energy_reference

BOUND_KINDS = ("theorem", "tight")
NOISE_DISTRIBUTIONS = ("ball", "none")

# Limits, each with its reason (issue 14): past them a run would overflow, or not fit, or not end.
MAX_MAGNITUDE = 1e12       # any number: squares of sums over the horizon must stay finite in float64
MAX_SEED = 2**63 - 1       # numpy's SeedSequence takes any int, the records store int64
MAX_HORIZON = 100_000      # T_u + the stage lengths: references are built tick by tick at load (~2 s here)
MAX_ROUNDS = 1_000         # L: one message per edge and round per tick
MAX_RUNS = 100_000         # Monte Carlo runs of one simulate
MAX_SENSORS = 10_000
MAX_MEMORY = 4 * 2**30     # what the engine's arrays and records of one simulate may take (of 24 GiB here)
MAX_NAME = 64
LABEL_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def run_label(name: str) -> str:
    """A scenario name as a run-directory label: a name is a label, never a path ('../x' -> 'x')."""
    label = "".join(c if c in LABEL_CHARS else "-" for c in name).strip(".-")
    return label[:MAX_NAME] or "scenario"


def memory_estimate(runs: int, horizon: int, n_sensors: int, n: int) -> int:
    """Bytes one simulate needs: every run's error series, and the first run's x, estimates, r and u."""
    return 8 * horizon * (runs * 6 + (n_sensors + 4) * n)


class ScenarioError(ValueError):
    """A scenario field is missing, malformed, or breaks an assumption of the paper."""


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

    @property
    def output_dims(self) -> np.ndarray:
        return np.array([c.shape[0] for c in self.C])

    @property
    def adjacency(self) -> np.ndarray:
        return adjacency(self.n_sensors, self.edges)

    @property
    def laplacian(self) -> np.ndarray:
        return laplacian(self.adjacency)

    @property
    def horizon(self) -> int:
        """Ticks t = 0 .. horizon-1 that a run can last: T_u plus every stage to its timeout."""
        return int(self.T_u + self.stage_lengths.sum())

    def with_overrides(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------- reading


class _Reader:
    """Typed access to the TOML tree that reports the field path of every error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {path}: {reason}")

    def table(self, data: dict, key: str, path: str, allowed: set[str], required: bool = True) -> dict:
        here = f"{path}.{key}" if path else key
        if key not in data:
            if required:
                raise self.fail(here, "missing table")
            return {}
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(here, f"must be a table, got {type(value).__name__}")
        self.no_unknown(value, here, allowed)
        return value

    def no_unknown(self, value: dict, path: str, allowed: set[str]) -> None:
        for k in value:
            if k not in allowed:
                expected = ", ".join(sorted(allowed))
                raise self.fail(f"{path}.{k}" if path else k, f"unknown field (expected one of {expected})")

    def number(self, value: Any, path: str, *, integer: bool = False, positive: bool = False,
               nonnegative: bool = False, maximum: float = MAX_MAGNITUDE, why: str = "") -> float | int:
        limit = f"must be at most {maximum:.6g}{' in magnitude' if maximum == MAX_MAGNITUDE else ''}" \
            f"{f' ({why})' if why else ''}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(path, f"must be a number, got {_show(value)}")
        if isinstance(value, int) and abs(value) > maximum:   # before float(): 10**400 does not convert
            raise self.fail(path, f"{limit}, got {_digits(value)}")
        if integer and not (isinstance(value, int) or float(value).is_integer()):
            raise self.fail(path, f"must be an integer, got {value}")
        if not np.isfinite(value):
            raise self.fail(path, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.fail(path, f"must be > 0, got {value}")
        if nonnegative and value < 0:
            raise self.fail(path, f"must be >= 0, got {value}")
        if abs(value) > maximum:
            raise self.fail(path, f"{limit}, got {value:.6g}")
        return int(value) if integer else float(value)

    def field(self, data: dict, key: str, path: str, default: Any = ..., **checks: Any) -> Any:
        here = f"{path}.{key}" if path else key
        if key not in data:
            if default is ...:
                raise self.fail(here, "missing field")
            return default
        return self.number(data[key], here, **checks)

    def array(self, value: Any, path: str, ndim: int, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
        kind = "matrix" if ndim == 2 else "vector"
        rows = value if ndim == 2 and isinstance(value, list) else [value]
        if not all(isinstance(row, list) for row in rows):
            raise self.fail(path, f"must be a {kind} of numbers")
        for v in (v for row in rows for v in row):   # a string that looks like a number is not one
            if isinstance(v, bool) or not isinstance(v, (int, float, list)):
                raise self.fail(path, f"must hold numbers only, got {_show(v)}")
            if isinstance(v, int) and abs(v) > MAX_MAGNITUDE:
                raise self.fail(path, f"must hold numbers of magnitude at most {MAX_MAGNITUDE:.6g}, got {_digits(v)}")
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self.fail(path, f"must be a {kind} of numbers") from None
        if arr.ndim != ndim or arr.size == 0:
            kind = "a non-empty matrix (list of rows)" if ndim == 2 else "a non-empty vector"
            raise self.fail(path, f"must be {kind}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(path, "must hold finite numbers")
        if np.abs(arr).max() > MAX_MAGNITUDE:
            raise self.fail(path, f"must hold numbers of magnitude at most {MAX_MAGNITUDE:.6g} (larger ones "
                            f"overflow the bounds' sums), got {np.abs(arr).max():.6g}")
        if shape is not None:
            for want, got in zip(shape, arr.shape):
                if want is not None and want != got:
                    raise self.fail(path, f"must have shape {_shape(shape)}, got {arr.shape}")
        arr.setflags(write=False)
        return arr


def _read_faults(rd: _Reader, data: dict, n_sensors: int, horizon: int) -> tuple[Fault, ...]:
    try:
        return parse_faults(data.get("faults", []), n_sensors, horizon)
    except FaultError as exc:
        raise ScenarioError(f"{rd.source}: {exc}") from None


def _digits(value: int) -> str:
    """A huge integer, shown by its size (str() of one past 4300 digits raises)."""
    return f"an integer of ~{int(value.bit_length() * 0.30103) + 1} digits" if abs(value) > 10**30 else str(value)


def _show(value: Any) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else type(value).__name__


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


def load_scenario(path: str | Path, check_bounds: bool = True) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError with a one-line message.

    check_bounds=False skips condition (8) (it needs the Lyapunov solutions): for
    node processes given a scenario the launcher has already validated.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not UTF-8 text (byte {exc.start}); TOML files are UTF-8") from None
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:   # ValueError: an integer of > 4300 digits
        raise ScenarioError(f"{source}: not valid TOML: {str(exc).split(';')[0]}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML: arrays or tables nested too deep") from None
    return scenario_from_dict(data, source, check_bounds)


def scenario_from_dict(data: dict, source: str = "<scenario>", check_bounds: bool = True) -> Scenario:
    """Build and validate a Scenario from a parsed TOML tree."""
    rd = _Reader(source)
    rd.no_unknown(data, "", {"name", "description", "plant", "noise", "sensors", "graph", "estimator",
                             "control", "tasks", "initial", "bounds", "run", "faults"})
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name or len(name) > MAX_NAME or not name.isprintable():
        raise rd.fail("name", f"must be a non-empty line of at most {MAX_NAME} printable characters")

    plant = rd.table(data, "plant", "", {"A", "B"})
    a = rd.array(plant.get("A"), "plant.A", 2) if "A" in plant else _missing(rd, "plant.A")
    n = a.shape[0]
    if a.shape != (n, n):
        raise rd.fail("plant.A", f"must be square, got shape {a.shape}")
    b = rd.array(plant.get("B"), "plant.B", 2, (n, None)) if "B" in plant else _missing(rd, "plant.B")
    p = b.shape[1]

    noise = rd.table(data, "noise", "", {"q_w", "q_v", "distribution"})
    q_w = rd.field(noise, "q_w", "noise", nonnegative=True)
    q_v = rd.field(noise, "q_v", "noise", nonnegative=True)
    distribution = noise.get("distribution", "ball")
    if distribution not in NOISE_DISTRIBUTIONS:
        raise rd.fail("noise.distribution",
                      f"must be one of {', '.join(NOISE_DISTRIBUTIONS)}, got {_show(distribution)}")

    c_list, g_list = _read_sensors(rd, data, n)
    n_sensors = len(c_list)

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
    _, lambda_max = spectrum(lap)
    alpha = rd.field(graph, "alpha", "graph", default=default_alpha(lap))
    # strictly inside, with room for rounding: at 2/lambda_max, I - alpha L has an eigenvalue of -1
    # (a lone sensor has L = 0: any alpha > 0 leaves its estimate alone)
    if not 0 < alpha < alpha_max(lap) * (1 - 1e-9):
        raise rd.fail("graph.alpha", f"must be in (0, 2/lambda_max(L)) = (0, {alpha_max(lap):.6g}), got {alpha}")

    est = rd.table(data, "estimator", "", {"L", "initial_estimate"})
    n_rounds = rd.field(est, "L", "estimator", integer=True, nonnegative=True, maximum=MAX_ROUNDS,
                        why="each round is a message per edge per tick")

    control = rd.table(data, "control", "", {"K", "T_u"})
    k_gain = rd.array(control.get("K"), "control.K", 2, (p, n)) if "K" in control else _missing(rd, "control.K")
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
    stage_lengths = _int_list(rd, tasks, "stage_lengths", "tasks", n_stages, minimum=1)
    dwell = _int_list(rd, tasks, "dwell", "tasks", n_stages, minimum=1, default=[1] * n_stages)
    schedule = _int_list(rd, tasks, "schedule", "tasks", n_stages, minimum=1)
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
        raise rd.fail("bounds.kind", f"must be one of {', '.join(BOUND_KINDS)}, got {_show(kind)}")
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


def _missing(rd: _Reader, path: str) -> Any:
    raise rd.fail(path, "missing field")


def _read_sensors(rd: _Reader, data: dict, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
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


def _group_ids(rd: _Reader, group: dict, path: str) -> list[int]:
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


def _read_edges(rd: _Reader, graph: dict, n_sensors: int) -> np.ndarray:
    if "edges" not in graph:
        raise rd.fail("graph.edges", "missing field")
    raw = graph["edges"]
    if not isinstance(raw, list):
        raise rd.fail("graph.edges", "must be a list of [i, j] pairs of 1-based sensor ids")
    seen: set[tuple[int, int]] = set()
    for k, edge in enumerate(raw):
        path = f"graph.edges[{k}]"
        if not isinstance(edge, list) or len(edge) != 2:
            raise rd.fail(path, f"must be a pair [i, j], got {_show(edge)}")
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


def _read_balls(rd: _Reader, tasks: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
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


def _int_list(rd: _Reader, table: dict, key: str, path: str, length: int, minimum: int,
              default: list[int] | None = None) -> np.ndarray:
    here = f"{path}.{key}"
    if key not in table:
        if default is None:
            raise rd.fail(here, "missing field")
        values = default
    else:
        values = table[key]
    if not isinstance(values, list):
        raise rd.fail(here, f"must be a list of {length} integers")
    if len(values) != length:
        raise rd.fail(here, f"must have one entry per stage (balls - 1 = {length}), got {len(values)}")
    out = np.array([rd.number(v, f"{here}[{k}]", integer=True, maximum=MAX_HORIZON) for k, v in enumerate(values)],
                   dtype=int)
    for k, v in enumerate(out):
        if v < minimum:
            raise rd.fail(f"{here}[{k}]", f"must be >= {minimum}, got {v}")
    out.setflags(write=False)
    return out


def _check_bound_parameters(rd: _Reader, sc: Scenario) -> None:
    """(8) for the chosen rho, tau and gamma >= gamma_0 (Theorem 4.1)."""
    tb = bnd.theorem_bounds(sc)
    if not bnd.condition_8_holds(tb.rho, tb.tau, tb.lambda_max_P):
        limit = 1 + 1 / (3 * (tb.lambda_max_P - 1))
        raise rd.fail("bounds.rho", f"(1+rho)(1+tau) = {(1 + tb.rho) * (1 + tb.tau):.6g} exceeds "
                      f"1 + 1/(3(lambda_max(P)-1)) = {limit:.6g}, condition (8)")
    if sc.gamma is not None and sc.gamma < tb.gamma0:
        raise rd.fail("bounds.gamma", f"must be >= gamma_0 = {tb.gamma0:.6g} (condition (8)), got {sc.gamma}")
