"""What a row of each process's records may hold, checked as it is read (records are a run folder's data, and a
run folder is untrusted: a crash, a full disk or a person may have edited it).

Every reader of records goes through bus/records.read_rows, which checks the part files themselves (regular
files, bounded sizes) and, given the run's limits, every row of the role it reads: the fields that role writes,
of their types, ticks and ids in the run's range, vectors of the run's sizes and finite.  A row that is not is
one RecordsError naming the part file, the row and the field, before anything is allocated from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

KEY_MAX = 10 ** 9   # ticks and ids of a records file that is no run's: larger than any scenario allows


@dataclass(frozen=True)
class RowLimits:
    """A run's sizes: states n, inputs p, sensors N, stages, its horizon and rounds L."""
    n: int
    p: int
    sensors: int
    stages: int
    horizon: int
    rounds: int

    @classmethod
    def of(cls, sc: Any) -> RowLimits:
        return cls(int(sc.n), int(sc.p), int(sc.n_sensors), int(sc.n_stages), int(sc.horizon), int(sc.L))


def role_of(directory_name: str) -> str:
    """The kind of rows a records folder holds: center, plant, sensor, events, reports, or other."""
    if directory_name in ("center", "plant", "events", "reports"):
        return directory_name
    return "sensor" if directory_name.startswith("sensor-") else "other"


def check_row(row: Any, role: str, limits: RowLimits | None) -> str | None:
    """What is wrong with one row of `role` (None: nothing)."""
    if not isinstance(row, dict):
        return "a row must be a map"
    horizon = limits.horizon + 1 if limits is not None else KEY_MAX
    if role == "reports":
        return _int(row, "i", 1, limits.sensors if limits else KEY_MAX) or _int(row, "s", 0, horizon)
    why = _int(row, "t", -1 if role == "events" else 0, horizon) or _number(row, "wall")
    if why or limits is None:
        return why
    n, p = limits.n, limits.p
    if role == "center":
        return (_int(row, "eta", 0, limits.stages) or _int(row, "s", 1, limits.sensors)
                or _int(row, "t_eta", 0, horizon) or _vector(row, "xhat_s", n) or _vector(row, "r", n)
                or _vector(row, "u", p) or _vector(row, "u_r", p) or _int(row, "cause", 0, 2)
                or _src(row, limits) or _floats(row, ("f", "chi", "phi")))
    if role == "plant":
        return _vector(row, "x", n) or _vector(row, "u", p) or _flag(row, "held")
    if role == "sensor":
        most = limits.sensors
        return (_vector(row, "xhat", n) or _counts(row, "received", limits.rounds + 1, most)
                or _int(row, "missing", 0, most * (limits.rounds + 1)) or _int(row, "degree", 0, most)
                or _int(row, "rounds", 0, limits.rounds) or _dev(row.get("dev"), limits))
    return None


def _int(row: dict, name: str, low: int, high: int) -> str | None:
    v = row.get(name)
    if isinstance(v, bool) or not isinstance(v, int):
        return f"{name}: must be an integer, got {_what(v)}"
    if not low <= v <= high:
        return f"{name}: {v} is out of range [{low}, {high}]"
    return None


def _number(row: dict, name: str) -> str | None:
    v = row.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return f"{name}: must be a finite number, got {_what(v)}"
    return None


def _floats(row: dict, names: tuple[str, ...]) -> str | None:
    """Numbers that may be inf or NaN (an uncertified tick's chi), not another type."""
    for name in names:
        v = row.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return f"{name}: must be a number, got {_what(v)}"
    return None


def _flag(row: dict, name: str) -> str | None:
    return None if isinstance(row.get(name), bool) else f"{name}: must be true or false, got {_what(row.get(name))}"


def _vector(row: dict, name: str, size: int) -> str | None:
    v = row.get(name)
    if not isinstance(v, list) or len(v) != size:
        return f"{name}: must be {size} numbers, got {_what(v)}"
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            return f"{name}: must be {size} finite numbers, got {_what(x)} among them"
    return None


def _counts(row: dict, name: str, size: int, high: int) -> str | None:
    """At most `size` counts, each in [0, high] (a sensor's iterates received, round by round)."""
    v = row.get(name)
    if not isinstance(v, list) or len(v) > size or \
            not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= high for c in v):
        return f"{name}: must be at most {size} counts in [0, {high}], got {_what(v)}"
    return None


def _src(row: dict, limits: RowLimits) -> str | None:
    src = row.get("src")
    if src is None:
        return None
    if not (isinstance(src, list) and len(src) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                             for v in src)):
        return f"src: must be [sensor, tick], got {_what(src)}"
    if not 0 <= src[0] <= limits.sensors or not -1 <= src[1] <= limits.horizon + 1:
        return f"src: {src} names no sensor and tick of the run"
    return None


def _dev(dev: Any, limits: RowLimits) -> str | None:
    """A step's structure (agents/rejoin.record): P per round, m, tk, seed, from."""
    if dev is None:
        return None
    if not isinstance(dev, dict):
        return f"dev: must be a map, got {_what(dev)}"
    ids = range(1, limits.sensors + 1)
    P = dev.get("P")
    if P is not None and not (isinstance(P, list) and len(P) <= max(limits.rounds, 1) and all(
            isinstance(r, list) and all(isinstance(j, int) and not isinstance(j, bool) and j in ids for j in r)
            for r in P)):
        return "dev.P: must be the sensors summed in each round"
    if "m" in dev and not isinstance(dev["m"], bool):
        return f"dev.m: must be true or false, got {_what(dev['m'])}"
    tk = dev.get("tk")
    if tk is not None and not (isinstance(tk, list) and len(tk) == 2 and all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= limits.horizon for v in tk)):
        return f"dev.tk: must be [eta, t_eta], got {_what(tk)}"
    seed = dev.get("seed")
    if seed is not None and seed not in ("initial", "own", "skip") and not (
            isinstance(seed, list) and all(isinstance(j, int) and not isinstance(j, bool) and j in ids
                                           for j in seed)):
        return f"dev.seed: must be neighbours' ids, initial, own or skip, got {_what(seed)}"
    if seed in ("own", "skip") and (tk is None or _int(dev, "from", 0, limits.horizon)):
        return "dev: a prediction names its tick (tk) and the step it predicted from (from)"
    return None


def _what(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."
