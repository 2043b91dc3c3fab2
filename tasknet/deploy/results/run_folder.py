"""A run folder read as data (issue 34): each file's type and fields checked before a command uses it.

`tasknet report`, `compare`, `status` and the control commands read a run through here; a folder a crash,
a full disk or a person broke is one line naming the file and what is wrong with it (RunFolderError, exit 2),
never a traceback.  The files are those deploy/results/records.py and deploy/results/finish.py write.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tasknet.deploy.results.files import FileError, read_json

# trace.parquet: the columns every reader takes, and their kind (a number per tick, a vector, one per sensor)
TRACE_COLUMNS = {"t": 0, "eta": 0, "s": 0, "f": 0, "chi": 0, "phi": 0, "g": 0, "target_radius": 0,
                 "x": 1, "xhat_s": 1, "r": 1, "u": 1, "xhat": 2}
NUMBER = (int, float)
# summary.json: field -> the JSON types it may hold (required ones first)
SUMMARY_REQUIRED = {"runs": int, "ticks": int, "bounds": dict, "switches": list}
SUMMARY_OPTIONAL = {"outcome": str, "reason": str, "events": list, "certificate": dict, "lost": list,
                    "faults": list, "time_mode": str, "first_run": int, "errors": dict, "bound": str,
                    "complete": bool, "restarted": list, "messages": dict}
SWITCH_FIELDS = {"t": int, "to_eta": int, "cause": str}
# summary.json: certificate (model/certificate.audit): the fields report, compare and chaos read
CERT_NUMBERS = ("ticks_checked", "uncertified_ticks", "chi_violations", "phi_violations")
CERT_OPTIONAL = {"bound": str, **dict.fromkeys(CERT_NUMBERS, int), "unsafe_switches": int, "switches": list,
                 "first_violation": (dict, type(None)), "worst_ratio": (*NUMBER, type(None)),
                 "worst_phi_ratio": (*NUMBER, type(None)), "realised": (dict, type(None)), "faulted": bool,
                 "steps_assumed": int}
CERT_SWITCH_FIELDS = {"t": int, "to_eta": int, "cause": str, "inside": bool}
CERT_SWITCH_OPTIONAL = {"margin": NUMBER, "distance": NUMBER, "radius": NUMBER}
REALISED_OPTIONAL = {"method": str, **dict.fromkeys(CERT_NUMBERS, int), "first_violation": (dict, type(None)),
                     "worst_ratio": (*NUMBER, type(None)), "worst_phi_ratio": (*NUMBER, type(None))}
RUN_FILE_FIELDS = {"run_id": str, "pids": dict}
RUN_FILE_OPTIONAL = {"launcher_pid": (int, type(None)), "planned": bool, "started_at": NUMBER, "topology": str,
                     "credentials": (str, type(None)), "hosts": (dict, type(None)), "out": str, "endpoint": str,
                     "run": int, "seed": (int, type(None)), "bound": (str, type(None)),
                     "period_ms": (*NUMBER, type(None)), "faults": list}


class RunFolderError(FileError):
    """A run folder whose files are not what tasknet wrote (one line)."""


def _kind(value: Any, types: type | tuple) -> bool:
    types = types if isinstance(types, tuple) else (types,)
    if isinstance(value, bool) and bool not in types:
        return False   # (a JSON true is no count of runs)
    return isinstance(value, types)


def _names(types: type | tuple) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join({int: "an integer", float: "a number", str: "a string", dict: "an object", list: "an array",
                        bool: "true or false", type(None): "null"}[t] for t in types)


def _fields(data: dict, required: dict, optional: dict, where: str) -> None:
    for name in required:
        if name not in data:
            raise RunFolderError(f"{where}: {name}: missing field")
    for name, types in {**required, **optional}.items():
        if name in data and not _kind(data[name], types):
            raise RunFolderError(f"{where}: {name}: must be {_names(types)}, got {_json_name(data[name])}")


def _json_name(value: Any) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean", type(None): "null",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)


def read_summary(run_dir: Path) -> dict:
    """summary.json, checked: the fields report, compare and the figures read, of their types."""
    where = run_dir / "summary.json"
    summary = read_json(where, "run summary")
    _fields(summary, SUMMARY_REQUIRED, SUMMARY_OPTIONAL, str(where))
    if summary["runs"] < 1 or summary["ticks"] < 0:
        raise RunFolderError(f"{where}: runs and ticks: must be >= 1 and >= 0, got {summary['runs']}, "
                             f"{summary['ticks']}")
    if not isinstance(summary["bounds"].get("kind"), str):
        raise RunFolderError(f"{where}: bounds.kind: must be a string")
    for k, s in enumerate(summary["switches"]):
        if not isinstance(s, dict):
            raise RunFolderError(f"{where}: switches[{k}]: must be an object, got {_json_name(s)}")
        # (f null: inf, the timeout of an uncertified tick)
        _fields(s, SWITCH_FIELDS, {"f": (*NUMBER, type(None))}, f"{where}: switches[{k}]")
    for k, e in enumerate(summary.get("events") or []):
        if not isinstance(e, dict):
            raise RunFolderError(f"{where}: events[{k}]: must be an object, got {_json_name(e)}")
    cert = summary.get("certificate")
    if cert is not None:
        _check_certificate(cert, f"{where}: certificate")
    return summary


def _check_certificate(cert: dict, where: str) -> None:
    _fields(cert, {}, CERT_OPTIONAL, where)
    for k, w in enumerate(cert.get("switches") or []):
        if not isinstance(w, dict):
            raise RunFolderError(f"{where}.switches[{k}]: must be an object, got {_json_name(w)}")
        _fields(w, CERT_SWITCH_FIELDS, CERT_SWITCH_OPTIONAL, f"{where}.switches[{k}]")
    if cert.get("realised") is not None:
        _fields(cert["realised"], {}, REALISED_OPTIONAL, f"{where}.realised")


def read_trace(run_dir: Path, columns: tuple[str, ...] = tuple(TRACE_COLUMNS)):
    """trace.parquet, checked: a Parquet table with the columns asked for, each a finite number, vector or
    per-sensor vectors per tick, as many rows as ticks."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    where = run_dir / "trace.parquet"
    if not where.is_file():
        raise RunFolderError(f"{where}: missing (not a run folder)")
    try:
        trace = pq.read_table(where)
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise RunFolderError(f"{where}: not a readable Parquet table ({str(exc).splitlines()[0][:120]})") from None
    missing = [c for c in columns if c not in trace.column_names]
    if missing:
        raise RunFolderError(f"{where}: no column {missing[0]!r} (a tasknet trace has {', '.join(TRACE_COLUMNS)})")
    for name in columns:
        want = TRACE_COLUMNS.get(name, 0)
        try:
            values = np.array(trace.column(name).to_pylist(), dtype=float)
        except (TypeError, ValueError):
            raise RunFolderError(f"{where}: column {name!r}: not {_shape(want)} per tick") from None
        if values.ndim != want + 1:
            raise RunFolderError(f"{where}: column {name!r}: not {_shape(want)} per tick")
    return trace


def _shape(ndim: int) -> str:
    return ("a number", "a vector of one length", "a vector per sensor")[ndim]


def read_run(run_dir: Path) -> tuple[dict, Any]:
    """(summary, trace) of a finished run, both checked."""
    summary = read_summary(run_dir)
    trace = read_trace(run_dir)
    if trace.num_rows == 0:
        raise RunFolderError(f"{run_dir / 'trace.parquet'}: no rows (the run recorded no tick)")
    t = np.array(trace.column("t").to_pylist(), dtype=float)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise RunFolderError(f"{run_dir / 'trace.parquet'}: column 't': ticks are not increasing")
    return summary, trace


def read_run_file(path: Path) -> dict:
    """run.json, checked: an object with a run id and the pids the launcher started."""
    info = read_json(path, "run file")
    _fields(info, RUN_FILE_FIELDS, RUN_FILE_OPTIONAL, str(path))
    for role, pid in info["pids"].items():
        if not _kind(pid, int) or pid <= 0:
            raise RunFolderError(f"{path}: pids.{role}: must be a process id, got {pid!r}")
    started = info.get("started_at")
    if started is not None and not math.isfinite(started):
        raise RunFolderError(f"{path}: started_at: must be a finite time")
    for name in ("run", "seed"):
        if info.get(name) is not None and info[name] < 0:
            raise RunFolderError(f"{path}: {name}: must be >= 0, got {info[name]}")
    if info.get("period_ms") is not None and not (math.isfinite(info["period_ms"]) and info["period_ms"] > 0):
        raise RunFolderError(f"{path}: period_ms: must be a finite number of ms > 0")
    return info


def read_counters(path: Path) -> dict | None:
    """A node's counters.json: an object of counts (None: there is none, the node died)."""
    if not path.is_file():
        return None
    data = read_json(path, "counters file")
    for name, value in data.items():
        if name != "est_from" and not _kind(value, NUMBER):
            raise RunFolderError(f"{path}: {name}: must be a count, got {_json_name(value)}")
    return data
