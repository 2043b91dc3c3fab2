"""A reproducible random fault schedule for `tasknet chaos` (pure: a seed and a scenario in, faults out).

Over ticks [WARMUP, horizon - SETTLE) it draws faults_per_100 faults per 100 ticks, of every kind a user can
break the system with:

    sensor   kill (restarted later with probability 1/2), pause (resumed 10-60 ticks later), restart, delay
             with loss of its outgoing messages (healed 10-60 ticks later)
    link     cut of a graph edge, or a delay with loss of one direction of it (`delay --to`), healed 10-60
             ticks later
    host     partition of an emulated host other than h1 (which holds the plant and the center), reconnected
             10-60 ticks later -- only when the run has hosts (`tasknet chaos --hosts N`)
    freeze   of any role, unannounced (SIGSTOP for 0.5-3 s of wall time, well inside the run's grace: a frozen
             role only costs time, deploy/launch/freezes.py)
    pause    of the plant or the center, timed (1-3 s of wall time: in lock-step no tick passes meanwhile)
    slow     a sensor's clock 1-10 ticks slow (I35), healed 10-60 ticks later: drawn from a stream of its own
             (the other kinds' schedule of a seed is what it was before slow came), on sensors no other fault
             of the schedule names, and early enough that its error has decayed by the recovery check: what it
             adds to the estimates is large (the paper, 8 ticks slow on sensor 16 for 40 ticks: ||xhat_s - x||
             ~90, the engine and the cluster alike) and decays at the rate rho(A - G'C') of the whole network
             (0.9775 in the paper: 400 ticks to a 1e-4th)
    switch freeze  realtime only (switches given): a freeze of the plant or the center 1-10 ticks before a switch
             of the fault-free run, where a certificate resting on what the frozen role missed would move on
             falsely (I34; in lock-step no tick passes while a role is frozen, so it is drawn only in realtime)

At most a third of the sensors are down at once (killed or paused) and at most as many links cut, so the network
keeps most of its graph; a partition comes alone (nothing else down, and nothing goes down while it lasts),
whatever share of the sensors its host holds.  The last SETTLE ticks are fault-free: the run must recover
there (deploy/launch/chaos.py checks it).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from tasknet.model.failover import detectability_radius
from tasknet.model.faults import Fault
from tasknet.model.system import Scenario

WARMUP = 20      # no fault before this tick
SETTLE = 150     # fault-free ticks at the end (the recovery check looks 100 ticks past the last fault)
# what is drawn, with its weight: the sensor kinds as before, and the links, the hosts and the freezes
KINDS = {"kill": 1.0, "pause": 1.0, "restart": 1.0, "delay": 1.0, "cut": 1.0, "link delay": 1.0,
         "partition": 1.0, "freeze": 1.0, "role pause": 0.5}
FREEZE_S = (0.5, 3.0)   # an unannounced freeze: well inside the default grace (15 s)
SWITCH_FREEZE = 1.0     # the weight of a freeze just before a switch, when the switches are given (realtime)
SLOW_SHARE = 0.1        # slow clocks, as a share of the faults drawn (one kind in ten)
SLOW_BY = (1, 11)       # ... that many ticks slow
BEFORE_SWITCH = (1, 11)   # ... that many ticks before it


def chaos_schedule(sc: Scenario, seed: int, faults_per_100: float,
                   hosts: dict[str, list[str]] | None = None, switches: tuple[int, ...] = ()) -> tuple[Fault, ...]:
    """The faults of one chaos run, sorted by tick; the same seed gives the same schedule.

    hosts: the run's emulated hosts, each with its sensors ("sensor/<i>"), h1 first (it holds the plant and
    the center and is never partitioned); None: no host faults.  switches: the fault-free run's switch ticks
    (realtime chaos): freezes of the plant and the center just before them are drawn too."""
    rng = np.random.default_rng([seed, 0xC4A05])
    last = sc.horizon - SETTLE
    if last <= WARMUP:
        return ()
    count = int(round(faults_per_100 * (last - WARMUP) / 100))
    ticks = np.sort(rng.integers(WARMUP, last, size=count))
    far = [h for h in (hosts or {}) if h != "h1" and hosts[h]]
    weight = {**KINDS, **({"switch freeze": SWITCH_FREEZE} if switches else {})}
    kinds = [k for k in weight if k != "partition" or far]
    weights = np.array([weight[k] for k in kinds]) / sum(weight[k] for k in kinds)
    edges = [(int(i) + 1, int(j) + 1) for i, j in sc.edges]
    down: dict[str, int] = {}               # sensor -> tick it comes back (a large tick: killed for good)
    cut: dict[tuple[int, int], int] = {}    # edge -> tick it is healed
    parted: dict[str, int] = {}             # host -> tick it is reconnected
    faults: list[Fault] = []
    max_down = max(1, sc.n_sensors // 3)
    for t in (int(x) for x in ticks):
        down = {s: back for s, back in down.items() if back > t}
        cut = {e: back for e, back in cut.items() if back > t}
        parted = {h: back for h, back in parted.items() if back > t}
        back = min(t + int(rng.integers(10, 61)), last)
        kind = kinds[int(rng.choice(len(kinds), p=weights))]
        up = [i for i in range(1, sc.n_sensors + 1) if f"sensor/{i}" not in down]
        if kind in ("kill", "pause") and len(down) >= max_down:
            kind = "delay"
        if kind == "partition":
            # (a host may hold more than a third of the sensors: one partition at a time, with nothing else down,
            # and nothing else goes down while it lasts -- it heals by itself at its reconnect)
            free = [h for h in far if not parted and not down and (len(hosts[h]) <= max_down or not cut)]
            if not free:
                kind = "link delay"
            else:
                host = free[int(rng.integers(len(free)))]
                parted[host] = back
                for s in hosts[host]:
                    down[s] = back
                faults += [Fault(t, "partition", "", host=host), Fault(back, "reconnect", "", host=host)]
                continue
        if kind in ("cut", "link delay"):
            live = [e for e in edges if e not in cut and f"sensor/{e[0]}" not in down and f"sensor/{e[1]}" not in down]
            if kind == "cut" and len(cut) >= max_down or not live:
                kind = "delay"
            else:
                a, b = live[int(rng.integers(len(live)))]
                if rng.random() < 0.5:
                    a, b = b, a
                node, peer = f"sensor/{a}", f"sensor/{b}"
                if kind == "cut":
                    cut[(min(a, b), max(a, b))] = back
                    faults += [Fault(t, "cut", node, peer=peer), Fault(back, "heal", node, peer=peer)]
                else:   # node's messages to peer, one way
                    faults += [Fault(t, "delay", node, ms=round(float(rng.uniform(1, 20)), 1),
                                     jitter_ms=round(float(rng.uniform(0, 3)), 1),
                                     loss=round(float(rng.uniform(0, 0.3)), 2), peer=peer),
                               Fault(back, "heal", node, peer=peer)]
                continue
        if kind == "switch freeze":
            near = [w - int(rng.integers(*BEFORE_SWITCH)) for w in switches]
            near = [k for k in near if WARMUP <= k < last]
            if near:
                faults.append(Fault(near[int(rng.integers(len(near)))], "freeze",
                                    "plant" if rng.random() < 0.5 else "center",
                                    for_s=round(float(rng.uniform(*FREEZE_S)), 2)))
                continue
            kind = "freeze"
        if kind == "freeze":
            roles = ["plant", "center", *(f"sensor/{i}" for i in up)]
            node = roles[int(rng.integers(len(roles)))]
            faults.append(Fault(t, "freeze", node, for_s=round(float(rng.uniform(*FREEZE_S)), 2)))
            continue
        if kind == "role pause":
            faults.append(Fault(t, "pause", "plant" if rng.random() < 0.5 else "center",
                                for_s=round(float(rng.uniform(1.0, 3.0)), 2)))
            continue
        node = f"sensor/{int(rng.choice(up))}"
        if kind == "kill":
            restart = rng.random() < 0.5 and back < last
            down[node] = back if restart else 1 << 30
            faults.append(Fault(t, "kill", node))
            if restart:
                faults.append(Fault(back, "restart", node))
        elif kind == "pause":
            down[node] = back
            faults += [Fault(t, "pause", node), Fault(back, "resume", node)]
        elif kind == "restart":
            down[node] = t + 1
            faults.append(Fault(t, "restart", node))
        else:
            faults += [Fault(t, "delay", node, ms=round(float(rng.uniform(1, 20)), 1),
                             loss=round(float(rng.uniform(0, 0.3)), 2)), Fault(back, "heal", node)]
    faults += _slow_clocks(sc, seed, count, last, faults, hosts or {})
    return tuple(sorted(faults, key=lambda f: f.tick))


def _slow_clocks(sc: Scenario, seed: int, count: int, last: int, faults: list[Fault],
                 hosts: dict[str, list[str]]) -> list[Fault]:
    """Slow clocks on the sensors no other fault names (a kill or a delay's heal would end them early), one at a
    time on each, healed 10-60 ticks later; a stream of their own, so the rest of the schedule is unchanged."""
    rng = np.random.default_rng([seed, 0x510C])
    rho = detectability_radius(sc, set(range(sc.n_sensors)))
    forget = int(np.ceil(np.log(1e4) / -np.log(rho))) if 0 < rho < 1 else sc.horizon   # ticks to a 1e-4th
    last = last - forget - 60   # (its heal comes at most 60 ticks on)
    if last <= WARMUP:
        return []
    named = {f.node for f in faults} | {s for f in faults if f.host for s in hosts.get(f.host, [])}
    free = [f"sensor/{i}" for i in range(1, sc.n_sensors + 1) if f"sensor/{i}" not in named]
    until: dict[str, int] = {}
    slow: list[Fault] = []
    for t in (int(x) for x in np.sort(rng.integers(WARMUP, last, size=int(round(count * SLOW_SHARE))))):
        idle = [s for s in free if until.get(s, -1) < t]
        if not idle:
            continue
        node = idle[int(rng.integers(len(idle)))]
        back = min(t + int(rng.integers(10, 61)), last)
        until[node] = back
        slow += [Fault(t, "slow", node, by=int(rng.integers(*SLOW_BY))), Fault(back, "heal", node)]
    return slow


def fault_kind(f: Fault) -> str:
    """A fault's kind as the schedule draws them (and the bench counts them)."""
    if f.host:
        return f.action
    if f.peer:
        return "cut" if f.action == "cut" else "link delay" if f.action == "delay" else "link heal"
    if f.action == "pause" and f.node in ("plant", "center"):
        return "role pause"
    if f.action == "freeze":
        return "freeze" if f.node.startswith("sensor/") else f"freeze {f.node}"
    return f.action


UNDO = ("heal", "resume", "reconnect")   # what ends a fault drawn before


def drawn(faults: tuple[Fault, ...]) -> dict[str, int]:
    """How many faults of each kind a schedule holds (their heals, resumes and reconnects not counted)."""
    return dict(sorted(Counter(fault_kind(f) for f in faults if f.action not in UNDO).items()))


def killed_for_good(faults: tuple[Fault, ...]) -> set[str]:
    """The nodes a schedule kills and never restarts."""
    gone: set[str] = set()
    for f in faults:
        if f.action == "kill":
            gone.add(f.node)
        elif f.action == "restart":
            gone.discard(f.node)
    return gone
