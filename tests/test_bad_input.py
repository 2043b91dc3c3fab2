"""Bad input never crashes, hangs or escapes (issue 14): one line naming the field, exit 2, fast."""

from __future__ import annotations

import json
import time

import pytest

from conftest import SMALL
from tasknet.deploy.cli.commands import main
from tasknet.deploy.cli.remote import find_run, launcher_alive

BIG = "9" * 400


def _mutate(tmp_path, old: str, new: str) -> str:
    text = SMALL.read_text()
    assert old in text, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return str(path)


CASES = {   # name: (old, new, what the one line must say)
    "integer past a float, in a matrix": ("A = [[1.0, 0.1, 0.0]", f"A = [[{BIG}, 0.1, 0.0]", "plant.A: must hold"),
    "integer past a float, in q_w": ("q_w = 1e-5", f"q_w = {BIG}", "noise.q_w: must be at most"),
    "5000 digits": ("q_w = 1e-5", "q_w = " + "9" * 5000, "not valid TOML: Exceeds the limit"),
    "overflow in the bounds": ("q_w = 1e-5", "q_w = 1e300", "noise.q_w: must be at most 1e+12"),
    "huge radius": ("radius = 0.05 },\n  { center = [1.0", "radius = 1e200 },\n  { center = [1.0",
                    "tasks.balls[0].radius"),
    "huge sensor id": ("id = 5\n", f"id = {BIG[:30]}\n", "sensors[2].id: must be at most 10000"),
    "L in the millions": ("\nL = 2", "\nL = 1000000", "estimator.L: must be at most 1000 (each round"),
    "T_u in the billions": ("\nT_u = 5", "\nT_u = 1000000000", "control.T_u: must be at most 100000"),
    "runs in the billions": ("runs = 20", "runs = 1000000000", "run.runs: must be at most 100000"),
    "number as a string": ("A = [[1.0, 0.1, 0.0]", 'A = [["1.0", 0.1, 0.0]', "must hold numbers only, got '1.0'"),
    "nested thousands deep": ("q_w = 1e-5", "q_w = " + "[" * 3000 + "]" * 3000, "nested too deep"),
    "dwell past its stage": ("dwell = [3, 2]", "dwell = [100, 3]", "tasks.dwell[0]: must be at most the stage"),
    "restart of the plant": ("[run]", '[[faults]]\ntick = 10\naction = "restart"\nnode = "plant"\n\n[run]',
                             "restart is for sensors only"),
    "non-ASCII digits": ("[run]", '[[faults]]\ntick = 10\naction = "kill"\nnode = "sensor/\uff13"\n\n[run]',
                         "faults[0].node: unknown node"),
    "name with a newline": ('name = "small"', 'name = "a\\nb"', "name: must be a non-empty line"),
}


def _one_line_error(capsys, argv: list[str], expect: str, code: int = 2) -> None:
    started = time.process_time()   # (CPU: the refusal's own work, whatever else loads the machine)
    assert main(argv) == code
    err = capsys.readouterr().err
    assert time.process_time() - started < 10
    assert err.count("\n") == 1 and err.startswith("tasknet: error: "), err
    assert expect in err, err


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_is_one_line_naming_the_field(tmp_path, capsys, case):
    old, new, expect = CASES[case]
    _one_line_error(capsys, ["check", _mutate(tmp_path, old, new)], expect)


def test_cost_before_work(tmp_path, capsys):
    long = _mutate(tmp_path, "stage_lengths = [60, 80]", "stage_lengths = [50000, 40000]")
    _one_line_error(capsys, ["simulate", long, "--runs", "2000"], "would need ~8.1 GiB; at most 4 GiB")
    path = tmp_path / "many.toml"
    path.write_text(open(long).read().replace("runs = 20", "runs = 2000"))
    _one_line_error(capsys, ["check", str(path)], "run.runs: 2000 runs x 90005 ticks x 6 sensors would need")
    _one_line_error(capsys, ["check", _mutate(tmp_path, "stage_lengths = [60, 80]", "stage_lengths = [60000, 50000]")],
                    "tasks.stage_lengths: T_u + the stage lengths = 110005 ticks; at most 100000")


def test_not_utf8_is_one_line(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes(SMALL.read_text().replace('name = "small"', 'name = "sm\xe9"').encode("latin-1"))
    _one_line_error(capsys, ["check", str(path)], "not UTF-8 text")


def test_bad_arguments_are_one_line(tmp_path, capsys):
    _one_line_error(capsys, ["simulate", str(SMALL), "--seed", "-5", "--out", str(tmp_path / "o")], "--seed:")
    (tmp_path / "file").write_text("x")
    _one_line_error(capsys, ["simulate", str(SMALL), "--out", str(tmp_path / "file")], "exists and is not a folder")
    _one_line_error(capsys, ["simulate", str(SMALL), "--out", "/proc/nope/x"], "--out: /proc/nope/x is a system folder")
    _one_line_error(capsys, ["simulate", str(SMALL), "--out", str(tmp_path / "file" / "x")], "--out: cannot write to")
    _one_line_error(capsys, ["bounds", str(SMALL), "--figure", str(tmp_path / "x.xyz")], "--figure: x.xyz")
    _one_line_error(capsys, ["simulate", str(SMALL), "--runs", "1000000000"], "--runs: must be in 1..")


def test_a_name_is_a_label_never_a_path(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _mutate(tmp_path, 'name = "small"', 'name = "../../escaped"')
    assert main(["simulate", path, "--runs", "1", "--no-figures"]) == 0
    made = [p.name for p in (tmp_path / "runs").iterdir()]
    assert len(made) == 1 and made[0].endswith("-escaped"), made
    assert not (tmp_path.parent / "escaped").exists()


def test_corrupt_or_foreign_run_files_are_skipped(tmp_path, capsys):
    for name, text in {"corrupt": "{not json", "foreign": "[1, 2]",
                       "stale": json.dumps({"run_id": "r", "pids": {}, "launcher_pid": 1})}.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "run.json").write_text(text)
    with pytest.raises(Exception, match="no running cluster"):
        find_run(None, tmp_path)
    err = capsys.readouterr().err
    assert "skipping" in err and "corrupt" in err and "foreign" in err
    assert not launcher_alive({"launcher_pid": 1})   # pid 1 runs, but it is no launcher of ours


# ---------------------------------------------------------------- the small edge cases work end to end

ONE_D = """name = "one-d"
[plant]
A = [[1.01]]
B = [[1.0]]
[noise]
q_w = 1e-4
q_v = 1e-4
[[sensors]]
ids = [1, 3]
C = [[1.0]]
G = [[0.5]]
[graph]
edges = [[1, 2], [2, 3]]
[estimator]
L = 2
[control]
K = [[-0.5]]
[tasks]
balls = [{ center = [0.0], radius = 0.1 }, { center = [2.0], radius = 0.5 }]
stage_lengths = [50]
schedule = [2]
"""


def _few_sensors(count: int) -> str:
    """The small scenario with `count` sensors that each measure the whole state (N = 1: no edges)."""
    import re

    text = re.sub(r"\[\[sensors\]\].*?\[graph\]", f"[[sensors]]\nids = [1, {count}]\n"
                  + "C = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"
                  + "G = [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.5]]\n\n[graph]", SMALL.read_text(), flags=re.S)
    text = re.sub(r"edges = .*?\n", "edges = []\n" if count == 1 else "edges = [[1, 2]]\n", text)
    text = re.sub(r"positions = .*?\n", "", text)
    return text.replace("schedule = [2, 5]", f"schedule = [1, {count}]")


@pytest.mark.parametrize("case", ["N = 1", "N = 2", "n = 1", "q_x = 0"])
def test_edge_cases_check_bound_and_simulate(tmp_path, capsys, case):
    text = {"N = 1": _few_sensors(1), "N = 2": _few_sensors(2), "n = 1": ONE_D,
            "q_x = 0": SMALL.read_text().replace('state = "polar"', 'state = "polar"\nq_x = 0.0')}[case]
    path = tmp_path / "edge.toml"
    path.write_text(text)
    assert main(["check", str(path)]) == 0
    assert main(["bounds", str(path)]) == 0
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--runs", "2", "--out", str(out)]) == 0
    assert (out / "figures" / "fig1_state_plane.png").stat().st_size > 10_000
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("broken", ["trace.parquet", "summary.json"])
def test_report_of_corrupt_records_is_one_line(tmp_path, capsys, broken):
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--runs", "1", "--no-figures", "--out", str(out)]) == 0
    (out / broken).write_bytes(b"\x00\xffnot a record")
    capsys.readouterr()
    _one_line_error(capsys, ["report", str(out)], f"{out / broken}: not ")


@pytest.mark.cluster
def test_n1000_check_and_bounds_run_and_the_tight_bound_refuses_with_its_reason(tmp_path, capsys):
    """N = 1000 (issue 14): check and bounds run (their time is a bench figure, bench/run.py --only validate);
    the tight bound's noise maps would take ~47 GiB, so it is left out of bounds and refused as a bound."""
    import subprocess
    import sys

    from conftest import ROOT

    made = subprocess.run([sys.executable, str(ROOT / "scenarios" / "tools" / "make_sized.py"), "1000"],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    big = tmp_path / "n1000.toml"
    big.write_text(made.stdout)
    assert main(["check", str(big)]) == 0
    assert main(["bounds", str(big)]) == 0
    out = capsys.readouterr().out
    assert "tight: not computed: the tight bound would hold ~47 GiB of noise maps (2002 states x" in out
    assert "chi theorem" in out and "nan" in out
    _one_line_error(capsys, ["simulate", str(big), "--bound", "tight", "--runs", "1"],
                    "--bound tight: the tight bound would hold ~47 GiB")
    tight = tmp_path / "tight.toml"
    tight.write_text(made.stdout.replace('kind = "theorem"', 'kind = "tight"', 1))
    _one_line_error(capsys, ["check", str(tight)], 'bounds.kind: the tight bound would hold ~47 GiB')


def _folder(path):
    path.mkdir()
    return path


def _ring(tmp_path, n_sensors: int):
    """The small scenario's system on a ring of n_sensors sensors, all alike (a big graph, a small file)."""
    text = SMALL.read_text()
    head, rest = text.split("[[sensors]]", 1)
    sensors = f'[[sensors]]\nids = [1, {n_sensors}]\nC = [[1.0, 0.0, 0.0]]\nG = [[1.2], [0.6], [0.2]]\n\n'
    edges = ", ".join(f"[{i}, {i % n_sensors + 1}]" for i in range(1, n_sensors + 1))
    path = tmp_path / f"ring{n_sensors}.toml"
    path.write_text(head + sensors + f"[graph]\nedges = [{edges}]\n\n" + rest[rest.index("[estimator]"):])
    return path


def test_inputs_that_would_cost_minutes_or_never_end_are_refused_at_once(tmp_path, capsys):
    """issue 33: a 5000-sensor ring (its check ran past a minute), a device that reads forever, a folder, a figure
    where nothing can be written: one line, exit 2, before any work."""
    for argv, expect in (
            (["check", str(_ring(tmp_path, 5000))], "sensors: 5000 sensors of 3 states: checking this scenario would "
                                                    "take ~"),
            (["check", "/dev/zero"], "/dev/zero: not a regular file"),
            (["simulate", "/dev/urandom"], "/dev/urandom: not a regular file"),
            (["check", str(tmp_path)], "not a regular file"),
            (["bounds", str(SMALL), "--figure", "/proc/x.png"], "--figure: cannot write /proc/x.png"),
            (["bounds", str(SMALL), "--figure", str(_folder(tmp_path / "a.png"))], "is a folder")):
        started = time.process_time()
        _one_line_error(capsys, argv, expect)
        assert time.process_time() - started < 3, argv
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (9 * 2**20) + b"\n")
    _one_line_error(capsys, ["check", str(big)], "larger than any scenario")
