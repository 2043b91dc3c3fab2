"""Per-process records: rows buffered and written as small msgpack part files.

Each flush writes one complete file (`part-00000.msgpack`: a list of row maps, via a temporary
name and an atomic rename), so a killed process loses at most its last unflushed batch and never
leaves a half-written file behind.  msgpack, not Parquet, in the nodes: a node then never imports
pyarrow (~0.2 s of CPU and ~35 MB each, paid by 300 processes at once right after tick 0 in a large
cluster) and a flush costs well under a millisecond; the launcher reads the parts into pyarrow
tables (`read_records`) and writes the run's Parquet trace.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import msgpack

from tasknet.bus.clock import stagger
from tasknet.bus.record_rows import RowLimits, check_row, role_of
from tasknet.model.validate import NotARegularFile, TooLarge, regular_bytes

PATTERN = "part-*.msgpack"


class RecordWriter:
    """Rows flushed every batch_rows or max_age_s, whichever first, counted from a batch's first row and
    staggered per process (bus/clock.stagger: the processes' flushes spread, not all at one tick)."""

    def __init__(self, directory: Path, batch_rows: int = 100, max_age_s: float = 1.0) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        phase = stagger(str(self.directory))
        self.batch_rows = batch_rows + int(phase * batch_rows / 2) if batch_rows > 1 else batch_rows
        self.max_age_s = max_age_s * (1 - phase / 2)
        self._rows: list[dict[str, Any]] = []
        # a restarted process appends to what its earlier incarnation wrote
        self._part = 1 + max((int(p.stem.split("-")[1]) for p in self.directory.glob(PATTERN)), default=-1)
        self._since = time.monotonic()
        self.rows_written = 0

    def append(self, row: dict[str, Any]) -> None:
        rows = self._rows
        if not rows:   # (the age of a batch, not of the writer: a long start-up is no reason to flush)
            self._since = time.monotonic()
        rows.append(row)
        if len(rows) >= self.batch_rows or time.monotonic() - self._since > self.max_age_s:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        final = self.directory / f"part-{self._part:05d}.msgpack"
        tmp = final.with_suffix(".tmp")
        tmp.write_bytes(msgpack.packb(self._rows, use_bin_type=True))
        os.replace(tmp, final)
        self._part += 1
        self.rows_written += len(self._rows)
        self._rows = []

    def close(self) -> None:
        self.flush()


def _parts(directory: Path) -> list[Path]:
    return sorted(Path(directory).glob(PATTERN))


class RecordsError(ValueError):
    """A part file that is not what a records writer wrote (truncated, not msgpack, not rows): one line."""


MAX_PART_BYTES = 64 * 2**20        # a part holds about 100 rows: kilobytes; a larger one is no records file
MAX_ROWS = 4_000_000               # rows of one process: a restarted sensor appends, and events add up


def read_rows(directory: Path, limits: RowLimits | None = None) -> list[dict[str, Any]]:
    """Every row of one process's complete part files, in order, each checked: the parts are regular files of at
    most MAX_PART_BYTES (never a fifo or a device, which would hang the reader or fill its memory), and each row is
    what the role of `directory` writes (bus/record_rows.py), against the run's `limits` when given.  RecordsError
    names the part, the row and the field."""
    role = role_of(Path(directory).name)
    rows: list[dict[str, Any]] = []
    for part in _parts(directory):
        try:
            got = msgpack.unpackb(regular_bytes(str(part), MAX_PART_BYTES), raw=False)
        except NotARegularFile:
            raise RecordsError(f"{part}: not a regular file (a records part is one)") from None
        except TooLarge as exc:
            raise RecordsError(f"{part}: {exc.size} bytes; a records part holds at most {MAX_PART_BYTES}") from None
        except (ValueError, msgpack.UnpackException, OSError) as exc:   # (ExtraData, FormatError are ValueErrors)
            raise RecordsError(f"{part}: not a records file (truncated, or not msgpack: "
                               f"{exc.__class__.__name__})") from None
        if not isinstance(got, list):
            raise RecordsError(f"{part}: not a records file (a part holds an array of rows)")
        for k, row in enumerate(got):
            why = check_row(row, role, limits)
            if why:
                raise RecordsError(f"{part}: row {k}: {why}")
        rows.extend(got)
        if len(rows) > MAX_ROWS:
            raise RecordsError(f"{directory}: more than {MAX_ROWS} rows: no process of a run writes that many")
    return rows


def count_rows(directory: Path) -> int:
    """How many rows a process has written so far (complete part files only)."""
    return len(read_rows(directory)) if Path(directory).exists() else 0


def read_records(directory: Path, limits: RowLimits | None = None):
    """All complete part files of one process, in order, as a pyarrow Table (None if it wrote nothing)."""
    import pyarrow as pa

    rows = read_rows(directory, limits)
    return pa.Table.from_pylist(rows) if rows else None
