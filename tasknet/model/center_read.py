"""Which final estimate the center reads for tick t, and what it does when s(t)'s does not come (I22, I23, I31).

    s(t)'s final came                               read it                                  "normal"
    s(t) gone (its token went, or it was killed by script) and no final of it came:
        the backup b (s_next of the last decision) is live, is not s(t), and its final came (waited for):
                                                    read it; b is s(t) for the rest of the stage, from t
        else                                        open loop (I23); the sensor the fallback picks
                                                    (model/failover.backup_sensor) is s(t) from t + 1
    s(t) alive, and its final lost (its null message came), withheld while it resynchronises, or late:
        b is not s(t) and its final came (waited for unless s(t)'s is only late):
                                                    read it, for this tick only           "sensor s why, read b"
        else                                        open loop                              "sensor s why, open loop"

Pure: the center's loop waits for the finals a `FinalRead` names and hands over what came (center/failover.py);
the engine's vectorised form of the same rule is model/engine_delivery.Delivery.center_reads, held equal to this by
tests/test_center_read.py.  Sensors are 0-based here, 1-based only in the texts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING = _Missing()   # no final of that sensor for tick t came (None: its null message came, the final was lost)
Final = np.ndarray | None | _Missing


@dataclass(frozen=True, slots=True)
class Reading:
    """How the center came by xhat(t): `text` is its records' mode; `missed`: s(t) was alive but its estimate did
    not come (late, lost or resynchronising) -- reported on change only, not every tick."""
    text: str
    missed: bool = False


NORMAL = Reading("normal")


@dataclass(frozen=True, slots=True)
class Choice:
    """What the center reads for tick t: xhat (None: predict open loop, I23) from `sensor` (s(t) itself when open
    loop); `reassign`: (the sensor that is s(t) for the rest of the stage, the tick it is read from); `event`: the
    WARN event a failover from a gone s(t) is."""
    xhat: np.ndarray | None
    sensor: int
    reading: Reading
    reassign: tuple[int, int] | None = None
    event: str | None = None

    @property
    def open_loop(self) -> bool:
        return self.xhat is None

    def failed_over(self, s: int) -> bool:
        """Another sensor's final was read for s(t)'s."""
        return self.xhat is not None and self.sensor != s


class FinalRead:
    """One tick's read: `of_s` with s(t)'s final, then, if it names the backup, `of_backup` with the backup's, then
    `choice`."""

    def __init__(self, t: int, s: int, backup: int) -> None:
        self.t, self.s, self.backup = t, s, backup
        self._s_final: Final = MISSING
        self._b_final: Final = MISSING
        self._gone = False
        self._why = ""

    def of_s(self, final: Final, gone: Callable[[], bool], resynchronising: bool,
             backup_live: Callable[[], bool]) -> tuple[int, bool] | None:
        """s(t)'s final as it stands; gone(): no final of tick t will come from s(t); backup_live(): the backup
        computed step t - 1 (each asked only where the rule needs it).  (the backup, whether to wait for its final)
        when its final is wanted, else None."""
        self._s_final = final
        if isinstance(final, np.ndarray):
            return None
        self._gone = final is MISSING and gone()
        if self._gone:
            return (self.backup, True) if self.backup != self.s and backup_live() else None
        self._why = "lost" if final is None else "resynchronising" if resynchronising else "late"
        return (self.backup, self._why != "late") if self.backup != self.s else None

    def of_backup(self, final: Final) -> None:
        """The backup's final as it stands, once waited for (if `of_s` said to)."""
        self._b_final = final

    def choice(self, fallback: Callable[[], int | None]) -> Choice:
        """What is read; fallback: the sensor to read from t + 1 when a gone s(t) has no backup's final (called
        only then)."""
        t, s, b = self.t, self.s, self.backup
        if isinstance(self._s_final, np.ndarray):
            return Choice(self._s_final, s, NORMAL)
        came = isinstance(self._b_final, np.ndarray)
        if self._gone:
            if came:
                return Choice(self._b_final, b, Reading(f"failover from sensor {s + 1} to {b + 1}"), (b, t),
                              f"failover: sensor {s + 1} is gone; reading sensor {b + 1}")
            nxt = fallback()
            then = f", then sensor {nxt + 1}" if nxt is not None else ", no live sensor"
            return Choice(None, s, Reading("open loop" + then), None if nxt is None else (nxt, t + 1),
                          f"open loop: no estimate from sensor {s + 1} (gone); predicting open loop"
                          + (f", reading sensor {nxt + 1} next" if nxt is not None else ", no live sensor"))
        if came:
            return Choice(self._b_final, b, Reading(f"sensor {s + 1} {self._why}, read sensor {b + 1}", True))
        return Choice(None, s, Reading(f"sensor {s + 1} {self._why}, open loop", True))
