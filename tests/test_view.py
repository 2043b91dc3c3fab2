"""What the user sees (issue 13): the recording's blueprint entities, log10 series, trails, the graph's
colours by each sensor's own error, and the web viewer drawing the recording in a real browser."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from cluster_helpers import ROOT, long_small, run_up, start_up, wait_for_run_file, wait_for_tick
from tasknet.bus.telemetry_scene import error_color
from tasknet.model.system import load_scenario


def _columns(rrd, entity: str, *columns: str) -> list[tuple]:
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(rrd).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        if all(c in batch.column_names for c in columns):
            rows += zip(*(batch.column(c).to_pylist() for c in columns))
    return sorted(rows, key=lambda r: r[0])


@pytest.mark.cluster
def test_the_recording_holds_log10_series_trails_and_colours_by_each_sensors_error(tmp_path):
    out = tmp_path / "run"
    # (stages long enough for several of the sensors' health reports, twice a second, which the colours come from:
    # the small scenario's 140 ticks can end after two, on a fast hour)
    path = long_small(tmp_path, 400)
    sc = load_scenario(path)   # (its ball 1 is smaller)
    proc = run_up(path, out)
    assert proc.returncode == 0, proc.stderr
    rrd = out / "recording.rrd"
    linear = dict((t, v[0]) for t, v in _columns(rrd, "/plots/error/estimation", "tick", "Scalars:scalars"))
    logged = dict((t, v[0]) for t, v in _columns(rrd, "/plots/log10/estimation", "tick", "Scalars:scalars"))
    assert len(logged) == len(linear) > 100
    np.testing.assert_allclose([logged[t] for t in linear], np.log10([linear[t] for t in linear]), atol=1e-9)
    radius = dict((t, v[0]) for t, v in _columns(rrd, "/plots/log10/target_radius", "tick", "Scalars:scalars"))
    assert set(np.round(10 ** np.array(list(radius.values())), 9)) <= set(np.round(sc.ball_radii, 9))
    for name in ("f", "g", "tracking"):
        assert _columns(rrd, f"/plots/log10/{name}", "tick", "Scalars:scalars"), name
    trail = _columns(rrd, "/world/trail/x", "tick", "LineStrips2D:strips")
    assert len(trail) > 30 and all(2 <= len(strips[0]) <= 100 for _, strips in trail)
    # the graph's colours: each sensor's own error ||xhat_i - x|| at a tick it reported, through error_color
    trace = pq.read_table(out / "trace.parquet")
    x = np.array(trace.column("x").to_pylist())
    errors = np.linalg.norm(np.array(trace.column("xhat").to_pylist()) - x[:, None, :], axis=-1)
    rows = _columns(rrd, "/network", "tick", "GraphNodes:colors")
    coloured = 0
    for t, colors in rows:
        for i, c in enumerate(colors):
            rgb = tuple(int(c).to_bytes(4, "big")[:3])
            candidates = {error_color(e) for e in errors[max(0, t - 150):t + 1, i]}
            if rgb in candidates:
                coloured += 1
    assert coloured >= sc.n_sensors, (coloured, len(rows))   # at least one full row coloured by the errors


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (make figures "
                                                              "installs it)")
def test_the_web_viewer_draws_the_recording_in_headless_chromium(tmp_path):
    from PIL import Image

    from tasknet.bus.telemetry_scene import BALL_COLOR
    from tasknet.deploy.results import browser

    out = tmp_path / "web"
    proc = start_up(long_small(tmp_path, 3000), out, "--web")
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if "live view at " in line:
                url = line.split("live view at ", 1)[1].strip()
        assert url and url.startswith("http://127.0.0.1:"), url
        wait_for_run_file(out)
        wait_for_tick(out, 100)
        pause = subprocess.run([sys.executable, "-m", "tasknet.deploy", "pause", "plant", "--run", str(out)],
                               capture_output=True, text=True, cwd=ROOT, timeout=30)
        assert pause.returncode == 0, pause.stderr   # the run (and its viewer) waits while the browser looks
        shot = tmp_path / "web.png"
        browser.screenshot(url, shot)
        subprocess.run([sys.executable, "-m", "tasknet.deploy", "resume", "plant", "--run", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=30)
    finally:
        proc.terminate()
        proc.communicate(timeout=120)
    pixels = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3).astype(int)
    near_ball = np.abs(pixels - np.array(BALL_COLOR)).max(axis=1) < 40
    assert near_ball.sum() > 300, near_ball.sum()   # the task balls are drawn: the recording is there, not an
    # empty viewer (whose page is one dark colour and text)
