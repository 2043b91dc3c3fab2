"""`tasknet simulate` and `tasknet report`: the records and figures a user gets."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import PAPER, SMALL
from tasknet.deploy.cli.commands import main
from tasknet.model.system import load_scenario

SUMMARY_KEYS = {"scenario", "engine", "runs", "seed", "ticks", "wall_s", "graph", "assumptions", "bounds",
                "switches", "switch_ticks", "errors"}
TRACE_COLUMNS = {"t", "eta", "s", "est_err_mean", "est_err_p5", "est_err_p95", "track_err_mean", "track_err_p5",
                 "track_err_p95", "f", "chi", "phi", "x", "xhat_s", "r", "u"}
FIGURES = {"fig1_state_plane.png", "fig3_sensor_graph.png", "fig4a_tracking_error.png",
           "fig4b_estimation_error.png", "fig5b_switching.png", "certificate.png"}


def test_simulate_writes_summary_trace_and_figures(tmp_path, capsys):
    """(the small scenario: the paper's switches by timeout are tests/test_simulate.py's)"""
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--runs", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3 by event, 0 by timeout" in printed and "0 by event, 3 by timeout" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["engine"] == "inprocess" and summary["runs"] == 3 and summary["ticks"] == 139
    assert set(summary["graph"]) >= {"nodes", "edges", "lambda2", "lambda_max", "alpha", "connected"}
    assert set(summary["assumptions"]) >= {"A_plus_BK_schur", "A_minus_GC_schur", "graph_connected",
                                           "alpha_in_range", "L_ge_L0"}
    assert summary["assumptions"]["L_ge_L0"] is False
    assert set(summary["bounds"]) >= {"kind", "lambda_max_P", "lambda_min_P", "lambda_max_Pstar",
                                      "lambda_min_Pstar", "lambda_c", "kappa", "rho", "tau", "gamma0", "gamma",
                                      "d0", "varpi", "L0", "chi_inf"}
    assert [s["t"] for s in summary["switches"]] == [58, 138]
    assert [s["cause"] for s in summary["switches"]] == ["event", "timeout"]
    assert summary["switch_ticks"][0] == {"to_eta": 1, "min": 58, "median": 58.0, "max": 58, "runs": 3,
                                          "event": 3, "timeout": 0}
    trace = pq.read_table(out / "trace.parquet")
    assert TRACE_COLUMNS <= set(trace.column_names)
    assert trace.num_rows == 139
    assert np.array(trace.column("x").to_pylist()).shape == (139, 3)
    assert trace.column("s").to_pylist()[0] == int(load_scenario(SMALL).schedule[0]) + 1
    assert {p.name for p in (out / "figures").iterdir()} == FIGURES


def test_run_option_starts_at_that_monte_carlo_run(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["simulate", str(SMALL), "--runs", "3", "--out", str(a), "--no-figures"]) == 0
    assert main(["simulate", str(SMALL), "--runs", "1", "--run", "2", "--out", str(b), "--no-figures"]) == 0
    sb = json.loads((b / "summary.json").read_text())
    assert sb["first_run"] == 2 and sb["runs"] == 1
    assert not (b / "figures").exists()


def test_report_redraws_figures_from_records(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--out", str(out), "--no-figures"]) == 0
    assert main(["report", str(out)]) == 0
    assert {p.name for p in (out / "figures").iterdir()} == FIGURES
    assert main(["report", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_simulate_with_the_tight_bound(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(SMALL), "--bound", "tight", "--runs", "2", "--out", str(out), "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bounds"]["kind"] == "tight" and summary["bound"] == "tight"
    assert [(s["t"], s["cause"]) for s in summary["switches"]] == [(57, "event"), (137, "timeout")]


def test_bounds_prints_both_bounds_side_by_side(capsys):
    assert main(["bounds", str(PAPER)]) == 0
    out = capsys.readouterr().out
    assert "chi theorem   chi tight" in out
    row = next(line.split() for line in out.splitlines() if line.strip().startswith("2099 "))
    assert float(row[1]) == pytest.approx(143.7, rel=1e-3) and float(row[2]) < 0.2


def test_bounds_json(capsys):
    assert main(["bounds", str(PAPER), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["theorem"]["L0_ceil"] > 100
    assert [st["event_possible"] for st in data["stages"]] == [False, False, False]


def test_check_prints_assumptions(capsys):
    assert main(["check", str(SMALL)]) == 0
    out = capsys.readouterr().out
    assert "(ii)  A+BK Schur       holds" in out and "error map at L = 2   stable" in out


@pytest.mark.wallclock
@pytest.mark.parametrize("after_s", [0.4, 0.7, 0.85, 1.0])
def test_ctrl_c_while_the_command_still_imports_is_one_line_and_exit_130(tmp_path, after_s):
    # (a SIGINT before deploy/cli/commands.main's own handler printed Python's KeyboardInterrupt traceback, exit 1 or -2;
    # inside numpy's import, an ImportError's; once Zenoh was loaded, the interpreter's finalization aborted, -6.
    # The interpreter's own first ~0.1 s, before tasknet's entry point runs, stays Python's.  Later the launcher
    # is running and stops what it started: its own one line, exit 130 too)
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    tasknet = Path(sys.executable).with_name("tasknet")
    proc = subprocess.Popen([str(tasknet), "up", str(SMALL), "--out", str(tmp_path / "run"), "--no-rerun"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err and (last == "tasknet: interrupted" or last.startswith(
        "tasknet: error: interrupted by SIGINT: stopped every process, records kept")), err
