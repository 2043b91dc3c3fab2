"""`make figures`: every picture in the README, remade from fresh runs by one command (issue 13).

    docs/figures/fig1_state_plane.png ... fig5b_switching.png   the in-process Monte Carlo (tasknet simulate)
    docs/figures/bounds_paper.png                                eq. (6) against the tight bound (tasknet bounds)
    docs/figures/rerun_paper.png                                 the cluster's recording in Rerun's native viewer
    docs/figures/rerun_web.png                                   the same in the web viewer (headless Chromium)
    docs/figures/faults.png, compare_faults.png                  the scripted-fault run, and compare against the
                                                                 fault-free cluster run
    docs/figures/certificate_cut.png                             sensor 30's links cut: the nominal bound against
                                                                 the sound one (scenarios/faults/cut-s30.toml)
    docs/figures/sweep_loss.png                                  tasknet sweep of the paper over the loss on every
                                                                 link (one point also as a cluster)

Needs Debian's mesa-vulkan-drivers (the native viewer renders on the CPU) and chromium; the Makefile's
`figures` target installs them.  Runs go to runs/figures-*.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

from tasknet.deploy.launch.rerun_server import free_port, native_screenshot, rerun_binary, web_viewer_url
from tasknet.deploy.results import browser

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
RUNS = ROOT / "runs"
WINDOW = (1600, 900)
SIMULATED = ("fig1_state_plane.png", "fig3_sensor_graph.png", "fig4a_tracking_error.png",
             "fig4b_estimation_error.png", "fig5b_switching.png")


SWEEP_LOSSES = "loss=0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9"


def tasknet(*args: str) -> None:
    print("+ tasknet " + " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "tasknet.deploy", *args], cwd=ROOT, check=True)


def web_screenshot(rrd: Path, png: Path) -> None:
    grpc, web = free_port(), free_port()
    server = subprocess.Popen([str(rerun_binary()), str(rrd), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
                               "--web-viewer-port", str(web)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(2.0)
        browser.screenshot(web_viewer_url(web, grpc), png, WINDOW)
    finally:
        server.terminate()
        server.wait(timeout=10)


def main() -> int:
    for tool in ("chromium",):
        if shutil.which(tool) is None:
            print(f"make_figures: {tool} is missing (apt-get install chromium mesa-vulkan-drivers)", file=sys.stderr)
            return 2
    FIGURES.mkdir(parents=True, exist_ok=True)
    inprocess, cluster, faults = RUNS / "figures-inprocess", RUNS / "figures-cluster", RUNS / "figures-faults"
    tasknet("simulate", "paper", "--out", str(inprocess))
    for name in SIMULATED:
        shutil.copyfile(inprocess / "figures" / name, FIGURES / name)
    tasknet("bounds", "paper", "--figure", str(FIGURES / "bounds_paper.png"))
    tasknet("up", "paper", "--out", str(cluster))
    native_screenshot(cluster / "recording.rrd", FIGURES / "rerun_paper.png", WINDOW)
    web_screenshot(cluster / "recording.rrd", FIGURES / "rerun_web.png")
    tasknet("up", "paper", "--faults", str(ROOT / "scenarios" / "faults" / "paper-faults.toml"), "--out", str(faults),
            "--no-rerun")
    shutil.copyfile(faults / "figures" / "faults.png", FIGURES / "faults.png")
    tasknet("compare", str(cluster), str(faults), "--figure", str(FIGURES / "compare_faults.png"))
    certificate_figure()
    sweep = RUNS / "figures-sweep"
    tasknet("sweep", "paper", "--vary", SWEEP_LOSSES, "--runs", "20", "--bound", "nominal", "--sound", "1",
            "--cluster", "1", "--out", str(sweep))
    shutil.copyfile(sweep / "sweep.png", FIGURES / "sweep_loss.png")
    print(f"make_figures: every README picture remade in {FIGURES}")
    return 0


def certificate_figure() -> None:
    """The README's cut example: one run per bound, the same cut of s(t)'s links (the nominal run ends unsafe)."""
    import json

    import pyarrow.parquet as pq

    from tasknet.deploy.results.figures import certificate_comparison

    cut = ROOT / "scenarios" / "faults" / "cut-s30.toml"
    runs = []
    for bound, label in (("nominal", "--bound nominal: the bound of the whole graph"),
                         ("tight", "--bound tight: the bound sound for the network the run had")):
        out = RUNS / f"figures-cut-{bound}"
        print(f"+ tasknet up paper --bound {bound} --faults {cut} --no-rerun --out {out}", flush=True)
        subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", "paper", "--bound", bound, "--faults", str(cut),
                        "--no-rerun", "--out", str(out)], cwd=ROOT)   # (the nominal run ends unsafe: exit 5)
        summary = json.loads((out / "summary.json").read_text())
        runs.append((f"{label}: {summary['outcome']}", pq.read_table(out / "trace.parquet"), summary))
    certificate_comparison(runs, FIGURES / "certificate_cut.png")


if __name__ == "__main__":
    sys.exit(main())
