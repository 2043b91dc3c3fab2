"""The validation layer of scenario files: typed access to the TOML tree, limits with reasons.

Every error is a ScenarioError of one line naming the field path and what is wrong with it
(`scenarios/x.toml: tasks.balls[2].radius: must be > 0, got -5`); model/system.py builds the
Scenario with it.  Pure (numpy), but for read_text_file: the one place an input file is read (deploy/results/files.py).
"""

from __future__ import annotations

import tomllib
from typing import Any

import numpy as np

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


MAX_TIGHT_MEMORY = 8 * 2**30   # the tight bound's noise maps (a third of this machine's 24 GiB)


def tight_memory_estimate(horizon: int, n_sensors: int, n: int, outputs: int) -> int:
    """Bytes the tight bound holds at the end of a run: every noise group's map to the state (e, x - r),
    D = N n + n rows by (n + sum of output sizes) columns per tick, half of it twice while a segment's
    maps are joined (measured: paper-n300, 6.0 GB peak; this gives 6.1)."""
    return int(1.5 * 8 * (n_sensors * n + n) * (horizon * (n + outputs) + 2 * n))


def tight_cost(horizon: int, n_sensors: int, n: int, outputs: int) -> str | None:
    """Why the tight bound cannot be computed for this size (None: it can)."""
    need = tight_memory_estimate(horizon, n_sensors, n, outputs)
    if need <= MAX_TIGHT_MEMORY:
        return None
    return (f"the tight bound would hold ~{need / 2**30:.0f} GiB of noise maps ({n_sensors * n + n} states x "
            f"{horizon * (n + outputs):.3g} noise columns over {horizon} ticks); "
            f"at most {MAX_TIGHT_MEMORY / 2**30:.0f} GiB")


MAX_VALIDATION_S = 30.0             # checking a scenario: eigenvalues of its Laplacian, eq. (6)'s matrices
VALIDATION_S_PER_STATE3 = 2.3e-11   # ... measured here: 3000 sensors of 3 states in 16.5 s (2026-12-22), ~(N n)^3
MAX_DEPTH = 32                      # nesting of tables and arrays in an input file (a scenario needs 4)
MAX_SCENARIO_BYTES = 8 * 2**20      # a scenario file (paper-n300.toml is 12 kB; 10 000 sensors' edges ~1 MB)


def validation_cost(n_sensors: int, n: int) -> str | None:
    """Why a scenario of this size is not checked (None: it is): its validation would take too long here."""
    seconds = VALIDATION_S_PER_STATE3 * (n_sensors * n) ** 3
    if seconds <= MAX_VALIDATION_S:
        return None
    largest = int((MAX_VALIDATION_S / VALIDATION_S_PER_STATE3) ** (1 / 3) / n)
    return (f"{n_sensors} sensors of {n} states: checking this scenario would take ~{seconds:.0f} s here (the "
            f"Laplacian's spectrum and eq. (6)'s matrices of {n_sensors * n} rows grow as (N n)^3); at most "
            f"~{largest} sensors at n = {n}")


class NotARegularFile(ValueError):
    """A path that is a device, a fifo or a folder (reading it could hang, or never end)."""


class TooLarge(ValueError):
    def __init__(self, size: int) -> None:
        super().__init__(f"{size} bytes")
        self.size = size


def regular_bytes(path: str, limit: int) -> bytes:
    """The bytes of a regular file of at most `limit` bytes (at most limit + 1 read, whatever it claims): every
    file a person or a broken disk can hand a command is read through here.  NotARegularFile, TooLarge, or the
    OSError of reading it."""
    import os
    import stat

    info = os.stat(path)
    if not stat.S_ISREG(info.st_mode):
        raise NotARegularFile(path)
    if info.st_size > limit:
        raise TooLarge(info.st_size)
    with open(path, "rb") as f:
        return f.read(limit + 1)


def read_text_file(path: str, what: str = "scenario", limit: int = MAX_SCENARIO_BYTES) -> str:
    """A UTF-8 text file of at most `limit` bytes, or a one-line ScenarioError: not a regular file (a device, a
    fifo, a folder: /dev/zero would be read forever), too large, unreadable, not UTF-8."""
    try:
        raw = regular_bytes(path, limit)
    except NotARegularFile:
        raise ScenarioError(f"{path}: not a regular file (a {what} is a text file)") from None
    except TooLarge as exc:
        raise ScenarioError(f"{path}: {exc.size} bytes, larger than any {what} (at most {limit // 2**20} MiB)") \
            from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > limit:
        raise ScenarioError(f"{path}: larger than any {what} (at most {limit // 2**20} MiB)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}); TOML files are UTF-8") from None


class ScenarioError(ValueError):
    """A scenario field is missing, malformed, or breaks an assumption of the paper."""


def depth(value: Any, limit: int = MAX_DEPTH) -> int:
    """How deep tables and arrays nest in a parsed tree (stops counting past `limit`)."""
    level, layer = 0, [value] if isinstance(value, (dict, list)) else []
    while layer and level <= limit:
        level += 1
        layer = [v for x in layer for v in (x.values() if isinstance(x, dict) else x) if isinstance(v, (dict, list))]
    return level


def parse_toml(text: str, source: str) -> dict:
    """A TOML document as a dict; ScenarioError (one line) when it is not TOML or nests too deep."""
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:   # ValueError: an integer of > 4300 digits
        raise ScenarioError(f"{source}: not valid TOML: {str(exc).split(';')[0][:200]}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML: arrays or tables nested too deep") from None
    if depth(data) > MAX_DEPTH:
        raise ScenarioError(f"{source}: arrays or tables nested deeper than {MAX_DEPTH} levels")
    return data


class Reader:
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
            raise self.fail(path, f"must be a number, got {show(value)}")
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
                raise self.fail(path, f"must hold numbers only, got {show(v)}")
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


def _digits(value: int) -> str:
    """A huge integer, shown by its size (str() of one past 4300 digits raises)."""
    return f"an integer of ~{int(value.bit_length() * 0.30103) + 1} digits" if abs(value) > 10**30 else str(value)


def show(value: Any) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else type(value).__name__


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


def missing(rd: Reader, path: str) -> Any:
    raise rd.fail(path, "missing field")


def int_list(rd: Reader, table: dict, key: str, path: str, length: int, minimum: int,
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
