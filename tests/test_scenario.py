"""Scenario validation: every check names the field path and the reason."""

import subprocess
import sys

import numpy as np
import pytest

from conftest import PAPER, ROOT, SMALL, raw
from tasknet.deploy.cli.commands import main
from tasknet.model.system import ScenarioError, scenario_from_dict


def _set(d, path, value):
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[int(k)] if k.isdigit() else d[k]
    last = keys[-1]
    if value is DELETE:
        del d[last]
    else:
        d[int(last) if last.isdigit() else last] = value


DELETE = object()

CASES = [
    ("graph.alpha", 1.6346888780361698e-64, r"graph\.alpha: too small: lambda_c .* rounds to 1"),   # (the fuzzer's)
    ("tasks.balls.2.radius", -5, r"tasks\.balls\[2\]\.radius: must be > 0, got -5"),
    ("tasks.balls.1.center", [1.0], r"tasks\.balls\[1\]\.center: must have shape \(2\), got \(1,\)"),
    ("tasks.stage_lengths", [900, 200], r"tasks\.stage_lengths: must have one entry per stage \(balls - 1 = 3\), got 2"),
    ("tasks.stage_lengths", [900, 0, 1000], r"tasks\.stage_lengths\[1\]: must be >= 1, got 0"),
    ("tasks.dwell", [1, 1.5, 1], r"tasks\.dwell\[1\]: must be an integer, got 1.5"),
    ("tasks.schedule", [1, 15, 31], r"tasks\.schedule\[2\]: names sensor 31, but the sensors are 1\.\.30"),
    ("tasks.schedule", [1, 0, 3], r"tasks\.schedule\[1\]: must be >= 1, got 0"),
    ("plant.A", [[1.0, 0.0]], r"plant\.A: must be square, got shape \(1, 2\)"),
    ("plant.A", [[1.0, "x"], [0.0, 1.0]], r"plant\.A: must hold numbers only, got 'x'"),
    ("plant.B", [[1.0], [0.0], [0.0]], r"plant\.B: must have shape \(2, any\), got \(3, 1\)"),
    ("plant.B", DELETE, r"plant\.B: missing field"),
    ("control.K", [[0.5, 0.0], [0.0, 0.5]], r"control\.K: A \+ BK must be Schur stable \(Assumption 2\.1 \(ii\)\)"),
    ("control.K", [[-0.6, 0.0]], r"control\.K: must have shape \(2, 2\), got \(1, 2\)"),
    ("control.T_u", -1, r"control\.T_u: must be >= 0, got -1"),
    ("sensors.0.G", [[0.0], [0.0]], None),  # handled below with all groups
    ("sensors.0.C", [[1.0, 1.0, 1.0]], r"sensors\[0\]\.C: must have 2 columns \(the state dimension\), got shape \(1, 3\)"),
    ("sensors.1.G", [[0.34, 0.1], [0.54, 0.2]], r"sensors\[1\]\.G: must have shape \(2, 1\) to match C, got \(2, 2\)"),
    ("sensors.1.ids", [11, 25], r"sensors\[2\]\.ids: sensor 21 is already defined by an earlier group"),
    ("sensors.2.ids", [22, 30], r"sensors: ids must cover 1\.\.N without gaps; missing \[21\]"),
    ("graph.alpha", 0.4, r"graph\.alpha: must be in \(0, 2/lambda_max\(L\)\) = \(0, 0\.2999\d*\), got 0\.4"),
    ("graph.alpha", True, r"graph\.alpha: must be a number, got True"),
    ("graph.edges", [[1, 2], [2, 3]], r"graph\.edges: the graph is not connected \(Assumption 2\.1 \(iv\)\)"),
    ("graph.edges", [[1, 1]], r"graph\.edges\[0\]: self-loop \[1, 1\]"),
    ("graph.edges", [[1, 2], [2, 1]], r"graph\.edges\[1\]: duplicate edge \[2, 1\]"),
    ("graph.edges", [[1, 31]], r"graph\.edges\[0\]: names sensor 31, but the sensors are 1\.\.30"),
    ("graph.edges", [[1, 2, 3]], r"graph\.edges\[0\]: must be a pair \[i, j\]"),
    ("graph.positions", [[0.0, 0.0]], r"graph\.positions: must have shape \(30, 2\), got \(1, 2\)"),
    ("noise.q_w", -0.1, r"noise\.q_w: must be >= 0, got -0\.1"),
    ("noise.distribution", "gauss", r"noise\.distribution: must be one of ball, none, got 'gauss'"),
    ("estimator.L", 1.5, r"estimator\.L: must be an integer, got 1\.5"),
    ("estimator.initial_estimate", [0.0, float("nan")], r"estimator\.initial_estimate: must hold finite numbers"),
    ("initial.state", "random", r"initial\.state: must be \"polar\" or a vector of 2 numbers"),
    ("bounds.kind", "loose", r"bounds\.kind: must be one of theorem, nominal, tight, got 'loose'"),
    ("bounds.rho", 0.5, r"bounds\.rho: \(1\+rho\)\(1\+tau\) = [\d.]+ exceeds 1 \+ 1/\(3\(lambda_max\(P\)-1\)\) = [\d.]+, condition \(8\)"),
    ("bounds.gamma", 1.0, r"bounds\.gamma: must be >= gamma_0 = [\d.]+ \(condition \(8\)\), got 1\.0"),
    ("run.runs", 0, r"run\.runs: must be > 0, got 0"),
    ("run.seeed", 3, r"run\.seeed: unknown field \(expected one of runs, seed\)"),
    ("tasks.balls", [{"center": [0.0, 0.0], "radius": 1.0}], r"tasks\.balls: must list ball 0"),
]


@pytest.mark.parametrize("path,value,message", [c for c in CASES if c[2]])
def test_each_violation_names_the_field(path, value, message):
    d = raw()
    _set(d, path, value)
    with pytest.raises(ScenarioError, match="^scenarios/x\\.toml: " + message):
        scenario_from_dict(d, "scenarios/x.toml")


def test_a_minus_gc_must_be_schur():
    d = raw()
    for group in d["sensors"]:
        group["G"] = [[0.0], [0.0]]
    with pytest.raises(ScenarioError, match=r"^x: sensors: A - GC must be Schur stable \(Assumption 2\.1 \(iii\)\)"):
        scenario_from_dict(d, "x")


def test_unreachable_stage_is_reported_on_its_length():
    d = raw(SMALL)
    d["tasks"]["stage_lengths"] = [2, 80]  # one step of a single input cannot move all three states
    d["tasks"]["dwell"] = [1, 2]
    with pytest.raises(ScenarioError, match=r"tasks\.stage_lengths\[0\]: ball 1's centre is not reachable from "
                                            r"ball 0's in 1 steps"):
        scenario_from_dict(d, "x")


def test_paper_scenario_encodes_section_5(paper):
    np.testing.assert_array_equal(paper.A, [[1.01, 0.05], [0, 1.01]])
    np.testing.assert_array_equal(paper.B, np.eye(2))
    assert [c.tolist() for c in paper.C[::10]] == [[[1, 1]], [[1, 0]], [[0, 1]]]
    assert all(np.array_equal(g, [[0.34], [0.54]]) for g in paper.G)
    np.testing.assert_array_equal(paper.K, np.diag([-0.6, -0.7]))
    assert paper.T_u == 0 and paper.L == 1 and paper.alpha == 0.29
    np.testing.assert_array_equal(paper.ball_centers, [[0, 0], [450, -50], [550, 500], [50, 400]])
    np.testing.assert_array_equal(paper.ball_radii, [200, 130, 150, 120])
    assert paper.stage_lengths.tolist() == [900, 200, 1000] and paper.dwell.tolist() == [1, 1, 1]
    assert (paper.schedule + 1).tolist() == [1, 15, 30]
    assert paper.q_w == paper.q_v == 0.001 and paper.q_x == paper.q_r == 200
    assert paper.runs == 100 and paper.horizon == 2100


def test_arrays_are_read_only(paper):
    with pytest.raises(ValueError):
        paper.A[0, 0] = 3.0


def test_a_kept_scenario_is_not_parsed_again(tmp_path, monkeypatch):
    # `tasknet up` keeps its scenario; the roles it forks load the run's copy of the same text
    from tasknet.model import system

    monkeypatch.setattr(system, "_kept", None)
    kept = system.load_scenario(PAPER, keep=True)
    parsed = []
    real = system.scenario_from_dict
    monkeypatch.setattr(system, "scenario_from_dict", lambda *a: parsed.append(a) or real(*a))
    copy = tmp_path / "scenario.toml"
    copy.write_bytes(PAPER.read_bytes())
    sc = system.load_scenario(copy, check_bounds=False)
    assert parsed == [] and sc.source == str(copy) and sc.references is kept.references
    assert system.kept_text(kept) == PAPER.read_text() and system.kept_text(sc) is None
    assert sc.horizon == kept.horizon and np.array_equal(sc.A, kept.A)
    # another text, or more checks than the kept one had, is parsed
    copy.write_text(PAPER.read_text() + "\n# changed\n")
    assert system.load_scenario(copy, check_bounds=False).references is not kept.references and len(parsed) == 1
    monkeypatch.setattr(system, "_kept", None)
    system.load_scenario(PAPER, check_bounds=False, keep=True)
    system.load_scenario(PAPER)
    assert len(parsed) == 3


def _write(tmp_path, text):
    path = tmp_path / "x.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("command", ["check", "bounds", "simulate"])
def test_cli_prints_one_line_and_exits_2(tmp_path, capsys, command):
    path = _write(tmp_path, PAPER.read_text().replace("radius = 150.0", "radius = -5.0"))
    assert main([command, path]) == 2
    err = capsys.readouterr().err
    assert err == f"tasknet: error: {path}: tasks.balls[2].radius: must be > 0, got -5.0\n"


def test_cli_bad_toml_and_missing_file(tmp_path, capsys):
    assert main(["check", _write(tmp_path, "name = [")]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["check", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_cli_usage_error_is_one_line(capsys):
    assert main(["simulate"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "required" in err[0]


@pytest.mark.cluster
def test_cli_as_a_process_never_shows_a_traceback(tmp_path):
    path = _write(tmp_path, PAPER.read_text().replace("alpha = 0.29", "alpha = 0.5"))
    proc = subprocess.run([sys.executable, "-m", "tasknet.deploy", "check", path], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "graph.alpha: must be in (0, 2/lambda_max(L))" in proc.stderr
