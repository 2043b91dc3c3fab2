"""Per-process records: rows buffered and written as small Parquet part files.

Each flush writes one complete file (`part-00000.parquet`, via a temporary
name and an atomic rename), so a killed process loses at most its last
unflushed batch and never leaves a half-written file behind.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any


class RecordWriter:
    def __init__(self, directory: Path, batch_rows: int = 1000, max_age_s: float = 1.0) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.batch_rows = batch_rows
        self.max_age_s = max_age_s
        self._rows: list[dict[str, Any]] = []
        # a restarted process appends to what its earlier incarnation wrote
        self._part = 1 + max((int(p.stem.split("-")[1]) for p in self.directory.glob("part-*.parquet")), default=-1)
        self._since = time.monotonic()
        self.rows_written = 0

    def append(self, row: dict[str, Any]) -> None:
        self._rows.append(row)
        if len(self._rows) >= self.batch_rows or time.monotonic() - self._since > self.max_age_s:
            self.flush()

    def flush(self) -> None:
        self._since = time.monotonic()
        if not self._rows:
            return
        import pyarrow as pa  # here, not at start-up: 32 processes import it after tick 0
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self._rows)
        final = self.directory / f"part-{self._part:05d}.parquet"
        tmp = final.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, final)
        self._part += 1
        self.rows_written += len(self._rows)
        self._rows = []

    def close(self) -> None:
        self.flush()


def read_records(directory: Path):
    """All complete part files of one process, in order, as a pyarrow Table (None if it wrote nothing)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = sorted(Path(directory).glob("part-*.parquet"))
    if not parts:
        return None
    return pa.concat_tables([pq.read_table(p) for p in parts], promote_options="default")
