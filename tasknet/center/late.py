"""Late inputs at the center (interpretation I23): an estimate that came after its tick still counts."""

from __future__ import annotations

import numpy as np

from tasknet.bus.clock import MESSAGE_WINDOW
from tasknet.bus.counters import Counters
from tasknet.model.law import open_loop
from tasknet.model.realised import CHAIN
from tasknet.model.system import Scenario


class LateEstimate:
    """Interpretation I23: with no estimate in time (realtime overload, say) the center predicts open loop from
    the newest estimate it has, even one that came after its tick was done, through the u it sent since:
    xhat(t) = open_loop(xhat_s(t'), u(t'), ..., u(t-1)).  Predicting from its own last prediction instead
    drifts with every u the plant held and every w, and on an overloaded machine, where every estimate
    comes a little late, nothing ever corrects it: the plant diverged (2026-12-18)."""

    KEEP = 2 * MESSAGE_WINDOW   # ticks of u kept: an estimate older than that is not worth predicting from

    def __init__(self) -> None:
        self.newest = -1                    # the tick of the newest estimate the center's xhat_s rests on
        self.late: tuple[int, np.ndarray, int] | None = None
        self.inputs: dict[int, np.ndarray] = {}
        # (sensor 0-based, tick) of the estimate xhat_s rests on; (CHAIN, tick): predicted from the tick before
        self.source: tuple[int, int] = (CHAIN, -1)

    def offer(self, t: int, x: np.ndarray, sensor: int) -> None:
        """An estimate of a sensor the center reads, for tick t, which came after t was done."""
        if t > self.newest and (self.late is None or t > self.late[0]):
            self.late = (t, x, sensor)

    def sent(self, t: int, u: np.ndarray) -> None:
        self.inputs[t] = u
        self.inputs.pop(t - self.KEEP, None)

    def read(self, t: int, x: np.ndarray, sensor: int) -> np.ndarray:
        """xhat_s(t) came in time (from `sensor`, 0-based)."""
        self.newest, self.late = t, None
        self.source = (sensor, t)
        return x

    def predict(self, counters: Counters, sc: Scenario, t: int, xhat_prev: np.ndarray,
                u_prev: np.ndarray) -> np.ndarray:
        """xhat(t) open loop: from the estimate that came late if it is newer, else xhat(t) = A xhat(t-1) + B u(t-1)."""
        if self.late is not None and all(k in self.inputs for k in range(self.late[0], t)):
            t_late, x, sensor = self.late
            self.newest, self.late = t_late, None
            self.source = (sensor, t_late)
            counters.reseeded += 1
            return open_loop(x, [self.inputs[k] for k in range(t_late, t)], sc.A, sc.B)
        self.source = (CHAIN, self.newest)
        return open_loop(xhat_prev, [u_prev], sc.A, sc.B)
