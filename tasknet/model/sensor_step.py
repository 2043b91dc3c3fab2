"""Algorithm 2 at one sensor for one step, with no I/O: what arrived goes in, xhat_i(t+1) and what was done come out.

    Predicted controller   uhat_i(t) = K (xhat_i(t) - r(t)) + u_r(t), on the decision (eta, t_eta) it steps on
                           (0 before T_u: interpretation I2)
    Estimation update      xbar_{i,0}(t+1) = A xhat_i(t) + B uhat_i(t) + G_i (y_i(t) - C_i xhat_i(t))
                           (no y_i(t) in time: predicted without correction, the innovation taken as 0)
    For l = 1..L           xbar_{i,l} = xbar_{i,l-1} - alpha sum_{j in N_i} (xbar_{i,l-1} - xbar_{j,l-1})
                           over the neighbours j whose iterate arrived (I19: alpha kept on the edges that remain)
    Output                 xhat_i(t+1) = xbar_{i,L}(t+1)

A sensor process (agents/process.py), the engine's per-sensor loop (model/simulate.simulate_per_sensor) and
replay (model/replay.py) all step through `SensorStep`; the vectorised engine (model/estimator.filter_step) is
the same algorithm for every sensor and run at once, held equal to this one by tests/test_sensor_step.py.  The
step's record is model/realised.Step: what the certificate's realised error map needs (I24).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tasknet.model.estimator import consensus_step, gathered_update, local_update_matrix
from tasknet.model.realised import NOMINAL, Step
from tasknet.model.reference import ReferenceTable


@dataclass(frozen=True)
class SensorModel:
    """Sensor i's constants for Algorithm 2: its neighbours, its local update gathered into one matrix per control
    phase (estimator.local_update_matrix), C_i, alpha, L and the reference table."""
    i: int                       # 0-based
    neighbours: tuple[int, ...]  # 0-based, sorted: the order of the consensus sum
    update: dict[bool, np.ndarray]
    C: np.ndarray
    alpha: float
    rounds: int
    T_u: int
    table: ReferenceTable

    @classmethod
    def of(cls, sc, i: int, table: ReferenceTable | None = None) -> SensorModel:
        from tasknet.model.graph import neighbours

        table = table or ReferenceTable.build(sc.references, sc.A, sc.B)
        update = {on: local_update_matrix(sc.A, sc.B, sc.K, sc.G[i], sc.C[i], on) for on in (False, True)}
        return cls(i, tuple(int(j) for j in neighbours(sc.adjacency)[i]), update, sc.C[i], float(sc.alpha),
                   int(sc.L), int(sc.T_u), table)


class SensorStep:
    """xhat_i(t) -> xhat_i(t+1) at sensor i: built from what came for step t (y_i(t) or None, the decision it steps
    on, whether that is the center's fresh one), then `round` once per consensus round with the neighbours'
    iterates that arrived, then `done`.  `xbar` is the iterate to send next: xbar_{i,l}(t+1) after l rounds."""

    __slots__ = ("model", "t", "xbar", "y_used", "tick", "summed")

    def __init__(self, model: SensorModel, t: int, xhat: np.ndarray, y: np.ndarray | None,
                 decision: tuple[int, int], stale: bool = False) -> None:
        self.model, self.t = model, t
        eta, t_eta = decision
        r, u_r = model.table.lookup_one(eta, t, t_eta)
        self.y_used = y is not None
        self.xbar = gathered_update(model.update[t >= model.T_u], xhat, y if y is not None else model.C @ xhat,
                                    r, u_r)
        self.tick = (int(eta), int(t_eta)) if stale else None
        self.summed: list[tuple[int, ...]] = []

    def round(self, received: Sequence[tuple[int, np.ndarray]]) -> np.ndarray:
        """One consensus round over the iterates that arrived: (neighbour 0-based, xbar_{j,l-1}), in the order of
        `model.neighbours`; returns xbar_{i,l}."""
        self.xbar = consensus_step(self.xbar, [x for _, x in received], self.model.alpha)
        self.summed.append(tuple(j for j, _ in received))
        return self.xbar

    def done(self) -> tuple[np.ndarray, Step]:
        """(xhat_i(t+1), what the step did where it was not Algorithm 2 on the whole graph)."""
        full = len(self.summed) == self.model.rounds and all(len(p) == len(self.model.neighbours)
                                                             for p in self.summed)
        step = Step(summed=() if full else tuple(self.summed), y=self.y_used, tick=self.tick)
        return self.xbar, (NOMINAL if step.nominal else step)

