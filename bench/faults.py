"""`make bench` section `faults`: how fast the control plane and the reactions are, on a live cluster.

The small scenario with long stages (lock-step, no recording): round trip of a
`status` request to the launcher; from `pause` to the launcher's membership
event (the liveliness lease); from `resume` to the sensor's rejoin; from
`restart` to the restarted sensor's rejoin; from `kill` to the neighbours'
"gone" events.  Times come from the request walls and the events' wall times.
Then lock-step throughput with a loss fault on one sensor (null messages,
bus/impair.py): the small scenario at 0, 5 and 20 % loss on sensor 3.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "scenarios" / "small.toml"


def _wait_ticks(out: Path, tick: int, timeout: float = 120) -> None:
    from tasknet.bus.records import count_rows

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if count_rows(out / "records" / "center") >= tick:
            return
        time.sleep(0.1)
    raise TimeoutError(tick)


def bench_faults() -> dict:
    from tasknet.deploy.cli.remote import ask_launcher

    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "long.toml"
        scenario.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [3000, 80]")
                            .replace("radius = 0.5 }", "radius = 0.001 }"))
        out = Path(tmp) / "run"
        proc = subprocess.Popen([sys.executable, "-m", "tasknet.deploy", "up", str(scenario), "--out", str(out),
                                 "--no-rerun"],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            while not (out / "run.json").exists():
                time.sleep(0.05)
            info = json.loads((out / "run.json").read_text())
            _wait_ticks(out, 100)
            rtts = []
            for _ in range(10):
                started = time.perf_counter()
                ask_launcher(info, {"action": "status"})
                rtts.append(time.perf_counter() - started)
            walls = {}
            for action, node, pause_s in (("pause", "sensor/3", 3.0), ("resume", "sensor/3", 2.0),
                                          ("kill", "sensor/4", 1.0), ("restart", "sensor/4", 4.0)):
                walls[(action, node)] = time.time()
                ask_launcher(info, {"action": action, "node": node})
                time.sleep(pause_s)
            proc.send_signal(2)
            proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        events = json.loads((out / "summary.json").read_text())["events"]

    def first(pred, after: float) -> float | None:
        hits = [e["wall"] for e in events if pred(e) and e["wall"] >= after]
        return min(hits) - after if hits else None

    loss = {f"{p:g}": _lossy_run(p) for p in (0.0, 0.05, 0.2)}
    pause = walls[("pause", "sensor/3")]
    resume = walls[("resume", "sensor/3")]
    kill = walls[("kill", "sensor/4")]
    restart = walls[("restart", "sensor/4")]
    return {
        "scenario": "small (N = 6, L = 2), stages 3000/80, lock-step, no recording",
        "status_request_rtt_ms_median": 1000 * statistics.median(rtts),
        "pause_to_membership_event_s": first(lambda e: "membership: sensor/3 gone" in e["text"], pause),
        "pause_to_neighbour_leaves_it_out_s": first(lambda e: "neighbour sensor 3 is gone" in e["text"], pause),
        "resume_to_rejoin_s": first(lambda e: e["node"] == "sensor/3" and "rejoined" in e["text"], resume),
        "kill_to_neighbour_leaves_it_out_s": first(lambda e: "neighbour sensor 4 is gone" in e["text"], kill),
        "restart_to_rejoin_s": first(lambda e: e["node"] == "sensor/4" and "rejoined" in e["text"], restart),
        "lockstep_loss_on_sensor_3": loss,
    }


def _lossy_run(loss: float) -> dict:
    """The small scenario (139 ticks, lock-step, no recording) with `loss` on sensor 3 from tick 10."""
    with tempfile.TemporaryDirectory() as tmp:
        faults = Path(tmp) / "faults.toml"
        faults.write_text(f'[[faults]]\ntick = 10\naction = "delay"\nnode = "sensor/3"\nms = 0\nloss = {loss}\n')
        out = Path(tmp) / "run"
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tasknet.deploy", "up", str(SMALL), "--out", str(out), "--no-rerun",
                        "--faults", str(faults)], cwd=ROOT, check=True, capture_output=True)
        wall = time.perf_counter() - started
        s = json.loads((out / "summary.json").read_text())
    m = s["messages"]
    return {"wall_s": wall, "ticks_per_s": s["ticks_per_s"], "lost_by_sensor_3": m["sensor-3"]["impaired_lost"],
            "missed_by_neighbours": m["sensor-2"]["missed"] + m["sensor-4"]["missed"]}
