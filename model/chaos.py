"""A reproducible random fault schedule for `tasknet chaos` (pure: a seed and a scenario in, faults out).

Over ticks [WARMUP, horizon - SETTLE) it draws faults_per_100 faults per 100
ticks: kill, pause (resumed 10-60 ticks later), restart or delay with loss
(healed 10-60 ticks later) of a sensor, and pauses of the plant and the center
for 1-3 s of wall time (in lock-step their ticks stop meanwhile, so their
resume is timed, not ticked).  At most a third of the sensors are down (killed
or paused) at once, so the network keeps most of its graph; a killed sensor is
restarted later with probability 1/2.  The last SETTLE ticks are fault-free:
the run must recover there (deploy/chaos.py checks it).
"""

from __future__ import annotations

import numpy as np

from tasknet.model.faults import Fault
from tasknet.model.system import Scenario

WARMUP = 20      # no fault before this tick
SETTLE = 150     # fault-free ticks at the end (the recovery check looks 100 ticks past the last fault)
SENSOR_ACTIONS = ("kill", "pause", "restart", "delay")
ROLE_PAUSE = 0.15   # of the faults: a timed pause of the plant or of the center


def chaos_schedule(sc: Scenario, seed: int, faults_per_100: float) -> tuple[Fault, ...]:
    """The faults of one chaos run, sorted by tick; the same seed gives the same schedule."""
    rng = np.random.default_rng([seed, 0xC4A05])
    last = sc.horizon - SETTLE
    if last <= WARMUP:
        return ()
    count = int(round(faults_per_100 * (last - WARMUP) / 100))
    ticks = np.sort(rng.integers(WARMUP, last, size=count))
    down: dict[str, int] = {}      # sensor -> tick it comes back (a large tick: killed for good)
    faults: list[Fault] = []
    max_down = max(1, sc.n_sensors // 3)
    for t in (int(x) for x in ticks):
        down = {s: back for s, back in down.items() if back > t}
        if rng.random() < ROLE_PAUSE:
            faults.append(Fault(t, "pause", "plant" if rng.random() < 0.5 else "center",
                                for_s=round(float(rng.uniform(1.0, 3.0)), 2)))
            continue
        action = SENSOR_ACTIONS[int(rng.integers(len(SENSOR_ACTIONS)))]
        up = [i for i in range(1, sc.n_sensors + 1) if f"sensor/{i}" not in down]
        if action in ("kill", "pause") and len(down) >= max_down:
            action = "delay"
        node = f"sensor/{int(rng.choice(up))}"
        back = t + int(rng.integers(10, 61))
        if action == "kill":
            restart = rng.random() < 0.5 and back < last
            down[node] = back if restart else 1 << 30
            faults.append(Fault(t, "kill", node))
            if restart:
                faults.append(Fault(back, "restart", node))
        elif action == "pause":
            down[node] = back
            faults.append(Fault(t, "pause", node))
            faults.append(Fault(min(back, last), "resume", node))
        elif action == "restart":
            down[node] = t + 1
            faults.append(Fault(t, "restart", node))
        else:
            faults.append(Fault(t, "delay", node, ms=round(float(rng.uniform(1, 20)), 1),
                                loss=round(float(rng.uniform(0, 0.3)), 2)))
            faults.append(Fault(min(back, last), "heal", node))
    return tuple(sorted(faults, key=lambda f: f.tick))


def killed_for_good(faults: tuple[Fault, ...]) -> set[str]:
    """The nodes a schedule kills and never restarts."""
    gone: set[str] = set()
    for f in faults:
        if f.action == "kill":
            gone.add(f.node)
        elif f.action == "restart":
            gone.discard(f.node)
    return gone
