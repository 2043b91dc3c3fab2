"""Cluster benchmarks: `tasknet up` runs measured from outside, plus a Zenoh round trip on loopback."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CLK = os.sysconf("SC_CLK_TCK")


def _proc_stats(pids: list[int]) -> tuple[float, list[int]]:
    """(total CPU seconds of these processes, RSS in KiB of each)."""
    cpu, rss = 0.0, []
    for pid in pids:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            cpu += (int(stat[11]) + int(stat[12])) / CLK
            m = re.search(r"VmRSS:\s+(\d+)", Path(f"/proc/{pid}/status").read_text())
            rss.append(int(m.group(1)) if m else 0)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return cpu, rss


def _pss_and_threads(pids: list[int]) -> tuple[list[int], list[int]]:
    """PSS in KiB (shared pages split among their users: what a sensor really costs) and threads, per process."""
    pss, threads = [], []
    for pid in pids:
        try:
            m = re.search(r"^Pss:\s+(\d+)", Path(f"/proc/{pid}/smaps_rollup").read_text(), flags=re.M)
            t = re.search(r"Threads:\s+(\d+)", Path(f"/proc/{pid}/status").read_text())
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        pss.append(int(m.group(1)) if m else 0)
        threads.append(int(t.group(1)) if t else 0)
    return pss, threads


def _center_rows(out: Path) -> int:
    from tasknet.bus.records import count_rows

    return count_rows(out / "records" / "center")


def run_cluster(scenario: Path, *extra: str, ok_codes: tuple[int, ...] = (0,), env: dict | None = None) -> dict:
    """One `tasknet up`, sampled from outside: CPU per tick and RSS in the middle of the run (`env`: added to
    the environment, e.g. TASKNET_PURE=1)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        argv = [sys.executable, "-m", "tasknet.deploy", "up", str(scenario), "--out", str(out), *extra]
        started = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, **(env or {})})
        samples: list[tuple[float, float, int, list[int], int]] = []
        memory: list[tuple[list[int], list[int]]] = []

        def sample() -> None:
            while proc.poll() is None:
                try:
                    info = json.loads((out / "run.json").read_text())
                    pids = [p for name, p in info["pids"].items() if name != "rerun-viewer"]
                    sensors = [p for name, p in info["pids"].items() if name.startswith("sensor/")]
                    cpu, alive = _proc_stats(pids + [proc.pid])
                    _, rss = _proc_stats(sensors)
                    samples.append((time.perf_counter(), cpu, _center_rows(out), rss, len(alive)))
                    if samples[-1][2] > 0 and len(memory) < 3:
                        memory.append(_pss_and_threads(sensors))
                except (FileNotFoundError, json.JSONDecodeError, KeyError):
                    pass
                time.sleep(1.0)

        thread = threading.Thread(target=sample)
        thread.start()
        stdout, stderr = proc.communicate(timeout=3600)
        thread.join()
        wall = time.perf_counter() - started
        if proc.returncode not in ok_codes:
            return {"error": stderr.strip()[-500:], "argv": argv[3:]}
        summary = json.loads((out / "summary.json").read_text())
    everyone = max((s[4] for s in samples), default=0)
    mid = [s for s in samples if s[2] > 0 and s[4] == everyone]   # every process still alive
    cpu_per_tick = None
    rss_mb = None
    if len(mid) >= 3:
        a, b = mid[len(mid) // 4], mid[-1]
        if b[2] > a[2]:
            cpu_per_tick = (b[1] - a[1]) / (b[2] - a[2])
        rss = [r for s in mid for r in s[3]]
        rss_mb = float(np.median(rss)) / 1024 if rss else None
    pss = [p for m in memory for p in m[0]]
    threads = [t for m in memory for t in m[1]]
    return {"args": list(extra), "ticks": summary["ticks"], "ticks_per_s": summary["ticks_per_s"],
            "outcome": summary.get("outcome"), "keep_up": summary.get("keep_up"),
            "pss_mb_per_sensor_median": float(np.median(pss)) / 1024 if pss else None,
            "threads_per_sensor_median": float(np.median(threads)) if threads else None,
            "startup_s": summary["startup_s"], "wall_s": wall, "processes": summary["processes"],
            "cpu_s_per_tick": cpu_per_tick, "rss_mb_per_sensor_median": rss_mb,
            "switches": [(s["t"], s["cause"]) for s in summary["switches"]], "errors": summary.get("errors")}


def variant(text: str, rounds: int | None = None, stages: list[int] | None = None) -> str:
    if rounds is not None:
        text = re.sub(r"^L = \d+", f"L = {rounds}", text, flags=re.M)
    if stages is not None:
        text = re.sub(r"^stage_lengths = \[.*?\]", f"stage_lengths = {stages}", text, flags=re.M)
    return text


def sized_scenario(n_sensors: int, stages: list[int]) -> str:
    """The paper's system with N sensors (scenarios/tools/make_sized.py), with the given stage lengths."""
    sys.path.insert(0, str(ROOT / "scenarios" / "tools"))
    from make_sized import sized_scenario as make

    return variant(make(n_sensors), stages=stages)


def zenoh_round_trip(samples: int = 500) -> dict:
    """Ping-pong between two client sessions through a router on loopback (all in one process)."""
    import zenoh

    from tasknet.bus.session import zenoh_config
    from tasknet.deploy.launch.rerun_server import free_port

    port = free_port()
    router = zenoh.open(zenoh_config("router", listen=[f"tcp/127.0.0.1:{port}"]))
    a = zenoh.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
    b = zenoh.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
    pong = threading.Event()
    subs = [b.declare_subscriber("bench/ping", lambda s: b.put("bench/pong", b"y")),
            a.declare_subscriber("bench/pong", lambda s: pong.set())]
    time.sleep(0.5)
    rtts = []
    for _ in range(samples):
        pong.clear()
        t0 = time.perf_counter()
        a.put("bench/ping", b"x")
        if pong.wait(1.0):
            rtts.append(time.perf_counter() - t0)
    for s in subs:
        s.undeclare()
    for s in (a, b, router):
        s.close()
    rtts = np.array(rtts) * 1e6
    return {"rtt_us_p50": float(np.median(rtts)), "rtt_us_p90": float(np.percentile(rtts, 90)),
            "samples": len(rtts)}


def bench_cluster() -> dict:
    short = [100, 100, 100]
    out: dict = {"note": "paper: the full 2100-tick run; the other rows run 300 ticks (stages 100/100/100)"}
    out["zenoh"] = zenoh_round_trip()
    one_way_us = out["zenoh"]["rtt_us_p50"] / 2
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)

        def scenario(name: str, text: str) -> Path:
            p = tmpd / f"{name}.toml"
            p.write_text(text)
            return p

        base = PAPER.read_text()
        out["paper_L1_router_recording"] = run_cluster(PAPER)
        out["paper_L5_router_recording"] = run_cluster(scenario("l5", variant(base, rounds=5, stages=short)))
        out["paper_L1_router_short"] = run_cluster(scenario("l1", variant(base, stages=short)), "--no-rerun")
        out["paper_L1_peer_short"] = run_cluster(scenario("l1p", variant(base, stages=short)), "--no-rerun",
                                                 "--topology", "peer")
        for n in (10, 30, 60):
            out[f"N{n}_L1_router_short"] = run_cluster(scenario(f"n{n}", sized_scenario(n, short)), "--no-rerun")
    for name, rounds in (("paper_L1_router_recording", 1), ("paper_L5_router_recording", 5)):
        row = out[name]
        row["latency_floor_ticks_per_s"] = 1e6 / ((rounds + 3) * one_way_us)
    return out
