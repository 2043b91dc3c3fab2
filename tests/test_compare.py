"""`tasknet compare BASELINE RUN` (issue 13): a fault run against its fault-free baseline."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cluster_helpers import ROOT, run_up
from conftest import SMALL


def _tasknet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


@pytest.mark.cluster
def test_compare_a_fault_run_with_its_baseline(tmp_path):
    base = tmp_path / "base"
    assert _tasknet("simulate", str(SMALL), "--runs", "1", "--out", str(base), "--no-figures").returncode == 0
    faults = tmp_path / "f.toml"
    faults.write_text('[[faults]]\ntick = 20\naction = "kill"\nnode = "sensor/3"\n'
                      '[[faults]]\ntick = 40\naction = "cut"\nnode = "sensor/1"\npeer = "sensor/2"\n')
    run = tmp_path / "run"
    assert run_up(SMALL, run, "--no-rerun", "--faults", str(faults)).returncode == 0
    done = _tasknet("compare", str(base), str(run))
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "faults in the run: t=20 kill sensor/3; t=40 cut sensor/1" in out
    assert "to eta 1" in out and "estimation of s(t)" in out and "tracking" in out
    est = next(line for line in out.splitlines() if "estimation of s(t)" in line)
    assert float(est.split()[-2].rstrip("x")) > 1.0   # the faults cost something somewhere
    assert "sensor/3" in next(line for line in out.splitlines() if "without an estimate" in line)  # killed at 20
    assert (run / "figures" / "compare.png").stat().st_size > 10_000
    figure = tmp_path / "cmp.svg"
    assert _tasknet("compare", str(base), str(run), "--figure", str(figure)).returncode == 0 and figure.exists()


@pytest.mark.cluster
def test_compare_refuses_runs_of_different_scenarios_in_one_line(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert _tasknet("simulate", "small", "--runs", "1", "--out", str(a), "--no-figures").returncode == 0
    other = tmp_path / "other.toml"
    other.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [60, 90]"))
    assert _tasknet("simulate", str(other), "--runs", "1", "--out", str(b), "--no-figures").returncode == 0
    done = _tasknet("compare", str(a), str(b))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert "runs of different scenarios" in done.stderr and "differ" in done.stderr
    done = _tasknet("compare", str(a), str(tmp_path))
    assert done.returncode == 2 and "not a run directory" in done.stderr
