"""The floor: the cluster's lock-step tick with nothing but its messages, beside `tasknet up` in the same run.

`../shared/tools/tick_skeleton.py` (every role its own process and Zenoh session, 40-byte
payloads, no decoding, no maths, no records) is run on the same scenario as the cluster, in the
same sitting, and every cluster figure is also given as a ratio to the best skeleton variant: the
VM's speed drifts by 25-50 % within an hour, the ratio much less.  Variants alternate with the
cluster runs (skeleton, cluster, skeleton, ...) so a drift shows as a spread, not as a bias.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.cluster import PAPER, ROOT, run_cluster, sized_scenario, variant
from tasknet import native
from tasknet.bus.session import ZENOH_RUNTIME

# beside the repository; TASKNET_SHARED names that folder when the bench runs from a worktree elsewhere
SKELETON = Path(os.environ.get("TASKNET_SHARED", ROOT.parent / "shared")) / "tools" / "tick_skeleton.py"
# the same tick started by a barrier instead of a 6 s settle: the shared one never finishes at N = 300
BARRIER_SKELETON = ROOT / "bench" / "skeleton.py"
# (topology, handler, Zenoh runtime): the skeleton as shipped, and with the runtime the cluster uses
# (bus/session.ZENOH_RUNTIME), which speeds the skeleton up too -- the floor is the best of them
VARIANTS = (("router", "fifo", ""), ("router", "callback", ""), ("router", "fifo", ZENOH_RUNTIME))
BARRIER_VARIANTS = (("barrier", "fifo", ""), ("barrier", "fifo", ZENOH_RUNTIME))
# the cluster's own receive mechanism (bus/session.Mailbox) in the bare tick: what it costs before any work
MAILBOX_VARIANT = (("barrier", "mailbox", ZENOH_RUNTIME),)


SKELETON_TIMEOUT_S = 300


def skeleton(scenario: Path, topology: str, handler: str, ticks: int, runtime: str = "") -> dict:
    """topology "barrier": bench/skeleton.py (router topology, started by a barrier)."""
    if topology == "barrier":
        argv = [sys.executable, str(BARRIER_SKELETON), "--scenario", str(scenario), "--handler", handler,
                "--ticks", str(ticks)]
    elif not SKELETON.exists():
        return {"error": f"{SKELETON} not found (the shared tools sit beside the repository)"}
    else:
        argv = [sys.executable, str(SKELETON), "--scenario", str(scenario), "--topology", topology,
                "--handler", handler, "--ticks", str(ticks)]
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if runtime:
        env["ZENOH_RUNTIME"] = runtime
    # its own session: a skeleton that hangs (at N = 100 one lost start-up message blocks a FIFO recv
    # for good) is killed with every role it started, and the bench goes on
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=SKELETON_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"error": f"no result within {SKELETON_TIMEOUT_S} s (killed)"}
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)   # roles it left behind after a failure
    if proc.returncode != 0 or not out.strip():
        return {"error": err.strip()[-400:]}
    return json.loads(out.strip().splitlines()[-1])


def compare(name: str, scenario: Path, skeleton_ticks: int, clusters: dict[str, tuple[str, ...]],
            repeats: int = 2, variants: tuple = VARIANTS) -> dict:
    # (a cluster row's arguments may start with "TASKNET_PURE=1": an environment variable for that run)
    """Skeleton variants and cluster runs of one scenario, alternated `repeats` times; ratios to the best."""
    floor: dict[str, list[float]] = {}
    runs: dict[str, list[dict]] = {}
    for k in range(repeats):
        for topology, handler, runtime in variants:
            res = skeleton(scenario, topology, handler, skeleton_ticks, runtime)
            label = f"{topology}_{handler}" + ("_handover" if runtime else "")
            floor.setdefault(label, []).append(res.get("ticks_per_s") or float("nan"))
        # every other round the other way round: a drift within the round biases no cluster row
        for label, extra in (reversed(clusters.items()) if k % 2 else clusters.items()):
            env = dict(a.split("=", 1) for a in extra if a.startswith("TASKNET_"))
            args = [a for a in extra if not a.startswith("TASKNET_")]
            runs.setdefault(label, []).append(run_cluster(scenario, *args, env=env))
    # (a variant that failed or hung is NaN: the best is over the others)
    best = float(np.nanmax([x for v in floor.values() for x in v]))
    shipped = float(np.nanmax([x for k, v in floor.items() if not k.endswith("_handover") for x in v]))
    out: dict = {"scenario": name, "skeleton_ticks_per_s": floor, "best_skeleton_ticks_per_s": best,
                 "best_shipped_skeleton_ticks_per_s": shipped, "cluster": {}}
    for label, rows in runs.items():
        rates = [r.get("ticks_per_s") or float("nan") for r in rows]
        out["cluster"][label] = {"ticks_per_s": rates, "ratio_to_best_skeleton": [x / best for x in rates],
                                 "ratio_to_best_shipped_skeleton": [x / shipped for x in rates], "runs": rows}
    return out


def bench_floor() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        paper = tmpd / "paper-300.toml"
        paper.write_text(variant(PAPER.read_text(), stages=[100, 100, 100]))
        # with the recording, 1200 ticks: every process imports rerun (~0.35 s CPU) right after tick 0,
        # which would fill most of a 300-tick run
        paper_long = tmpd / "paper-1200.toml"
        paper_long.write_text(variant(PAPER.read_text(), stages=[400, 400, 400]))
        paper_l5 = tmpd / "paper-l5.toml"
        paper_l5.write_text(variant(PAPER.read_text(), rounds=5, stages=[100, 100, 100]))
        n100 = tmpd / "paper-n100.toml"
        n100.write_text(sized_scenario(100, [40, 40, 40]))
        n300 = tmpd / "paper-n300.toml"
        n300.write_text(sized_scenario(300, [40, 40, 40]))
        return {
            "note": "lock-step; cluster rows run 300 ticks of the paper scenario (stages 100/100/100), 1200 with the "
                    "recording on, or 120 of N = 100 and N = 300; each ratio is to the best skeleton variant measured "
                    "in the same section; the skeleton always runs one consensus round (its L = 5 row is the L = 1 "
                    "floor); *_interpreted: TASKNET_PURE=1, the hot path not compiled (tasknet/native.py); "
                    "recording_direct: --sensor-telemetry direct (each sensor its own Rerun stream); barrier_*: "
                    "bench/skeleton.py, the same tick started by a barrier (the shared script loses a start-up message "
                    "at N = 100 and N = 300 and never ends); barrier_mailbox: that tick taking its messages the "
                    "cluster's way (direct callbacks into one mailbox, bus/session.Mailbox)",
            "hot_path": native.status(),
            "paper": compare("paper", paper, 600, {"no_recording": ("--no-rerun",),
                                                   "no_recording_interpreted": ("--no-rerun", "TASKNET_PURE=1")},
                             variants=VARIANTS + MAILBOX_VARIANT),
            # (recording_direct: every sensor its own Rerun stream, as before the relay, bus/telemetry.py)
            "paper_recording": compare("paper, 1200 ticks, recording on", paper_long, 600, {
                "recording": (), "recording_direct": ("--sensor-telemetry", "direct")}, repeats=2),
            "paper_L5": compare("paper, L = 5", paper_l5, 400, {"no_recording": ("--no-rerun",)}, repeats=1),
            # (the shared script's 6 s settle loses a start-up message at N = 100 too: its FIFO variants never
            # finished there, and cost the bench 300 s each)
            "N100": compare("N = 100", n100, 200, {"no_recording": ("--no-rerun",)}, repeats=1,
                            variants=BARRIER_VARIANTS),
            "N300": compare("N = 300", n300, 100, {"no_recording": ("--no-rerun",)}, repeats=1,
                            variants=BARRIER_VARIANTS),
        }


def bench_security(repeats: int = 3) -> dict:
    """Logins + access control (router; --tls adds TLS) and mutual TLS + access control (graph) against
    --insecure, beside the floor (issue 11)."""
    with tempfile.TemporaryDirectory() as tmp:
        paper = Path(tmp) / "paper-1200.toml"
        paper.write_text(variant(PAPER.read_text(), stages=[400, 400, 400]))
        res = compare("paper, 1200 ticks, no recording", paper, 600, {
            "router_secure": ("--no-rerun",), "router_insecure": ("--no-rerun", "--insecure"),
            "router_tls": ("--no-rerun", "--tls"),
            "graph_secure": ("--no-rerun", "--topology", "graph"),
            "graph_insecure": ("--no-rerun", "--topology", "graph", "--insecure")}, repeats=repeats)
    rows = res["cluster"]
    for topology, label in (("router", "router_secure"), ("router_tls", "router_tls"), ("graph", "graph_secure")):
        secure = rows[label]["ticks_per_s"]
        insecure = rows[f"{topology.split('_')[0]}_insecure"]["ticks_per_s"]
        res[f"{topology}_secure_over_insecure"] = {
            "median_ratio": sorted(secure)[len(secure) // 2] / sorted(insecure)[len(insecure) // 2],
            "mean_ratio": (sum(secure) / len(secure)) / (sum(insecure) / len(insecure)), "target": 0.9}
    res["note"] = "lock-step, paper scenario, 1200 ticks; the clusters alternate (order reversed every other " \
                  "round) with the skeleton between rounds; router: logins + rules over TCP (router_tls: + mutual " \
                  "TLS); graph: mutual TLS + rules; target: secure >= 0.9 x insecure"
    return res
