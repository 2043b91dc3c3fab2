"""The physical world's randomness: x(0), w(t) and v_i(t) of system (1).

One generator per Monte Carlo run r, seeded by SeedSequence([seed, r]), so
run r is reproducible on its own (`tasknet up --run r` replays it).  Draw
order, fixed: x(0) (radius, then direction), then for all ticks at once
w: normals (T, n), radii (T,); then v: normals (T, N, M_max), radii (T, N).
"Uniform with q" (Section 5) is read as uniform in the ball of radius q, so
||w|| <= q_w and ||v_i|| <= q_v hold as Assumption 2.1 (i) needs (paper-notes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasknet.model.system import Scenario


@dataclass(frozen=True)
class RunNoise:
    x0: np.ndarray  # (n,)
    w: np.ndarray   # (T, n)
    v: np.ndarray   # (T, N, M_max), zero in the padding


def run_generator(seed: int, run: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, run]))


def uniform_in_ball(normals: np.ndarray, unit: np.ndarray, radius: float, dims: np.ndarray | int) -> np.ndarray:
    """Map standard normals (..., d) and U[0,1] draws (...) to points uniform in the ball of given radius."""
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    direction = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    return direction * (radius * unit ** (1.0 / np.asarray(dims, dtype=float)))[..., None]


def initial_state(sc: Scenario, rng: np.random.Generator) -> np.ndarray:
    """x(0) = c_0 + R (cos th, sin th), R ~ U[0, R_0], th ~ U[0, 2 pi] (Section 5).

    For n != 2 the direction is uniform on the sphere.  A scenario may fix x(0)
    instead; the generator still advances the same way.
    """
    radius = rng.uniform(0.0, sc.ball_radii[0])
    if sc.n == 2:
        theta = rng.uniform(0.0, 2 * np.pi)
        direction = np.array([np.cos(theta), np.sin(theta)])
    else:
        g = rng.standard_normal(sc.n)
        direction = g / np.linalg.norm(g)
    if sc.initial_state is not None:
        return np.array(sc.initial_state, dtype=float)
    return sc.ball_centers[0] + radius * direction


def draw_run(sc: Scenario, run: int, seed: int | None = None) -> RunNoise:
    """Every random quantity of Monte Carlo run `run`, in the documented order."""
    rng = run_generator(sc.seed if seed is None else seed, run)
    x0 = initial_state(sc, rng)
    ticks, dims = sc.horizon, sc.output_dims
    m_max = int(dims.max())
    w_normals, w_unit = rng.standard_normal((ticks, sc.n)), rng.random(ticks)
    v_normals, v_unit = rng.standard_normal((ticks, sc.n_sensors, m_max)), rng.random((ticks, sc.n_sensors))
    if sc.noise == "none":
        return RunNoise(x0=x0, w=np.zeros((ticks, sc.n)), v=np.zeros((ticks, sc.n_sensors, m_max)))
    v_normals[:, np.arange(m_max)[None, :] >= dims[:, None]] = 0.0  # padding outputs carry no noise
    w = uniform_in_ball(w_normals, w_unit, sc.q_w, sc.n)
    v = uniform_in_ball(v_normals, v_unit, sc.q_v, dims[None, :])
    return RunNoise(x0=x0, w=w, v=v)
