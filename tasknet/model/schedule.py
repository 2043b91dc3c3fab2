"""The schedules of scripted faults by step, as the engine applies them and as a cluster's sensors are given them.

One place for when a scripted fault acts (I26, I27, I29; model/engine_faults.py says what each does):

    cuts       edge -> the [from, to) steps it is cut in (`cut A B` to `heal A B` or `heal A`), and the edges of
               a sensor killed for good from its kill on          cuts = "1-2:20:60,3-4:30:"
    losses     a link's loss p over [from, to) steps (`delay A --to B ... loss p` until a later delay of the
               link, a cut or heal of it, a heal of either end)    losses = "1>2:0.5:20:80"
    kills      a sensor killed for good -> its tick (a kill with no later restart)   kills = "3:40"
    outages    a sensor killed and restarted -> (kill tick, restart tick): down from the kill's step, seeded
               at the restart's tick from its neighbours (I32)              outages = "3:40:70"
    own losses a node's outgoing loss p over [from, to) steps (`delay NODE ... loss p` until a later delay of the
               node or its heal; a sensor's iterates and finals, the plant's y(t), the center's u(t))
                                                                   own_losses = "plant:0.2:10:,sensor/3:0.5:20:80"

Together they are the run's fault plan (model/plan.py: plan.json in the run folder, read by every node);
format_* writes each part's text, parse_* reads it back, a ValueError naming the part that is malformed;
cuts_of, losses_into and kills are what one sensor applies.  Pure, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tasknet.model import loss
from tasknet.model.faults import Fault
from tasknet.model.graph import is_connected
from tasknet.model.kinds.fields import sensor_index
from tasknet.model.kinds.hosts import partition_outages, partitioned_hosts
from tasknet.model.kinds.process import kills_of, outages_of

LINK_KINDS = ("cut", "heal")


Edge = tuple[int, int]            # (i, j), i < j, 0-based
Steps = list[tuple[int, int | None]]   # [from, to) step intervals; to None: to the end of the run


def edge_of(i: int, j: int) -> Edge:
    """The edge between sensors i and j, as the schedules key it."""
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
            edge = edge_of(i, sensor_index(f.peer))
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


def scripted_outages(faults: Sequence[Fault], scheduled: set[int], adjacency: np.ndarray, exact: bool = True,
                     where: dict[str, str] | None = None) -> tuple[dict[int, tuple[int, int]], set[int]]:
    """The outages a cluster applies at their exact steps, and which idle meanwhile: what the engine applies too --
    a sensor's, or a partitioned host's sensors' together, if none is named by the schedule (`scheduled`, 0-based:
    the center's failover back to one is not scripted), the host holds neither the plant nor the center, and the
    outage, with the kills for good and the outages kept before, leaves the graph in one part (else it stays live:
    a SIGKILL, a SIGSTOP, a partition by wall time) -- and none unless `exact`."""
    paused: set[int] = set()
    outages = outages_of(faults, paused, where) if exact else {}
    partitioned = partition_outages(faults, where)
    units = [[i] for i in sorted(outages) if i not in partitioned]
    for host in partitioned_hosts(faults):
        on = [n for n, h in (where or {}).items() if h == host]
        if "plant" not in on and "center" not in on:
            units.append(sorted(sensor_index(n) for n in on if n.startswith("sensor/")
                                and sensor_index(n) in partitioned and sensor_index(n) in outages))
    adjacency, kept, gone = np.asarray(adjacency), {}, set(kills_of(faults))
    for unit in units:
        alive = [j for j in range(len(adjacency)) if j not in gone | set(kept) | set(unit)]
        if unit and not set(unit) & scheduled and is_connected(adjacency[np.ix_(alive, alive)]):
            kept.update({i: outages[i] for i in unit})
    return kept, paused & kept.keys()


def scripted_cuts(faults: Sequence[Fault], adjacency: np.ndarray,
                  outages: dict[int, tuple[int, int]] | None = None) -> dict[Edge, Steps]:
    """The steps each edge is cut in: the scripted cuts and heals, every edge of a sensor killed for good from
    its kill on (no heal brings those back), and of a sensor in `outages` (outages_of: the ones applied at their
    steps) while it is down."""
    out = {edge: list(steps) for edge, steps in cut_intervals(faults).items()}
    down = [(i, (k, None)) for i, k in kills_of(faults).items()] + list((outages or {}).items())
    for i, interval in down:
        for j in np.flatnonzero(np.asarray(adjacency)[i]):
            out.setdefault(edge_of(i, int(j)), []).append(interval)
    return out


def format_outages(outages: dict[int, tuple[int, int]], paused: set[int] = frozenset()) -> str:
    """`j:k:r,...` (1-based sensor, the tick it goes down, the tick it comes back; `j:k:r:pause` for a pause): what
    each sensor reads them from."""
    return ",".join(f"{i + 1}:{k}:{r}" + (":pause" if i in paused else "") for i, (k, r) in sorted(outages.items()))


def parse_outages(spec: str, paused: set[int] | None = None) -> dict[int, tuple[int, int]]:
    """format_outages' text back: sensor (0-based) -> (down, back), the pauses' sensors into `paused`; ValueError
    naming the part that is not `j:k:r` or `j:k:r:pause`."""
    out: dict[int, tuple[int, int]] = {}
    for part in filter(None, spec.split(",")):
        fields = part.split(":")
        pause = len(fields) == 4 and fields[3] == "pause"
        try:
            j, k, r = (int(v) for v in fields[:3] if len(fields) == 3 or pause)
        except ValueError:
            raise ValueError(f"{part!r} is not j:k:r") from None
        if j < 1 or k < 0 or r <= k or j - 1 in out:
            raise ValueError(f"{part!r} is not j:k:r")
        out[j - 1] = (k, r)
        if pause and paused is not None:
            paused.add(j - 1)
    return out


def format_kills(kills: dict[int, int]) -> str:
    """`j:k,...` (1-based sensor, the tick it is killed at): what each sensor reads its own stop from."""
    return ",".join(f"{i + 1}:{k}" for i, k in sorted(kills.items()))


def parse_kills(spec: str) -> dict[int, int]:
    """format_kills' text back: sensor (0-based) -> tick; ValueError naming the part that is not `j:k`."""
    out: dict[int, int] = {}
    for part in filter(None, spec.split(",")):
        try:
            j, k = (int(v) for v in part.split(":"))
        except ValueError:
            raise ValueError(f"{part!r} is not j:k") from None
        if j < 1 or k < 0 or j - 1 in out:
            raise ValueError(f"{part!r} is not j:k")
        out[j - 1] = k
    return out


def in_steps(start: int, end: int | None, step: int) -> bool:
    """Whether step is in [start, end) (end None: to the end of the run): when every scripted fault acts."""
    return start <= step and (end is None or step < end)


def is_cut(steps: Steps, step: int) -> bool:
    return any(in_steps(a, b, step) for a, b in steps)


def computes(kills: dict[int, int], outages: dict[int, tuple[int, int]], j: int, step: int) -> bool:
    """Whether sensor j computes this step by the script (kills_of, outages_of; j as they key it): not killed for
    good at or before it (I29), not down between an outage's tick k and its return r (I32: step r - 1 is seeded,
    not computed)."""
    k, down = kills.get(j), outages.get(j)
    return (k is None or step < k) and (down is None or not in_steps(down[0], down[1], step))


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
        out.setdefault(edge_of(i, j), []).append((start, end))
    return out


def cuts_of(intervals: dict[Edge, Steps], i: int, without: tuple[int, int] | None = None) -> dict[int, Steps]:
    """Sensor i's (0-based) cut neighbours, 1-based as the bus names them, with the steps of each cut (without: an
    interval left out, a restarted sensor's own outage, I32)."""
    out = {(b if a == i else a) + 1: [s for s in steps if s != without]
           for (a, b), steps in intervals.items() if i in (a, b)}
    return {j: steps for j, steps in out.items() if steps}


class _Steps:
    """A scripted fault acting over the steps [start, end) (end None: to the end of the run)."""

    start: int
    end: int | None

    def covers(self, step: int) -> bool:
        return in_steps(self.start, self.end, step)


@dataclass(frozen=True)
class LinkLoss(_Steps):
    """A scripted loss of the consensus iterates on the link sender -> receiver (I27), 0-based, over steps
    [start, end)."""

    sender: int
    receiver: int
    p: float
    start: int
    end: int | None        # None: to the end of the run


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
    return any(in_steps(a, b, t - 1) and loss.is_lost(salt_, p, "est", t, j, l) for a, b, p, salt_ in rules)


@dataclass(frozen=True)
class OwnLoss(_Steps):
    """A scripted loss of what a node sends (I30): `node` ("sensor/<j>", "plant" or "center") loses each of its
    messages of the emulated network with probability p over steps [start, end) -- a sensor its consensus
    iterates and its final estimates, the plant y_i(t) (with the tick(t) riding on it), the center u(t)."""

    node: str
    p: float
    start: int
    end: int | None        # None: to the end of the run


OWN_LOSS_NODES = ("plant", "center")   # ... and every sensor


def is_own_loss(f: Fault) -> bool:
    """A lossy delay of everything a node sends (delay NODE ... loss p, no --to)."""
    return f.action == "delay" and f.loss > 0 and not f.peer


def own_loss_schedule(faults: Sequence[Fault]) -> list[OwnLoss]:
    """The nodes' own losses of a faults list, each from its delay's tick until a later delay of the same node
    (its loss replaced, or gone) or a heal of the node (a heal of one of its links leaves it)."""
    open_at: dict[str, tuple[int, float]] = {}
    out: list[OwnLoss] = []
    for f in sorted(faults, key=lambda f: f.tick):
        if f.peer or f.action not in ("delay", "heal"):
            continue
        if f.node in open_at:
            start, p = open_at.pop(f.node)
            if f.tick > start:
                out.append(OwnLoss(f.node, p, start, f.tick))
        if is_own_loss(f):
            open_at[f.node] = (f.tick, f.loss)
    out += [OwnLoss(node, p, start, None) for node, (start, p) in open_at.items()]
    return sorted(out, key=lambda r: (r.start, r.node))


def format_own_losses(rules: Sequence[OwnLoss]) -> str:
    """The own losses as the launcher passes them to every node: `node:p:from:to,...` (to empty: the end)."""
    return ",".join(f"{r.node}:{r.p!r}:{r.start}:{'' if r.end is None else r.end}" for r in rules)


def parse_own_losses(spec: str) -> list[OwnLoss]:
    """format_own_losses' text back; ValueError naming the part that is not `node:p:from:to`."""
    out = []
    for part in filter(None, spec.split(",")):
        try:
            node, p, a, b = part.split(":")
            rule = OwnLoss(node, float(p), int(a), int(b) if b else None)
        except ValueError:
            raise ValueError(f"{part!r} is not node:p:from:to") from None
        kind, _, num = node.partition("/")
        named = node in OWN_LOSS_NODES or (kind == "sensor" and num.isascii() and num.isdigit() and int(num) >= 1)
        if not named or not 0 < rule.p <= 1 or rule.start < 0 or (rule.end is not None and rule.end <= rule.start):
            raise ValueError(f"{part!r} is not node:p:from:to")
        out.append(rule)
    return out


def message_step(kind: str, t: int) -> int:
    """The step a message of the emulated network belongs to: an iterate xbar(t) to step t - 1 (it computes
    xhat(t)), y(t) and u(t) to step t."""
    return t - 1 if kind == "est" else t


Sent = list[tuple[int, int | None, float]]   # (start, end, p) of the losses of what one node sends


def own_losses_of(rules: Sequence[OwnLoss], node: str) -> Sent:
    """The losses of what `node` sends."""
    return [(r.start, r.end, r.p) for r in rules if r.node == node]


def lost_as_sent(rules: Sent, salt_: int, kind: str, t: int, i: int | None = None, l: int | None = None) -> bool:
    """Whether the message (kind, t, i, l) is lost by its sender's own scripted losses (salt: the sender's)."""
    step = message_step(kind, t)
    return any(in_steps(a, b, step) and loss.is_lost(salt_, p, kind, t, i, l) for a, b, p in rules)
