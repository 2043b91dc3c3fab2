"""The cluster with real processes, real Zenoh sessions and a real Rerun recording."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

from cluster_helpers import (
    assert_every_sensor_row_recorded,
    assert_matches_engine,
    pid_alive,
    run_up,
    short_paper,
    start_up,
    stop,
    summary,
    wait_for_run_file,
    wait_for_tick,
)
from conftest import ROOT, SMALL
from tasknet.bus.records import read_records
from tasknet.model.system import load_scenario

pytestmark = pytest.mark.cluster


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, small):
    out = tmp_path_factory.mktemp("small") / "run"
    proc = run_up(SMALL, out, "--run", "2", figures=True)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return out, proc


def test_cluster_reproduces_the_in_process_run(small_run, small):
    out, _ = small_run
    assert_matches_engine(out, small, run=2)
    s = summary(out)
    assert s["engine"] == "cluster" and s["complete"] is True and s["first_run"] == 2


def test_every_process_exits_zero_and_nothing_is_dropped(small_run, small):
    out, proc = small_run
    s = summary(out)
    assert set(s["exit_codes"]) == {"plant", "center"} | {f"sensor/{i}" for i in range(1, 7)}
    assert set(s["exit_codes"].values()) == {0}
    for name, c in s["messages"].items():
        assert c["dropped_invalid"] == 0 and c.get("late", 0) == 0, name
    for log in (out / "logs").glob("*.log"):
        text = log.read_text()
        assert "Traceback" not in text and "panicked" not in text, log.name


def test_routing_follows_the_graph(small_run, small):
    out, _ = small_run
    s = summary(out)
    ticks = s["ticks"]
    adj = small.adjacency
    for i in range(small.n_sensors):
        got = {int(j): n for j, n in s["messages"][f"sensor-{i + 1}"]["est_from"].items()}
        neighbours = {int(j) + 1 for j in np.flatnonzero(adj[i])}
        assert set(got) == neighbours, f"sensor {i + 1} heard from {sorted(got)}"
        for j, n in got.items():
            # L iterates a tick from every neighbour (and the final estimate when j may be s(t))
            assert small.L * (ticks - 1) <= n <= (small.L + 1) * ticks, (i + 1, j, n)


def test_trace_has_the_simulate_columns_plus_cluster_ones(small_run):
    import pyarrow.parquet as pq

    out, _ = small_run
    names = set(pq.read_table(out / "trace.parquet").column_names)
    assert {"t", "eta", "s", "est_err_mean", "track_err_mean", "f", "chi", "phi", "x", "xhat_s", "r", "u",
            "xhat", "consensus_received", "consensus_missing"} <= names
    s = summary(out)
    assert s["ticks_per_s"] > 0 and s["startup_s"] > 0
    assert (out / "figures" / "fig5b_switching.png").exists()


def test_recording_holds_the_entities_and_every_row(small_run, small):
    from rerun.chunk import RrdReader


    out, _ = small_run
    rrd = out / "recording.rrd"
    assert rrd.exists()
    stores = RrdReader(rrd).recordings()
    assert len(stores) == 1 and stores[0].recording_id == summary(out)["run_id"]
    rows = assert_every_sensor_row_recorded(out, small.n_sensors)   # relayed by the launcher (the default)
    for entity in ["/world/x", "/world/xhat_s", "/world/controlled_ball", "/world/r", "/plots/bound/f",
                   "/plots/bound/chi", "/plots/bound/phi", "/plots/error/estimation", "/plots/error/tracking",
                   "/events", "/world/balls", "/world/references", "/network", "/plots/error/faults"] + \
            [f"/world/sensors/{i}" for i in range(1, 7)]:
        assert entity in rows, f"{entity} missing from {sorted(rows)}"
    assert rows["/network"] >= 1 + small.n_stages   # edges (static) + nodes at every change of s(t)
    ticks = summary(out)["ticks"]
    assert rows["/world/x"] == ticks and rows["/world/xhat_s"] == ticks and rows["/plots/bound/f"] == ticks


def test_paper_scenario_cluster_equals_engine(tmp_path):
    # with the sound bound: fault-free it is the nominal tight bound, to rounding, and switches by event as it does
    # (the paper's graph, sensors and first two stages; the last stage 300 ticks, not 1000: its switch by event
    # comes at 1325 instead of 2025)
    path = short_paper(tmp_path, (900, 200, 300))
    out = tmp_path / "paper"
    proc = run_up(path, out, "--no-rerun", "--bound", "tight", timeout=600)
    assert proc.returncode == 0, proc.stderr
    ref = assert_matches_engine(out, load_scenario(path), run=0, bound="tight")
    s = summary(out)
    assert [(w["t"], w["cause"]) for w in s["switches"]] == [(836, "event"), (1031, "event"), (1325, "event")]
    import pyarrow.parquet as pq

    chi = np.array(pq.read_table(out / "trace.parquet").column("chi").to_pylist())
    np.testing.assert_allclose(chi, ref.chi[:, 0], rtol=1e-9)
    cert = s["certificate"]
    assert cert["chi_violations"] == cert["phi_violations"] == cert["unsafe_switches"] == 0
    assert cert["ticks_checked"] == s["ticks"] and not cert["faulted"] and "certificate: tight bound held" in proc.stdout


def test_n100_cluster_equals_engine(tmp_path):
    # N = 100 (issue 9): 102 processes start, run lock-step and end like the engine, every sensor recorded
    path = tmp_path / "n100.toml"
    text = (ROOT / "scenarios" / "paper-n100.toml").read_text()
    path.write_text(text.replace("stage_lengths = [900, 200, 1000]", "stage_lengths = [20, 20, 20]"))
    assert path.read_text() != text
    out = tmp_path / "n100"
    proc = run_up(path, out, "--no-rerun", timeout=300)
    assert proc.returncode == 0, proc.stderr
    sc = load_scenario(path)
    assert sc.n_sensors == 100
    assert_matches_engine(out, sc, run=0)
    s = summary(out)
    assert s["processes"] == 102 and s["outcome"] == "complete"
    # every sensor's row of each tick in its records: xhat(0) .. xhat(59)
    assert {read_records(out / "records" / f"sensor-{i}").num_rows for i in range(1, 101)} == {s["ticks"]}


def test_sigterm_stops_every_process_and_keeps_the_records(tmp_path, small):
    long = tmp_path / "long.toml"
    long.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [3000, 3000]")
                    .replace("radius = 0.5 }", "radius = 0.001 }"))
    out = tmp_path / "run"
    proc = start_up(long, out)
    info = wait_for_run_file(out)
    wait_for_tick(out, 150)
    code, stdout, stderr = stop(proc, signal.SIGTERM)
    assert code != 0
    assert "interrupted by SIGTERM" in stderr and "Traceback" not in stderr
    assert not [name for name, pid in info["pids"].items() if pid_alive(pid)]
    s = summary(out)
    assert s["complete"] is False and s["ticks"] >= 150
    assert set(s["exit_codes"].values()) == {0}, s["exit_codes"]   # every child ended cleanly on SIGTERM
    # nothing recorded is lost: every sensor row in the records is in the recording too (their last rows
    # relayed as they stopped)
    from tasknet.bus.records import read_records

    rows = assert_every_sensor_row_recorded(out, small.n_sensors)
    assert rows.get("/world/x") == read_records(out / "records" / "plant").num_rows
    for log in (out / "logs").glob("*.log"):
        text = log.read_text()
        assert "Traceback" not in text and "panicked" not in text, log.name


def test_cluster_with_the_tight_bound_switches_like_the_engine(tmp_path, small):
    import pyarrow.parquet as pq
    from rerun.chunk import RrdReader

    out = tmp_path / "tight"
    # (and every sensor streaming to Rerun itself, as before the relay)
    proc = run_up(SMALL, out, "--bound", "tight", "--run", "1", "--sensor-telemetry", "direct")
    assert proc.returncode == 0, proc.stderr
    assert_every_sensor_row_recorded(out, small.n_sensors)
    ref = assert_matches_engine(out, small, run=1, bound="tight")
    s = summary(out)
    assert s["bound"] == "tight" and s["bounds"]["kind"] == "tight"
    assert [w["cause"] for w in s["switches"]] == ["event", "timeout"]    # (the same ticks: checked above)
    chi = np.array(pq.read_table(out / "trace.parquet").column("chi").to_pylist())
    np.testing.assert_allclose(chi, ref.chi[:, 0], rtol=1e-12)
    cert = s["certificate"]
    assert cert["chi_violations"] == cert["phi_violations"] == cert["unsafe_switches"] == 0 and not cert["faulted"]
    # the controlled ball O(xhat_s, chi) in Rerun has the tight radius
    radius = {}
    for chunk in RrdReader(out / "recording.rrd").stream().filter(content="/world/controlled_ball",
                                                                  has_timeline="tick"):
        batch = chunk.to_record_batch()
        for t, half in zip(batch.column("tick").to_pylist(), batch.column("Ellipses2D:half_sizes").to_pylist()):
            radius[t] = half[0][0]
    assert len(radius) == s["ticks"]
    np.testing.assert_allclose([radius[t] for t in range(s["ticks"])], chi, rtol=1e-6)


def test_peer_topology_reproduces_the_engine_too(tmp_path, small):
    out = tmp_path / "peer"
    proc = run_up(SMALL, out, "--topology", "peer", "--no-rerun", "--run", "3")
    assert proc.returncode == 0, proc.stderr
    assert summary(out)["topology"] == "peer"
    assert_matches_engine(out, small, run=3)
    # (the suite's runs draw no figures unless a test looks at them: --no-figures, and report draws them later)
    assert not (out / "figures").exists() and "figures: not asked for (--no-figures)" in proc.stdout
    redrawn = subprocess.run([sys.executable, "-m", "tasknet.deploy", "report", str(out)], capture_output=True,
                             text=True, cwd=ROOT, timeout=120)
    assert redrawn.returncode == 0 and (out / "figures" / "fig5b_switching.png").stat().st_size > 10_000


def test_node_rejects_bad_arguments_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "tasknet.deploy", "node", "sensor", str(SMALL), "--id", "9"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "tasknet: error: node sensor: --id must be 1..6, got 9"
    proc = subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", str(SMALL), "--run-id", "a/b"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2 and "--run-id: must be one key chunk" in proc.stderr


def test_a_second_run_into_the_same_directory_starts_its_records_afresh(tmp_path, small):
    from tasknet.bus.records import read_records

    out = tmp_path / "again"
    for _ in range(2):
        proc = run_up(SMALL, out, "--no-rerun")
        assert proc.returncode == 0, proc.stderr
    s = summary(out)
    assert read_records(out / "records" / "center").num_rows == s["ticks"]
    assert s["ticks_per_s"] > 5
