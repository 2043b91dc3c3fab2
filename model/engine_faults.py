"""Faults in the engine: a faults file's link faults applied at exact ticks, vectorised over the runs.

Interpretation I26 (docs/interpretations.md): a link fault scripted for tick k acts on step k of Algorithm 2,
xhat(k) -> xhat(k+1), and on every later step until it is healed.  A cut of the link between sensors i and j
means neither sums the other's iterates in any round of those steps (line 6 of Algorithm 2 over the graph
without the edge); a heal at tick h restores the edge from step h on.  Every run of a Monte Carlo batch has the
same faults, so a step's consensus is one matrix for all of them: I - alpha L(G_k), the Laplacian of the graph
the step had.

The same steps are what a cluster's sensors apply: the launcher gives each the schedule of the run's scripted
cuts (`--link-cuts`, format_cuts / parse_cuts), and a sensor drops a neighbour's iterates of a cut step and does
not wait for them (agents/inbox.py), whenever they arrive, so a lock-step cluster run with scripted cuts equals
the engine's.  Cuts given live (`tasknet cut`) act when their message arrives instead.

A link's loss (I27): `delay sensor/j --to sensor/i ... loss p` loses consensus iterates on the link j -> i;
which ones is decided by the message's identity, the receiver and the run (model/loss.py), so every Monte Carlo
run loses its own and a cluster run of the same seed and run loses the same.  A lost iterate is left out of the
round's sum, as a null message is in lock-step: the round's matrix is I - alpha L of the iterates that arrived,
one per run.  The loss acts from the delay's step until a later delay of the same link, a cut or heal of the
link or a heal of either sensor; its added latency only costs time.  The cluster's sensors apply the same
schedule to what they receive (`--link-losses`, agents/inbox.py).

A kill for good (I29): `kill sensor/j` at tick k with no later restart of j: j runs its steps before k and no
other; from step k no neighbour sums its iterates, as if its links were cut for good, and its estimate is not
recorded after xhat_j(k).  The cluster's sensor j stops itself once step k - 1 is done and its neighbours have
moved on (`--kills`), and they leave it out from step k (its edges are in `--link-cuts`), so a lock-step run
equals the engine.  The engine refuses a kill of a sensor the schedule names (the center's failover is not
modelled) and one that splits the graph (the center would read another part, I22).

What only costs time in lock-step is accepted as nothing to apply: a delay without loss (lock-step waits for
every message) and a freeze (within the grace it only costs time; the cluster shows it equal to the engine,
tests/test_whole_system.py).  Every other kind is refused in one line for now: pauses, restarts, kills of the
plant or the center and a node's own loss (a sensor's loses its final estimates to the center too, the plant's
y(t), the center's u(t)) change who steps and what arrives in ways the engine does not model yet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tasknet.model import loss
from tasknet.model.faults import Fault, FaultError
from tasknet.model.graph import consensus_matrix, is_connected, laplacian
from tasknet.model.system import Scenario

LINK_KINDS = ("cut", "heal")
TIMING_ONLY = ("freeze",)   # ... and "delay" without loss


Edge = tuple[int, int]            # (i, j), i < j, 0-based
Steps = list[tuple[int, int | None]]   # [from, to) step intervals; to None: to the end of the run


def sensor_index(node: str) -> int:
    """0-based index of "sensor/<i>"."""
    return int(node.split("/", 1)[1]) - 1


def _edge(i: int, j: int) -> Edge:
    return (min(i, j), max(i, j))


def cut_intervals(faults: Sequence[Fault]) -> dict[Edge, Steps]:
    """Each edge -> the steps it is cut in, from the cuts and heals of a faults list (in tick order, a file's order
    within a tick): `cut A B` opens an interval at its tick, `heal A B` closes it, `heal A` closes all of A's."""
    open_at: dict[Edge, int] = {}
    out: dict[Edge, Steps] = {}

    def close(edge: Edge, t: int) -> None:
        start = open_at.pop(edge)
        if t > start:
            out.setdefault(edge, []).append((start, t))

    for f in sorted(faults, key=lambda f: f.tick):
        if f.action not in LINK_KINDS or not f.node.startswith("sensor/"):
            continue
        i = sensor_index(f.node)
        if f.peer:
            edge = _edge(i, sensor_index(f.peer))
            if f.action == "cut":
                open_at.setdefault(edge, f.tick)
            elif edge in open_at:
                close(edge, f.tick)
        elif f.action == "heal":
            for edge in [e for e in open_at if i in e]:
                close(edge, f.tick)
    for edge, start in open_at.items():
        out.setdefault(edge, []).append((start, None))
    return out


def kills_of(faults: Sequence[Fault]) -> dict[int, int]:
    """Sensors (0-based) killed for good -> the tick: a kill with no later restart of the same sensor (I29)."""
    out: dict[int, int] = {}
    for f in sorted(faults, key=lambda f: f.tick):
        if f.node.startswith("sensor/") and f.action in ("kill", "restart"):
            i = sensor_index(f.node)
            if f.action == "restart":
                out.pop(i, None)
            else:
                out.setdefault(i, f.tick)
    return out


def scripted_cuts(faults: Sequence[Fault], adjacency: np.ndarray) -> dict[Edge, Steps]:
    """The steps each edge is cut in: the scripted cuts and heals, and every edge of a sensor killed for good from
    its kill on (no heal brings those back)."""
    out = {edge: list(steps) for edge, steps in cut_intervals(faults).items()}
    for i, k in kills_of(faults).items():
        for j in np.flatnonzero(np.asarray(adjacency)[i]):
            out.setdefault(_edge(i, int(j)), []).append((k, None))
    return out


def format_kills(kills: dict[int, int]) -> str:
    """`j:k,...` (1-based sensor, the tick it is killed at): what each sensor reads its own stop from."""
    return ",".join(f"{i + 1}:{k}" for i, k in sorted(kills.items()))


def parse_kills(spec: str) -> dict[int, int]:
    """format_kills' text back, 1-based sensor -> tick; ValueError naming the part that is not `j:k`."""
    out: dict[int, int] = {}
    for part in filter(None, spec.split(",")):
        try:
            j, k = (int(v) for v in part.split(":"))
        except ValueError:
            raise ValueError(f"{part!r} is not j:k") from None
        if j < 1 or k < 0 or j in out:
            raise ValueError(f"{part!r} is not j:k")
        out[j] = k
    return out


def is_cut(steps: Steps, step: int) -> bool:
    return any(a <= step and (b is None or step < b) for a, b in steps)


def format_cuts(intervals: dict[Edge, Steps]) -> str:
    """The schedule as the launcher passes it to the sensors: `i-j:from:to,...` (1-based ids; to empty: the end)."""
    return ",".join(f"{i + 1}-{j + 1}:{a}:{'' if b is None else b}" for (i, j), steps in sorted(intervals.items())
                    for a, b in steps)


def parse_cuts(spec: str) -> dict[Edge, Steps]:
    """format_cuts' text back; ValueError naming the part that is not `i-j:from:to`."""
    out: dict[Edge, Steps] = {}
    for part in filter(None, spec.split(",")):
        try:
            pair, a, b = part.split(":")
            i, j = (int(v) - 1 for v in pair.split("-"))
            start, end = int(a), (int(b) if b else None)
        except ValueError:
            raise ValueError(f"{part!r} is not i-j:from:to") from None
        if i < 0 or j < 0 or i == j or start < 0 or (end is not None and end <= start):
            raise ValueError(f"{part!r} is not i-j:from:to")
        out.setdefault(_edge(i, j), []).append((start, end))
    return out


def cuts_of(intervals: dict[Edge, Steps], i: int) -> dict[int, Steps]:
    """Sensor i's (0-based) cut neighbours, 1-based as the bus names them, with the steps of each cut."""
    return {(b if a == i else a) + 1: steps for (a, b), steps in intervals.items() if i in (a, b)}


@dataclass(frozen=True)
class LinkLoss:
    """A scripted loss of the consensus iterates on the link sender -> receiver (I27), 0-based, over steps
    [start, end)."""

    sender: int
    receiver: int
    p: float
    start: int
    end: int | None        # None: to the end of the run

    def covers(self, step: int) -> bool:
        return self.start <= step and (self.end is None or step < self.end)


def is_link_loss(f: Fault) -> bool:
    """A lossy delay of one link between sensors (delay A --to B)."""
    return f.action == "delay" and f.loss > 0 and f.node.startswith("sensor/") and f.peer.startswith("sensor/")


def loss_schedule(faults: Sequence[Fault]) -> list[LinkLoss]:
    """The link losses of a faults list, each from its delay's tick until what ends it (a later delay of the
    same link, a cut or heal of the link, a heal of either sensor)."""
    open_at: dict[Edge, tuple[int, float]] = {}
    out: list[LinkLoss] = []

    def close(key: Edge, t: int) -> None:
        start, p = open_at.pop(key)
        if t > start:
            out.append(LinkLoss(key[0], key[1], p, start, t))

    for f in sorted(faults, key=lambda f: f.tick):
        if not f.node.startswith("sensor/"):
            continue
        i = sensor_index(f.node)
        j = sensor_index(f.peer) if f.peer.startswith("sensor/") else None
        if f.action == "delay" and j is not None:
            ended = [(i, j)]
        elif f.action in LINK_KINDS and j is not None:
            ended = [(i, j), (j, i)]
        elif f.action == "heal":
            ended = [key for key in open_at if i in key]
        else:
            continue
        for key in ended:
            if key in open_at:
                close(key, f.tick)
        if is_link_loss(f):
            open_at[(i, j)] = (f.tick, f.loss)
    for key in list(open_at):
        start, p = open_at.pop(key)
        out.append(LinkLoss(key[0], key[1], p, start, None))
    return sorted(out, key=lambda r: (r.start, r.sender, r.receiver))


def format_losses(rules: Sequence[LinkLoss]) -> str:
    """The losses as the launcher passes them to the sensors: `j>i:p:from:to,...` (1-based ids; to empty: the end)."""
    return ",".join(f"{r.sender + 1}>{r.receiver + 1}:{r.p!r}:{r.start}:"
                    f"{'' if r.end is None else r.end}" for r in rules)


def parse_losses(spec: str) -> list[LinkLoss]:
    """format_losses' text back; ValueError naming the part that is not `j>i:p:from:to`."""
    out = []
    for part in filter(None, spec.split(",")):
        try:
            pair, p, a, b = part.split(":")
            j, i = pair.split(">")
            rule = LinkLoss(int(j) - 1, int(i) - 1, float(p), int(a), int(b) if b else None)
        except ValueError:
            raise ValueError(f"{part!r} is not j>i:p:from:to") from None
        if rule.sender < 0 or rule.receiver == rule.sender or rule.receiver < 0 or not 0 < rule.p <= 1 \
                or rule.start < 0 or (rule.end is not None and rule.end <= rule.start):
            raise ValueError(f"{part!r} is not j>i:p:from:to")
        out.append(rule)
    return out


Received = list[tuple[int, int | None, float, int]]   # (start, end, p, salt) of the losses on one link


def losses_into(rules: Sequence[LinkLoss], i: int, neighbours: Sequence[int], seed: int,
                run: int) -> dict[int, Received]:
    """The losses on the links into sensor i (0-based) of a run, by neighbour (1-based, as the bus names them),
    each with the salt that decides its messages (model/loss.py): the receiver's."""
    salt = loss.salt(seed, run, f"sensor/{i + 1}", "in")
    out: dict[int, Received] = {}
    for r in rules:
        if r.receiver == i and r.sender in neighbours:
            out.setdefault(r.sender + 1, []).append((r.start, r.end, r.p, salt))
    return out


def lost_on_link(rules: Received, t: int, j: int, l: int) -> bool:
    """Whether the iterate xbar_{j,l}(t) (of step t - 1) is lost on a link with these losses."""
    return any(a <= t - 1 and (b is None or t - 1 < b) and loss.is_lost(salt_, p, "est", t, j, l)
               for a, b, p, salt_ in rules)


class LinkFaults:
    """The network each step has under a fault schedule: the graph its cuts left (one consensus matrix for every
    run), and in each round the iterates its losses let through (one per run, once bound to the runs)."""

    def __init__(self, sc: Scenario, faults: Sequence[Fault]) -> None:
        self.adjacency = np.asarray(sc.adjacency, dtype=float)
        self.alpha = sc.alpha
        self.kills = kills_of(faults)
        for k, f in enumerate(faults):
            refused = _refusal(f, sc, self.kills)
            if refused:
                raise FaultError(f"faults[{k}].action: {refused}")
        self.events = [f for f in sorted(faults, key=lambda f: f.tick)
                       if f.action in LINK_KINDS or is_link_loss(f) or f.action == "kill"]
        self.intervals = scripted_cuts(faults, self.adjacency)
        self.losses = loss_schedule(faults)
        self._nominal = consensus_matrix(laplacian(self.adjacency), self.alpha)
        self._cache: dict[frozenset[Edge], np.ndarray] = {}
        self._graphs: dict[frozenset[Edge], np.ndarray] = {}
        self.bind(0, [0])

    @property
    def any(self) -> bool:
        return bool(self.intervals or self.losses or self.kills)

    def dead(self, t: int) -> list[int]:
        """The sensors killed for good that do not compute step t (killed at or before tick t)."""
        return [i for i, k in self.kills.items() if k <= t]

    @property
    def lossy(self) -> bool:
        return bool(self.losses)

    def bind(self, seed: int, runs: Sequence[int]) -> LinkFaults:
        """Draw the losses for these Monte Carlo runs of this seed (received() has one row per run)."""
        n = len(self.adjacency)
        self.runs = list(runs)
        self._salt_in = np.array([[loss.salt(seed, r, f"sensor/{i + 1}", "in") for i in range(n)] for r in runs],
                                 dtype=np.uint64).reshape(len(self.runs), n)
        self._step_received: tuple = (None, [])
        return self

    def cut_at(self, t: int) -> frozenset[Edge]:
        """The edges cut in step t."""
        return frozenset(e for e, steps in self.intervals.items() if is_cut(steps, t))

    def graph(self, t: int) -> np.ndarray:
        """The adjacency of the graph step t has (its cuts removed)."""
        cut = self.cut_at(t)
        if not cut:
            return self.adjacency
        if cut not in self._graphs:
            adj = self.adjacency.copy()
            for i, j in cut:
                adj[i, j] = adj[j, i] = 0.0
            self._graphs[cut] = adj
        return self._graphs[cut]

    def mixing(self, t: int) -> np.ndarray:
        """I - alpha L of the graph step t has."""
        cut = self.cut_at(t)
        if not cut:
            return self._nominal
        if cut not in self._cache:
            self._cache[cut] = consensus_matrix(laplacian(self.graph(t)), self.alpha)
        return self._cache[cut]

    def received(self, t: int, l: int) -> np.ndarray:
        """(runs, N, N): [r, i, j] = 1 where sensor i receives neighbour j's iterate xbar_{j,l}(t+1) in round l of
        step t of run r: an edge of step t's graph whose iterate its losses did not lose (I27)."""
        adj = self.graph(t)
        out = np.broadcast_to(adj, (len(self.runs), *adj.shape)).copy()
        rules = [r for r in self.losses if r.covers(t)]
        if rules:
            snd = np.array([r.sender for r in rules])
            rcv = np.array([r.receiver for r in rules])
            p = np.array([r.p for r in rules])
            lost = loss.draw(self._salt_in[:, rcv], "est", t + 1, snd[None, :] + 1, l) < p   # (ids as on the bus)
            out[:, rcv, snd] *= ~lost
        return out

    def summed(self, t: int, i: int, neighbours: Sequence[int], rounds: int,
               run: int = 0) -> tuple[tuple[int, ...], ...]:
        """The neighbours sensor i sums in each of the rounds of step t of the run-th bound run
        (model/realised.Step's view of the same network)."""
        if not self.lossy:
            cut = self.cut_at(t)
            return (tuple(j for j in neighbours if _edge(i, j) not in cut),) * rounds
        if self._step_received[0] != (t, rounds):   # (asked for every sensor of a step in turn)
            self._step_received = ((t, rounds), [self.received(t, l) for l in range(rounds)])
        got = self._step_received[1]
        return tuple(tuple(j for j in neighbours if got[l][run, i, j]) for l in range(rounds))


def _refusal(f: Fault, sc: Scenario, kills: dict[int, int]) -> str | None:
    """Why the engine does not apply this fault (None: it does, or it only costs time)."""
    if f.action == "kill" and f.node.startswith("sensor/"):
        i = sensor_index(f.node)
        if i not in kills:
            return f"kill {f.node} followed by its restart is not applied by the engine yet (a rejoin)"
        if i in {int(s) for s in sc.schedule}:
            return f"kill {f.node}: the schedule names it (s(t) of a stage), and the center's failover is not in " \
                   "the engine yet"
        alive = [j for j in range(sc.n_sensors) if j not in kills]
        if not is_connected(np.asarray(sc.adjacency)[np.ix_(alive, alive)]):
            return f"kill {f.node}: the sensors killed leave the graph in parts, and the center would read " \
                   "another part (I22), which the engine does not model"
        return None
    if f.action in LINK_KINDS:
        if f.action == "cut" or f.node.startswith("sensor/"):
            return None
        return f"heal {f.node}: the engine heals only sensors' links (a delay of {f.node} only costs time)"
    if f.action in TIMING_ONLY or (f.action == "delay" and f.loss == 0) or is_link_loss(f):
        return None
    what = f"{f.action} of {f.node} with loss" if f.action == "delay" else f"{f.action} {f.node}"
    return f"{what} is not applied by the engine yet (only link cuts, heals, a link's loss, delay A --to B, and " \
           "kills of sensors for good): run it with `tasknet up`"
