"""Start real clusters (the API's Cluster, or `tasknet up` as a subprocess where a test reads its exact output)
and read what they leave behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from tasknet.bus.records import count_rows
from tasknet.deploy.api import Cluster

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "scenarios" / "small.toml"
PAPER = ROOT / "scenarios" / "paper.toml"


# TASKNET_TEST_INSECURE=1 runs every cluster test with `--insecure` (the suite must pass both ways);
# (the security tests pass --audit, which keeps them secure)
INSECURE = os.environ.get("TASKNET_TEST_INSECURE") == "1"


def up_command(scenario: Path | str, out: Path, *extra: str, figures: bool = False) -> list[str]:
    """`tasknet up` as the suite runs it: no figures unless the test looks at them (matplotlib took ~3 s of every
    run's end), no TLS when TASKNET_TEST_INSECURE=1."""
    extra = tuple(extra) + (("--insecure",) if INSECURE and "--insecure" not in extra and "--audit" not in extra
                            else ()) + (() if figures else ("--no-figures",))
    return [sys.executable, "-m", "tasknet.deploy", "up", str(scenario), "--out", str(out), *extra]


def cluster(scenario: Path | str, out: Path, *extra: str, **options) -> Cluster:
    """A Cluster (deploy/api.py) as the suite runs it: no figures unless asked for, without TLS when
    TASKNET_TEST_INSECURE=1."""
    options.setdefault("figures", False)
    return Cluster(scenario, out=out, insecure=INSECURE and "--audit" not in extra, extra=tuple(extra), **options)


def run_up(scenario: Path | str, out: Path, *extra: str, timeout: float = 300,
           figures: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run(up_command(scenario, out, *extra, figures=figures), capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def start_up(scenario: Path | str, out: Path, *extra: str, figures: bool = False) -> subprocess.Popen:
    return subprocess.Popen(up_command(scenario, out, *extra, figures=figures), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def wait_for_run_file(out: Path, timeout: float = 60) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        f = out / "run.json"
        if f.exists():
            return json.loads(f.read_text())
        time.sleep(0.05)
    raise TimeoutError("no run.json")


def center_ticks(out: Path) -> int:
    """How many ticks the center has recorded so far (complete part files only)."""
    return count_rows(out / "records" / "center")


def wait_for_tick(out: Path, tick: int, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (out / "records" / "center").exists() and center_ticks(out) >= tick:
            return
        time.sleep(0.1)
    raise TimeoutError(f"the run did not reach tick {tick}")


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def trace_arrays(out: Path) -> dict[str, np.ndarray]:
    tr = pq.read_table(out / "trace.parquet")
    return {name: np.array(tr.column(name).to_pylist(), dtype=float) for name in ("x", "u", "xhat", "xhat_s")}


def recording_rows(rrd: Path) -> dict[str, int]:
    """Rows per entity path in a Rerun recording."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def assert_every_sensor_row_recorded(out: Path, n_sensors: int) -> dict[str, int]:
    """Each sensor's estimates in the recording, row for row as in its records (row 0 is xhat(0))."""
    from tasknet.bus.records import read_records

    rows = recording_rows(out / "recording.rrd")
    for i in range(1, n_sensors + 1):
        assert rows.get(f"/world/sensors/{i}") == read_records(out / "records" / f"sensor-{i}").num_rows - 1, i
    return rows


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 60) -> tuple[int, str, str]:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def run_beside(proc: subprocess.Popen, work, sessions: tuple = (), meanwhile=None) -> tuple[int, str, int]:
    """work(stop, sent) in a thread while the cluster `proc` runs to its end (and `meanwhile()`, if given, here
    as it begins); then close `sessions`.

    Returns the cluster's exit code, its stderr and how many messages `work` counted in sent[0]."""
    stop, sent = threading.Event(), [0]
    thread = threading.Thread(target=work, args=(stop, sent))
    try:
        thread.start()
        if meanwhile is not None:
            meanwhile()
        # (communicate, not wait: a launcher whose output fills a pipe nobody reads blocks for good -- a
        # slow hour's 3-minute run under garbage printed more than 64 KB)
        _out, err = proc.communicate(timeout=300)
    finally:
        stop.set()
        if thread.ident is not None:
            thread.join()
        for session in sessions:
            if session is not None:
                session.close()
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, sent[0]


def assert_matches_engine(out: Path, sc, run: int, atol: float = 1e-9, bound: str = "theorem", faults=None):
    """The cluster run equals the in-process run of the same Monte Carlo index, tick by tick (with the same link
    faults: model/engine_faults.LinkFaults)."""
    from tasknet.model.simulate import simulate

    ref = simulate(sc, runs=1, first_run=run, bound=bound, faults=faults)
    s = summary(out)
    assert s["ticks"] == ref.ticks
    assert [(w["t"], w["cause"]) for w in s["switches"]] == [(w.t, w.cause) for w in ref.switches[0]]
    got = trace_arrays(out)
    np.testing.assert_allclose(got["x"], ref.x[:, 0], rtol=0, atol=atol)
    np.testing.assert_allclose(got["u"], ref.u[:, 0], rtol=0, atol=atol)
    np.testing.assert_allclose(got["xhat"], ref.xhat_first, rtol=0, atol=atol)
    np.testing.assert_allclose(got["xhat_s"], ref.xhat_s[:, 0], rtol=0, atol=atol)
    return ref


def short_paper(tmp_path, stage_lengths: tuple[int, int, int] = (500, 100, 100)) -> Path:
    """The paper scenario with shorter stages: the same graph, sensors and schedule in a third of the ticks."""
    path = tmp_path / "short-paper.toml"
    lengths = ", ".join(map(str, stage_lengths))
    text = PAPER.read_text().replace("stage_lengths = [900, 200, 1000]", f"stage_lengths = [{lengths}]")
    assert text != PAPER.read_text()
    path.write_text(text)
    return path


def long_small(tmp_path, ticks: int = 1500):
    """The small scenario with stages long enough to act on it by hand (ball 1 too small to switch early)."""
    path = tmp_path / "long.toml"
    path.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", f"stage_lengths = [{ticks}, 80]")
                    .replace("radius = 0.5 }", "radius = 0.001 }"))
    return path
