"""The package: one top-level import name over the repository's folders, the same in a checkout, an editable
install and the wheel; the scenarios inside it; a clean build."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import tomllib
import venv
from pathlib import Path

import pytest

from cluster_helpers import ROOT
from tasknet import native


def test_every_module_has_one_file_inside_the_package_and_the_top_level_folders_are_links_to_it():
    import importlib

    import tasknet

    assert [Path(p) for p in tasknet.__path__] == [ROOT / "tasknet"]     # no __path__ added to
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    for name in packages[1:]:
        folder = ROOT / "tasknet" / Path(*name.split(".")[1:])
        assert folder.is_dir() and not folder.is_symlink(), name          # the files themselves
        if "." not in name.removeprefix("tasknet."):                       # the project's top-level layout
            top = ROOT / name.removeprefix("tasknet.")
            assert top.is_symlink() and top.resolve() == folder, name
        if (folder / "__init__.py").is_file():
            assert Path(importlib.import_module(name).__file__) == folder / "__init__.py"
    import tasknet.model.system as system

    assert Path(system.__file__) == ROOT / "tasknet" / "model" / "system.py"   # (unresolved: one name)
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("tasknet.tests")                         # the tests are not part of it


def test_every_package_on_disk_is_in_the_wheel():
    """pyproject.toml lists every folder of tasknet/ that holds an __init__.py (a new one left out installs a wheel
    that cannot import it: model/kinds/ did, 2026-12-25), and each package it lists is a folder (data ones too)."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "tasknet").rglob("__init__.py")}
    assert on_disk <= listed, sorted(on_disk - listed)
    assert all((ROOT / name.replace(".", "/")).is_dir() for name in listed)


def test_asking_what_is_compiled_switches_nothing_on():
    before = list(sys.meta_path)
    native.fresh_modules(), native.status()
    assert sys.meta_path == before


@pytest.mark.cluster
def test_the_wheel_installs_tasknet_alone_and_runs_a_shipped_scenario_outside_the_repo(tmp_path):
    # (a checkout on PYTHONPATH would be found, and pip would take it for an installed tasknet)
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", str(ROOT), "-w",
                            str(tmp_path / "dist")], capture_output=True, text=True, timeout=600, env=clean)
    assert built.returncode == 0, built.stderr[-2000:]
    assert "Deprecat" not in built.stdout + built.stderr   # (an SPDX license string, no legacy fields)
    (wheel,) = (tmp_path / "dist").glob("tasknet-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    # its dependencies are this venv's (a path line only: this venv's .pth files -- its editable tasknet among
    # them -- are not read), so the wheel alone is installed (installing every dependency again took ~50 s; that
    # they install is what `make test`'s own bootstrap does)
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, env=clean).stdout.strip()
    (Path(site) / "_tasknet_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], capture_output=True,
                               text=True, timeout=900, env=clean)
    assert installed.returncode == 0, installed.stderr[-2000:]
    away = tmp_path / "elsewhere"
    away.mkdir()
    tops = subprocess.run([str(py), "-c", "import importlib.metadata as m; "
                           "print(m.distribution('tasknet').read_text('top_level.txt'))"],
                          capture_output=True, text=True, cwd=away, env=clean)
    assert tops.stdout.split() == ["tasknet"]
    for name in ("model", "bus", "deploy"):   # nobody's `model` or `bus` is shadowed
        probe = subprocess.run([str(py), "-c", f"import {name}"], capture_output=True, text=True, cwd=away, env=clean)
        assert probe.returncode != 0 and "No module named" in probe.stderr
    up = subprocess.run([str(env_dir / "bin" / "tasknet"), "up", "small", "--no-rerun", "--out", "run"],
                        capture_output=True, text=True, cwd=away, timeout=300, env=clean)
    assert up.returncode == 0, up.stderr[-2000:]
    assert json.loads((away / "run" / "summary.json").read_text())["outcome"] == "complete"
    bad = subprocess.run([str(env_dir / "bin" / "tasknet"), "check", "nosuch"], capture_output=True, text=True,
                         cwd=away, env=clean)
    assert bad.returncode == 2 and "nor a shipped scenario (paper-n100, paper-n300, paper, small)" in bad.stderr
