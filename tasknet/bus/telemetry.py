"""Rerun telemetry: every process joins one recording (recording id = run id).

Rows are buffered per entity and sent with `send_columns` every `batch`
ticks (one `rr.log` per tick per process is far too slow for 30 processes on
2 cores).  `import rerun` costs ~0.35 s of CPU, so it happens on a background
thread: the control loop never waits for telemetry, and rows logged before
the connection is up are sent with the next batch.  `close()` sends
everything, flushes and disconnects, so a normal end or SIGTERM loses nothing.

A sensor's rows may instead go over the bus to the launcher, whose recorder
logs them into the same recording (RelayedTelemetry, `tasknet up
--sensor-telemetry relay`, the default): one Rerun connection instead of 31,
for the same recording (README, "Performance").
"""

from __future__ import annotations

import gc
import logging
import threading
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np

log = logging.getLogger("tasknet.telemetry")

APP_ID = "tasknet"
TIMELINE = "tick"


class Rows:
    """Rows buffered per (kind, entity) and sent every `batch` ticks; kinds: 'points' (2-D), 'scalar',
    'strip' (a 2-D line), 'ellipse' (centre + radius), 'text'."""

    def __init__(self, batch: int) -> None:
        self.batch = batch
        self._rows: dict[tuple[str, str], list[tuple[int, Any]]] = defaultdict(list)
        self._pending = 0
        self.rows_sent = 0
        self.go = threading.Event()   # set once the run has started: start-up CPU goes to reaching tick 0

    @property
    def enabled(self) -> bool:
        raise NotImplementedError

    def add(self, kind: str, entity: str, t: int, value: Any) -> None:
        if not self.enabled:
            return
        self._rows[(kind, entity)].append((t, value))

    def points(self, entity: str, t: int, xy: np.ndarray) -> None:
        self.add("points", entity, t, np.asarray(xy, dtype=float)[:2])

    def scalar(self, entity: str, t: int, value: float) -> None:
        self.add("scalar", entity, t, float(value))

    def strip(self, entity: str, t: int, points: np.ndarray) -> None:
        """A line through `points` (k x 2) at tick t: a trail that moves with the run."""
        self.add("strip", entity, t, np.asarray(points, dtype=float)[:, :2])

    def ellipse(self, entity: str, t: int, center: np.ndarray, radius: float) -> None:
        self.add("ellipse", entity, t, (np.asarray(center, dtype=float)[:2], float(radius)))

    def text(self, entity: str, t: int, message: str, level: str = "INFO") -> None:
        self.add("text", entity, t, (message, level))

    def end_tick(self) -> None:
        """Call once per tick: sends the buffers every `batch` ticks once the link is up."""
        self._pending += 1
        if self._pending >= self.batch and self._can_send():
            self.send()

    def _can_send(self) -> bool:
        return True

    def send_now(self) -> None:
        """Send what is buffered, not waiting for the batch (a held run shows everything up to its hold)."""
        if self._can_send():
            self.send()

    def send(self) -> None:
        raise NotImplementedError


class RelayedTelemetry(Rows):
    """A sensor's rows published on the bus (tel/<role>, one message per entity and batch) for the launcher's
    recorder to log into the recording (deploy/launch/recorder.py): no Rerun stream, gRPC connection and threads of
    its own.  Points, scalars and text only (what a sensor logs)."""

    def __init__(self, publish: Callable[[bytes], None], role: str, batch: int = 50) -> None:
        super().__init__(batch)
        self.publish = publish
        self.role = role

    @property
    def enabled(self) -> bool:
        return True

    def send(self) -> None:
        from tasknet.bus.codec import TEL_KINDS, TEL_ROWS_MAX, tel_msg

        for (kind, entity), rows in self._rows.items():
            if kind not in TEL_KINDS:
                log.warning("telemetry: %s rows of %s cannot be relayed (dropped)", kind, entity)
                rows.clear()
            for first in range(0, len(rows), TEL_ROWS_MAX):
                part = rows[first:first + TEL_ROWS_MAX]
                try:
                    self.publish(tel_msg(self.role, kind, entity, [t for t, _ in part], [v for _, v in part]))
                    self.rows_sent += len(part)
                except Exception as exc:   # telemetry must never take a role down
                    log.warning("telemetry: relaying %s failed: %s", entity, exc)
            rows.clear()
        self._pending = 0

    def close(self) -> None:
        self.send()


class Telemetry(Rows):
    """A Rerun stream of this process: batched columns per entity (send_columns), rare events and static
    archetypes."""

    def __init__(self, url: str | None, run_id: str, batch: int = 50, send_properties: bool = False) -> None:
        super().__init__(batch)
        self.url = url
        self.run_id = run_id
        self._events: list[tuple[str, int, Any]] = []   # rare archetypes logged at one tick
        self._static: list[tuple[str | None, Any]] = []  # static archetypes (entity None: a blueprint), sent first
        self._rr: Any = None
        self._rec: Any = None
        self._failed = False
        self._ready = threading.Event()
        if url:
            self._thread = threading.Thread(target=self._connect, args=(send_properties,), name="rerun-connect",
                                            daemon=False)
            self._thread.start()
        else:
            self._thread = None

    def _connect(self, send_properties: bool) -> None:
        self.go.wait()
        try:
            import rerun as rr

            gc.freeze()   # rerun's ~30 000 objects live as long as the process (deploy/launch/node.py: why)

            rec = rr.RecordingStream(APP_ID, recording_id=self.run_id, send_properties=send_properties)
            rec.connect_grpc(self.url)
            self._rr, self._rec = rr, rec
        except Exception as exc:  # telemetry must never take a role down
            self._failed = True
            log.warning("rerun: cannot connect to %s: %s", self.url, exc)
        finally:
            self._ready.set()

    @property
    def enabled(self) -> bool:
        return self.url is not None and not self._failed

    def _can_send(self) -> bool:
        return self._ready.is_set()

    def forward(self, kind: str, entity: str, ticks: np.ndarray, values: Any) -> None:
        """Rows another process relayed (RelayedTelemetry), sent with this stream's next batch."""
        if self.enabled:
            self._rows[(kind, entity)].extend(zip(ticks.tolist(), values if kind == "text" else list(values)))

    def at(self, entity: str, t: int, archetype_factory: Any) -> None:
        """Log an archetype built by archetype_factory(rr) at tick t (for rare changes, e.g. s(t))."""
        if self.enabled:
            self._events.append((entity, t, archetype_factory))

    def static(self, entity: str, archetype_factory: Any) -> None:
        """Log a static archetype (built by archetype_factory(rr)) with the next batch (never blocks)."""
        if self.enabled:
            self._static.append((entity, archetype_factory))

    def blueprint(self, factory: Any) -> None:
        """Send the layout built by factory(rr) with the next batch (a later one replaces it)."""
        if self.enabled:
            self._static.append((None, factory))

    def _wait(self, timeout: float) -> bool:
        self._ready.wait(timeout)
        return self._rec is not None

    # ------------------------------------------------------------- sending

    def send(self) -> None:
        if self._rec is None:
            return
        rr = self._rr
        for entity, factory in self._static:
            if entity is None:
                self._rec.send_blueprint(factory(rr))
            else:
                self._rec.log(entity, factory(rr), static=True)
        self._static.clear()
        for entity, t, factory in self._events:
            self._rec.set_time(TIMELINE, sequence=t)
            self._rec.log(entity, factory(rr))
        self._events.clear()
        for (kind, entity), rows in self._rows.items():
            if not rows:
                continue
            ticks = np.array([t for t, _ in rows])
            values = [v for _, v in rows]
            index = [rr.TimeColumn(TIMELINE, sequence=ticks)]
            if kind == "points":
                cols = rr.Points2D.columns(positions=np.array(values))
            elif kind == "scalar":
                cols = rr.Scalars.columns(scalars=np.array(values))
            elif kind == "strip":
                cols = rr.LineStrips2D.columns(strips=values)
            elif kind == "ellipse":
                centers = np.array([c for c, _ in values])
                radii = np.array([[r, r] for _, r in values])
                cols = rr.Ellipses2D.columns(centers=centers, half_sizes=radii)
            else:
                cols = rr.TextLog.columns(text=[m for m, _ in values], level=[lv for _, lv in values])
            try:
                rr.send_columns(entity, indexes=index, columns=cols, recording=self._rec)
                self.rows_sent += len(rows)
            except Exception as exc:
                log.warning("rerun: send_columns(%s) failed: %s", entity, exc)
            rows.clear()
        self._pending = 0

    def close(self, timeout: float = 20.0) -> None:
        """Send what is buffered, flush, disconnect (the import thread is joined first)."""
        if self._thread is None:
            return
        self.go.set()
        self._thread.join(timeout)
        if self._rec is not None:
            self.send()
            try:
                self._rec.flush(timeout_sec=5.0)
                self._rec.disconnect()
            except Exception as exc:
                log.warning("rerun: flush failed: %s", exc)
        self._thread = None
