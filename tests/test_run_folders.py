"""Run folders read as untrusted data (issue 42): a record part that is a fifo or a device, an edited row, a deleted
part -- `replay`, `report`, `status` and the API say in one line what is wrong, or what they could not compare,
and never hang, fill the memory or call a run they did not compare equal."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest

from cluster_helpers import ROOT, SMALL, cluster
from tasknet import Cluster
from tasknet.bus.record_rows import RowLimits
from tasknet.bus.records import RecordsError, read_rows
from tasknet.model.system import load_scenario

pytestmark = pytest.mark.cluster


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """One finished lock-step run of the small scenario (copied before each edit)."""
    out = tmp_path_factory.mktemp("run") / "run"
    done = cluster(SMALL, out).start().wait(300)
    assert done.outcome == "complete", done.stderr
    return out


def _copy(finished: Path, tmp_path: Path) -> Path:
    run = tmp_path / "edited"
    shutil.copytree(finished, run, symlinks=True)
    return run


def _tasknet(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def _one_line(done: subprocess.CompletedProcess, says: str, code: int = 2) -> None:
    assert done.returncode == code, done.stdout + done.stderr
    err = done.stderr.strip()
    assert "Traceback" not in done.stderr and err.count("\n") == 0 and says in err, done.stderr


def _edit_row(run: Path, role: str, index: int, **fields) -> Path:
    """Row `index` of the first part holding that many (a run held at its start writes a short part there)."""
    for part in sorted((run / "records" / role).glob("part-*.msgpack")):
        rows = msgpack.unpackb(part.read_bytes(), raw=False)
        if len(rows) > index:
            break
    rows[index].update(fields)
    part.write_bytes(msgpack.packb(rows, use_bin_type=True))
    return part


def test_the_run_replays_equal_before_anything_is_edited(finished):
    done = _tasknet("replay", str(finished))
    assert done.returncode == 0 and "replay: equal to 1e-09" in done.stdout, done.stdout + done.stderr


@pytest.mark.parametrize("what", ["fifo", "device"])
def test_a_part_that_is_no_file_is_refused_at_once(finished, tmp_path, what):
    run = _copy(finished, tmp_path)
    bad = run / "records" / "center" / "part-99999.msgpack"
    if what == "fifo":
        os.mkfifo(bad)
    else:
        bad.symlink_to("/dev/zero")
    for command in (["replay", str(run)], ["status", str(run)]):   # (report reads a finished run's trace)
        _one_line(_tasknet(*command, timeout=30), "part-99999.msgpack: not a regular file")
    net = Cluster(SMALL, out=tmp_path / "other")
    net.out = run   # (the API's tick() reads the same records)
    with pytest.raises(RecordsError, match="not a regular file"):
        net.tick()


@pytest.mark.parametrize(("role", "fields", "says"), [
    ("center", {"t": 10 ** 9}, "row 3: t: 1000000000 is out of range"),
    ("center", {"eta": 7}, "row 3: eta: 7 is out of range"),
    ("plant", {"x": [0.0, float("inf"), 0.0]}, "row 3: x: must be 3 finite numbers"),
    ("plant", {"u": [float("nan")]}, "row 3: u: must be 1 finite numbers"),
    ("sensor-2", {"xhat": {"a": 1}}, "row 3: xhat: must be 3 numbers"),
    ("center", {"src": "two"}, "row 3: src: must be [sensor, tick]"),
])
def test_an_edited_row_is_refused_naming_the_part_the_row_and_the_field(finished, tmp_path, role, fields, says):
    run = _copy(finished, tmp_path)
    part = _edit_row(run, role, 3, **fields)
    _one_line(_tasknet("replay", str(run)), f"{part.name}: {says}")
    with pytest.raises(RecordsError, match=says.replace("[", r"\[")):
        read_rows(part.parent, RowLimits.of(load_scenario(SMALL)))


def test_a_row_that_is_not_a_map_is_refused(finished, tmp_path):
    run = _copy(finished, tmp_path)
    part = sorted((run / "records" / "plant").glob("part-*.msgpack"))[0]
    rows = msgpack.unpackb(part.read_bytes(), raw=False)
    rows[0] = [1, 2, 3]
    part.write_bytes(msgpack.packb(rows, use_bin_type=True))
    _one_line(_tasknet("replay", str(run)), "row 0: a row must be a map")


def test_the_plants_last_part_deleted_is_not_compared_and_not_equal(finished, tmp_path):
    run = _copy(finished, tmp_path)
    sorted((run / "records" / "plant").glob("part-*.msgpack"))[-1].unlink()
    done = _tasknet("replay", str(run))
    assert done.returncode == 1, done.stdout + done.stderr
    assert "not compared: the plant's rows of ticks" in done.stdout and "are missing" in done.stdout
    assert "replay: equal" not in done.stdout
    got = json.loads(_tasknet("replay", str(run), "--json").stdout)
    assert not got["held"] and got["not_compared"]


def test_a_seed_that_is_not_an_integer_is_refused(finished, tmp_path):
    run = _copy(finished, tmp_path)
    summary = json.loads((run / "summary.json").read_text())
    summary["seed"] = summary["seed"] + 0.5
    (run / "summary.json").write_text(json.dumps(summary))
    _one_line(_tasknet("replay", str(run)), "seed: must be an integer")
