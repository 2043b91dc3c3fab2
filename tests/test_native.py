"""The compiled hot path (tasknet/native.py): an extension is imported only while its source is the one
it was built from, TASKNET_PURE=1 turns it off, and the interpreted sources still run the cluster."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from cluster_helpers import ROOT, SMALL, assert_matches_engine, summary, up_command
from tasknet import native

pytest.importorskip("Cython")

PROBE = ("from tasknet import native; native.install(); import tasknet.bus.clock as m, tasknet.bus.keys as k; "
         "print(m.__file__); print(k.__file__); print(native.status()); print(native.compiled_modules())")


def _probe(where, **env) -> list[str]:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={**os.environ, "TASKNET_NATIVE_DIR": str(where), **env})
    return out.stdout.splitlines()


@pytest.mark.cluster
def test_a_fresh_build_is_imported_a_changed_source_is_not(tmp_path):
    where = tmp_path / "native"
    assert native.build(where, modules=("bus.clock",)) == 1
    assert native.build(where, modules=("bus.clock",)) == 0          # unchanged: nothing rebuilt
    clock, keys, status, compiled = _probe(where)
    assert clock.startswith(str(where)) and clock.endswith(".so")
    assert keys.endswith("bus/keys.py")                               # not built: its source
    assert status == f"hot path compiled (1 of {len(native.HOT)} modules)" and compiled == "['bus.clock']"

    clock, *_ = _probe(where, TASKNET_PURE="1")
    assert clock.endswith("bus/clock.py")

    manifest = json.loads((where / native.MANIFEST).read_text())
    manifest["modules"]["bus.clock"]["sha256"] = "0" * 64           # as if bus/clock.py were edited since
    (where / native.MANIFEST).write_text(json.dumps(manifest))
    clock, _, status, compiled = _probe(where)
    assert clock.endswith("bus/clock.py") and compiled == "[]"
    assert status == "hot path interpreted (not built: make native)"
    assert native.build(where, modules=("bus.clock",)) == 1          # the build catches up


@pytest.mark.cluster
def test_a_build_for_another_interpreter_is_ignored(tmp_path):
    where = tmp_path / "native"
    native.build(where, modules=("bus.clock",))
    manifest = json.loads((where / native.MANIFEST).read_text())
    manifest["abi"] = "cpython-39-linux"
    (where / native.MANIFEST).write_text(json.dumps(manifest))
    assert _probe(where)[0].endswith("bus/clock.py")


@pytest.mark.cluster
def test_the_interpreted_sources_reproduce_the_engine_too(tmp_path, small):
    out = tmp_path / "pure"
    proc = subprocess.run(up_command(SMALL, out, "--no-rerun"), capture_output=True, text=True, cwd=ROOT,
                          timeout=300, env={**os.environ, "TASKNET_PURE": "1"})
    assert proc.returncode == 0, proc.stderr
    assert "hot path interpreted (TASKNET_PURE=1)" in proc.stdout
    assert summary(out)["outcome"] == "complete"
    assert_matches_engine(out, small, run=0)
