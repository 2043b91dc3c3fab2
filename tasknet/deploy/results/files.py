"""One reading path for every file a command takes, one writing path for every folder it writes.

Every file a person or a broken disk can hand a command -- a scenario, a faults or hosts file, a run folder's
run.json, summary.json or counters.json, a credential -- is read here: a regular file (never /dev/zero, a
fifo or a folder), at most a size limit, UTF-8, nested at most MAX_DEPTH levels, of the type expected.  Any
failure is a FileError naming the file in one line (the CLI prints it, exit 2).  Output folders go through
`out_folder`: refused before any work when they are system folders, not folders, not writable, or hold
something other than the command's own earlier output.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from tasknet.model.validate import MAX_DEPTH, MAX_SCENARIO_BYTES, ScenarioError, depth, parse_toml, read_text_file

MAX_JSON_BYTES = 64 * 2**20     # a run's summary.json (paper, 100 runs: ~0.3 MB)
SYSTEM_FOLDERS = ("/", "/bin", "/boot", "/dev", "/etc", "/lib", "/lib32", "/lib64", "/proc", "/root", "/run",
                  "/sbin", "/srv", "/sys", "/usr", "/var", "/tmp", "/home", "/opt", "/mnt", "/media")
SYSTEM_TREES = ("/dev", "/proc", "/sys", "/boot", "/etc", "/usr", "/bin", "/sbin", "/lib", "/lib64")


class FileError(ScenarioError):
    """A file or folder a command was given is not what it must be (one line naming it)."""


def read_toml(path: str | Path, what: str, limit: int = MAX_SCENARIO_BYTES) -> dict:
    """A TOML file of at most `limit` bytes as a dict (`what` names it in errors: "faults file", ...)."""
    return parse_toml(_text(path, what, limit), str(path))


def read_json(path: str | Path, what: str, kind: type = dict, limit: int = MAX_JSON_BYTES) -> Any:
    """A JSON file holding a `kind` (dict or list); FileError naming the file and what is wrong."""
    text = _text(path, what, limit)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except (RecursionError, ValueError):
        raise FileError(f"{path}: not valid JSON (nested too deep or a number too long)") from None
    if not isinstance(data, kind):
        raise FileError(f"{path}: a {what} holds a JSON {_json_type(kind)}, got {_json_type(type(data))}")
    if depth(data) > MAX_DEPTH:
        raise FileError(f"{path}: nested deeper than {MAX_DEPTH} levels")
    return data


def _text(path: str | Path, what: str, limit: int) -> str:
    try:
        return read_text_file(str(path), what, limit)
    except ScenarioError as exc:
        raise FileError(str(exc)) from None


def _json_type(kind: type) -> str:
    return {dict: "object", list: "array", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null"}.get(kind, kind.__name__)


def is_system_folder(path: Path) -> bool:
    """A folder of the system (or inside /dev, /proc, ...): never a place to write a run."""
    where = str(path.resolve())
    return where in SYSTEM_FOLDERS or any(where.startswith(tree + "/") for tree in SYSTEM_TREES)


def out_folder(value: str | Path, flag: str = "--out", replaces: tuple[str, ...] = ()) -> Path:
    """The folder a command writes, made now: refused (FileError) when it is a system folder, not a folder, not
    writable, or not empty -- unless it holds `replaces` (a file that marks the command's own earlier output,
    e.g. summary.json of a finished run it may write again) and no live launcher."""
    out = Path(value)
    try:   # (stat, listing and making it may each be refused: a folder of another user's)
        if is_system_folder(out):
            raise FileError(f"{flag}: {out} is a system folder; write runs to a folder of your own")
        if out.exists() and not out.is_dir():
            raise FileError(f"{flag}: {out} exists and is not a folder")
        if out.is_dir() and any(out.iterdir()):
            earlier = replaces and any((out / name).is_file() for name in replaces)
            if not earlier:
                raise FileError(f"{flag}: {out} is not empty (and not an earlier run of this command); use a new "
                                f"or empty folder")
            live = _live_launcher(out)
            if live:
                raise FileError(f"{flag}: {out} is a run in progress ({live}); use another folder")
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".tasknet-write-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise FileError(f"{flag}: cannot write to {out}: {exc.strerror or exc}") from None
    return out


def _live_launcher(out: Path) -> str | None:
    from tasknet.deploy.cli.remote import launcher_alive

    try:
        info = read_json(out / "run.json", "run file") if (out / "run.json").is_file() else None
    except FileError:
        return None
    if info and info.get("planned"):
        return None
    return f"its launcher, pid {info.get('launcher_pid')}, still runs" if info and launcher_alive(info) else None
