"""The certificate on real clusters: the audit sees a false one, the sound bound holds under a cut of s(t).

The issue's case: the paper scenario, sensor 30 (s(t) in the last stage, C = (0, 1): it cannot see x1 alone)
loses its four links (17, 23, 24, 29) at tick 1100.  With the nominal bound Algorithm 1 switches by event with
x outside ball 3 (t = 2025 measured: x 134.9 from its centre, radius 120); with the sound bound it must not,
and the center must see the cut and read another sensor.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cluster_helpers import PAPER, ROOT, SMALL, run_up, short_paper, summary
from tasknet.deploy.results.finish import EXIT_UNSAFE

pytestmark = pytest.mark.cluster

CUT_30 = "\n".join(f'[[faults]]\ntick = 1100\naction = "cut"\nnode = "sensor/30"\npeer = "sensor/{j}"\n'
                   for j in (17, 23, 24, 29))


@pytest.fixture(scope="module")
def cut_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cut") / "cut30.toml"
    path.write_text(CUT_30)
    return path


def test_the_nominal_bound_under_a_cut_of_s_is_false_and_the_run_unsafe(tmp_path, cut_file, capsys):
    """In the engine, which the lock-step cluster equals under cuts (tests/test_engine_faults.py): the cluster's
    own run of this case is `python bench/run.py --only certificate` (2100 ticks of the paper, ~90 s here), and
    the cluster's unsafe exit is test_an_edited_trace_is_audited_unsafe's."""
    from tasknet.deploy.cli.commands import main

    out = tmp_path / "nominal"
    code = main(["simulate", str(PAPER), "--runs", "1", "--bound", "nominal", "--faults", str(cut_file),
                 "--no-figures", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == EXIT_UNSAFE, printed
    s = summary(out)
    cert = s["certificate"]
    assert s["outcome"] == "unsafe"
    assert cert["bound"] == "nominal" and cert["chi_violations"] >= 100 and cert["worst_ratio"] > 10
    assert cert["unsafe_switches"] == 1
    bad = [w for w in cert["switches"] if w["cause"] == "event" and not w["inside"]]
    assert len(bad) == 1 and bad[0]["to_eta"] == 3 and bad[0]["margin"] < 0
    # the bound sound for the network the run had is not fooled: it holds on every tick
    real = cert["realised"]
    assert real["method"] == "exact" and real["chi_violations"] == 0 and real["phi_violations"] == 0
    assert real["worst_ratio"] <= 1
    assert "certificate: nominal bound VIOLATED" in printed and "UNSAFE" in printed


def test_the_sound_bound_under_a_cut_of_s_holds_and_the_center_fails_over(tmp_path, cut_file):
    # (the last stage shortened to 400 ticks: the failover comes at once, and the switch by event at ~1425)
    out = tmp_path / "tight"
    proc = run_up(short_paper(tmp_path, (900, 200, 400)), out, "--no-rerun", "--bound", "tight", "--faults",
                  str(cut_file), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(out)
    cert = s["certificate"]
    assert s["outcome"] == "complete" and cert["bound"] == "tight"
    assert cert["chi_violations"] == 0 and cert["phi_violations"] == 0 and cert["unsafe_switches"] == 0
    assert all(w["inside"] for w in cert["switches"] if w["cause"] == "event")
    failovers = [e for e in s["events"] if e["node"] == "center" and "reading sensor" in e["text"]
                 and "sensor 30" in e["text"]]
    timeouts = [w for w in s["switches"] if w["to_eta"] == 3 and w["cause"] == "timeout"]
    assert failovers or timeouts
    assert s["errors"]["estimation_final"] < 0.05
    # the sensors told the center of the cut: the four ends and sensor 30 reported
    reports = {name: (c or {}).get("reports", 0) for name, c in s["messages"].items()}
    assert all(reports[f"sensor-{j}"] >= 1 for j in (17, 23, 24, 29, 30))
    # what the center bounded by online is sound and close to the exact bound of the realised network
    tr = pq.read_table(out / "trace.parquet")
    chi = np.array(tr.column("chi").to_pylist(), dtype=float)
    exact = np.array(tr.column("chi_sound").to_pylist(), dtype=float)
    online = np.isfinite(chi)
    assert np.all(chi[online] >= exact[online] * (1 - 1e-9))
    assert np.max(chi[online] / exact[online]) <= 1.2


def test_an_edited_trace_is_audited_unsafe(tmp_path):
    """The audit can fail: move x(t) outside the target ball at an event switch, and `tasknet report` says so."""
    out = tmp_path / "run"
    base = [sys.executable, "-m", "tasknet.deploy"]
    made = subprocess.run(base + ["simulate", str(SMALL), "--runs", "1", "--out", str(out), "--no-figures"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert made.returncode == 0, made.stderr
    s = json.loads((out / "summary.json").read_text())
    event = next(w for w in s["certificate"]["switches"] if w["cause"] == "event")
    assert event["inside"] and s["certificate"]["unsafe_switches"] == 0
    clean = subprocess.run(base + ["report", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert clean.returncode == 0 and "UNSAFE" not in clean.stdout
    table = pq.read_table(out / "trace.parquet")
    x = table.column("x").to_pylist()
    from tasknet.model.system import load_scenario

    sc = load_scenario(SMALL)
    centre, radius = sc.ball_centers[event["to_eta"]], sc.ball_radii[event["to_eta"]]
    x[event["t"]] = list(centre + np.eye(sc.n)[0] * 2 * radius)
    table = table.set_column(table.column_names.index("x"), "x", pa.array(x, type=pa.list_(pa.float64())))
    pq.write_table(table, out / "trace.parquet")
    edited = subprocess.run(base + ["report", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert edited.returncode == EXIT_UNSAFE, edited.stdout + edited.stderr
    assert "UNSAFE" in edited.stdout and "outcome: unsafe" in edited.stdout
    after = json.loads((out / "summary.json").read_text())
    assert after["outcome"] == "unsafe" and after["certificate"]["unsafe_switches"] == 1


KILL_AND_RESTART = """
[[faults]]
tick = 200
action = "cut"
node = "sensor/3"
peer = "sensor/4"
[[faults]]
tick = 300
action = "kill"
node = "sensor/3"
[[faults]]
tick = 500
action = "restart"
node = "sensor/3"
[[faults]]
tick = 700
action = "heal"
node = "sensor/3"
peer = "sensor/4"
"""


def test_the_center_knows_the_network_the_records_show_through_a_kill_and_a_restart(tmp_path):
    """A cut, the cut sensor killed (losing its unflushed rows) and restarted (a new incarnation numbering its reports
    anew), the cut healed: the center's online bound is never below the exact bound of the records' network."""
    from cluster_helpers import long_small

    faults = tmp_path / "faults.toml"
    faults.write_text(KILL_AND_RESTART)
    out = tmp_path / "run"
    proc = run_up(long_small(tmp_path, 1200), out, "--no-rerun", "--bound", "tight", "--faults", str(faults))
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(out)
    cert = s["certificate"]
    assert s["restarted"] == ["sensor/3"] and cert["faulted"]
    assert cert["chi_violations"] == cert["phi_violations"] == cert["unsafe_switches"] == 0
    assert cert["realised"]["chi_violations"] == 0 and cert["realised"]["method"] == "exact"
    tr = pq.read_table(out / "trace.parquet")
    chi = np.array(tr.column("chi").to_pylist(), dtype=float)
    exact = np.array(tr.column("chi_sound").to_pylist(), dtype=float)
    online = np.isfinite(chi)
    assert online.sum() >= len(chi) - 5
    assert np.min(chi[online] / exact[online]) >= 1 - 1e-9
    assert np.max(chi[online] / exact[online]) <= 1.2
    reports = s["messages"]["sensor-3"]["reports"]
    assert reports >= 1   # (the new incarnation's own: its seed, and the heal)


def test_rows_a_kill_took_are_mirrored_from_the_neighbours_rows(tmp_path):
    """A SIGKILL takes the rows a sensor had not written out; the audit then rebuilds those steps from its
    neighbours' rows (a cut leaves both ends out alike), not from its last recorded step: sensor 1's rows of
    steps 15..35 removed from a run whose link 1-2 was cut from 20 on rebuild the same realised network, and the
    same sound bound, as the records whole (before: nominal, summing sensor 2 through the cut)."""
    import msgpack

    from tasknet.bus.records import read_rows
    from tasknet.deploy.results.certify import realised_from_records, result_from_trace
    from tasknet.model.system import load_scenario

    faults = tmp_path / "cut.toml"
    faults.write_text('[[faults]]\ntick = 20\naction = "cut"\nnode = "sensor/1"\npeer = "sensor/2"\n')
    out = tmp_path / "run"
    done = run_up(SMALL, out, "--no-rerun", "--faults", str(faults))
    assert done.returncode == 0, done.stderr
    sc = load_scenario(out / "scenario.toml")
    res = result_from_trace(sc, pq.read_table(out / "trace.parquet"), summary(out))
    whole, assumed = realised_from_records(sc, out / "records", res)
    assert assumed == 0 and whole.steps[(30, 0)].summed and 1 not in whole.steps[(30, 0)].summed[0]
    own = out / "records" / "sensor-1"
    rows = [r for r in read_rows(own) if not 16 <= int(r["t"]) <= 36]   # (row t describes step t - 1)
    for part in own.glob("part-*.msgpack"):
        part.unlink()
    (own / "part-00000.msgpack").write_bytes(msgpack.packb(rows, use_bin_type=True))
    mirrored, assumed = realised_from_records(sc, out / "records", res)
    assert assumed == 21
    assert {k: s for k, s in mirrored.steps.items() if k[1] == 0} == {k: s for k, s in whole.steps.items() if k[1] == 0}
