"""The schedules of scripted faults by step, as the engine applies them and as a cluster's sensors are given them.

One place for when a scripted fault acts (I26, I27, I29; model/engine_faults.py says what each does):

    cuts       edge -> the [from, to) steps it is cut in (`cut A B` to `heal A B` or `heal A`), and the edges of
               a sensor killed for good from its kill on          --link-cuts 1-2:20:60,3-4:30:
    losses     a link's loss p over [from, to) steps (`delay A --to B ... loss p` until a later delay of the
               link, a cut or heal of it, a heal of either end)    --link-losses 1>2:0.5:20:80
    kills      a sensor killed for good -> its tick (a kill with no later restart)   --kills 3:40

format_* writes what the launcher passes each sensor; parse_* reads it back, a ValueError naming the part that
is malformed; cuts_of, losses_into and kills are what one sensor applies.  Pure, no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tasknet.model import loss
from tasknet.model.faults import Fault

LINK_KINDS = ("cut", "heal")


Edge = tuple[int, int]            # (i, j), i < j, 0-based
Steps = list[tuple[int, int | None]]   # [from, to) step intervals; to None: to the end of the run


def sensor_index(node: str) -> int:
    """0-based index of "sensor/<i>"."""
    return int(node.split("/", 1)[1]) - 1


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
            out.setdefault(edge_of(i, int(j)), []).append((k, None))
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
        out.setdefault(edge_of(i, j), []).append((start, end))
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
