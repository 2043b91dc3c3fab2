"""Faults in the engine: a faults file's link faults applied at exact ticks, vectorised over the runs.

Interpretation I26 (docs/interpretations.md): a link fault scripted for tick k acts on step k of Algorithm 2,
xhat(k) -> xhat(k+1), and on every later step until it is healed.  A cut of the link between sensors i and j
means neither sums the other's iterates in any round of those steps (line 6 of Algorithm 2 over the graph
without the edge); a heal at tick h restores the edge from step h on.  Every run of a Monte Carlo batch has the
same faults, so a step's consensus is one matrix for all of them: I - alpha L(G_k), the Laplacian of the graph
the step had.

The same steps are what a cluster's sensors apply: the launcher gives each the schedule of the run's scripted
cuts (the run's fault plan, model/plan.py), and a sensor drops a neighbour's iterates of a cut step and does
not wait for them (agents/inbox.py), whenever they arrive, so a lock-step cluster run with scripted cuts equals
the engine's.  Cuts given live (`tasknet cut`) act when their message arrives instead.

A link's loss (I27): `delay sensor/j --to sensor/i ... loss p` loses consensus iterates on the link j -> i;
which ones is decided by the message's identity, the receiver and the run (model/loss.py), so every Monte Carlo
run loses its own and a cluster run of the same seed and run loses the same.  A lost iterate is left out of the
round's sum, as a null message is in lock-step: the round's matrix is I - alpha L of the iterates that arrived,
one per run.  The loss acts from the delay's step until a later delay of the same link, a cut or heal of the
link or a heal of either sensor; its added latency only costs time.  The cluster's sensors apply the same
schedule to what they receive (the plan's losses, agents/inbox.py).

A kill for good (I29): `kill sensor/j` at tick k with no later restart of j: j runs its steps before k and no
other; from step k no neighbour sums its iterates, as if its links were cut for good, and its estimate is not
recorded after xhat_j(k).  The cluster's sensor j stops itself once step k - 1 is done and its neighbours have
moved on (the plan's kills), and they leave it out from step k (its edges are in the plan's cuts), so a lock-step run
equals the engine.  The engine refuses a kill of a sensor the schedule names (the center's failover is not
modelled) and one that splits the graph (the center would read another part, I22).

A node's own loss (I30): `delay NODE ... loss p` without --to loses what NODE sends, by the messages' identity and
NODE's salt: a sensor's iterates (every neighbour misses the same one, here in received()) and its finals to the
center (final_lost), the plant's y(t) with the tick(t) on it (y_lost), the center's u(t) (u_lost); what the center,
the sensors and the plant do then is model/engine_delivery.py.  Every role is given the schedule (the plan's own losses)
and loses the same messages at the same steps (bus/impair.py).

A sensor's outage by script (I32): a kill and its restart, a pause (no for_s) and its resume, or a partition of its
host and the host's reconnect (I33, given the placement): it computes no step from the outage's tick k to r - 2 and
is seeded in step r - 1 with the mean of the round-0 iterates it receives (seeds()); dead() and rejoining() say
when.  The cluster's sensors are given the same outages (the plan's) and rejoin at exactly r.

What only costs time in lock-step is accepted as nothing to apply: a delay without loss (lock-step waits for
every message) and a freeze (within the grace it only costs time; the cluster shows it equal to the engine,
tests/test_whole_system.py), and so does a pause of the plant or the center (no tick passes meanwhile).  Every other
kind is refused in one line for now: a sensor's pause by wall time and kills of the plant or the center change who
steps in ways the engine does not model yet.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from tasknet.model import loss
from tasknet.model.faults import Fault, FaultError, paused_for_good
from tasknet.model.graph import consensus_matrix, is_connected, laplacian
from tasknet.model.kinds import KINDS, PLANNED
from tasknet.model.kinds.fields import sensor_index
from tasknet.model.kinds.process import kills_of, outages_of
from tasknet.model.schedule import (
    LINK_KINDS,
    Edge,
    computes,
    edge_of,
    is_cut,
    is_link_loss,
    is_own_loss,
    loss_schedule,
    own_loss_schedule,
    scripted_cuts,
)
from tasknet.model.system import Scenario


class LinkFaults:
    """The network each step has under a fault schedule: the graph its cuts left (one consensus matrix for every
    run), and in each round the iterates its losses let through (one per run, once bound to the runs)."""

    def __init__(self, sc: Scenario, faults: Sequence[Fault], where: dict[str, str] | None = None) -> None:
        """where: node -> emulated host (`--hosts`), for partitions (I33)."""
        self.adjacency = np.asarray(sc.adjacency, dtype=float)
        self.alpha = sc.alpha
        self.rounds = sc.L   # (a final is round L's iterate)
        self.kills = kills_of(faults)
        # killed and restarted, paused and resumed, partitioned and reconnected: (down, back) ticks (I32, I33)
        self.outages = outages_of(faults, None, where)
        self.scheduled = {int(s) for s in sc.schedule}
        for k, f in enumerate(faults):
            refused = _host_refusal(f, sc, faults, where) if f.host else \
                _refusal(f, sc, self.kills, self.outages, faults)
            if refused:
                raise FaultError(f"faults[{k}].action: {refused}")
        self.events = [f for f in sorted(faults, key=lambda f: f.tick) if not _timing_only(f)]   # (what it applies)
        self.intervals = scripted_cuts(faults, self.adjacency, self.outages)
        self._others = scripted_cuts(faults, self.adjacency)   # (what a rejoiner's seeds cross)
        self.losses = loss_schedule(faults)
        self.own = own_loss_schedule(faults)   # a node's own loss (I30; model/engine_delivery.py what it changes)
        self._own_sensors = [(sensor_index(r.node), r) for r in self.own if r.node.startswith("sensor/")]
        # the kinds of model/kinds/ with their rules: what each sensor steps on (model/engine_delivery.py)
        self.kind_parts = tuple((kind, rules) for kind in PLANNED.values() if (rules := kind.schedule(faults)))
        self._nominal = consensus_matrix(laplacian(self.adjacency), self.alpha)
        self._cache: dict[frozenset[Edge], np.ndarray] = {}
        self._graphs: dict[frozenset[Edge], np.ndarray] = {}
        self._salts(0, [0])

    @property
    def any(self) -> bool:
        return bool(self.intervals or self.losses or self.kills or self.own or self.outages or self.kind_parts)

    def dead(self, t: int) -> list[int]:
        """The sensors that do not compute step t: killed for good at or before tick t, or down between a kill and
        its restart (I32: the restart's tick r seeds xhat(r) in step r - 1, computed again from step r)."""
        return [i for i in sorted({*self.kills, *self.outages}) if not computes(self.kills, self.outages, i, t)]

    def rejoining(self, t: int) -> list[int]:
        """The sensors seeded in step t: restarted at tick t + 1 (I32)."""
        return [i for i, (_, r) in self.outages.items() if r == t + 1]

    @property
    def per_run(self) -> bool:
        """Whether a step's rounds differ from run to run or need each round's iterates (losses, rejoins)."""
        return self.lossy or bool(self.outages)

    @property
    def delivery(self) -> bool:
        """Whether what reaches the center, the sensors or the plant differs from run to run or from the nominal: a
        node's own loss (I30), a kill of a sensor the schedule names (I31; model/engine_delivery.py), a kind of
        model/kinds/ (what a sensor steps on)."""
        return bool(self.own or self.kind_parts) or any(i in self.scheduled for i in self.kills)

    @property
    def lossy(self) -> bool:
        return bool(self.losses or self.own)

    def bind(self, seed: int, runs: Sequence[int]) -> LinkFaults:
        """These faults with their losses drawn for these Monte Carlo runs of this seed (received() has one row
        per run); the schedules and the graphs' caches are shared, this one is left as it was."""
        bound = copy.copy(self)
        bound._salts(seed, runs)
        return bound

    def _salts(self, seed: int, runs: Sequence[int]) -> None:
        n = len(self.adjacency)
        self.runs = list(runs)
        self._salt_in = np.array([[loss.salt(seed, r, f"sensor/{i + 1}", "in") for i in range(n)] for r in runs],
                                 dtype=np.uint64).reshape(len(self.runs), n)
        self._step_received: tuple = (None, [])
        self._salt_out = {r.node: np.array([loss.salt(seed, run, r.node, "out") for run in runs], dtype=np.uint64)
                          for r in self.own}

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
        step t of run r: an edge of step t's graph whose iterate its losses did not lose (I27, I30)."""
        adj = self.graph(t)
        every = np.broadcast_to(adj, (len(self.runs), *adj.shape))
        if not any(r.covers(t) for r in self.losses) and not any(r.covers(t) for _, r in self._own_sensors):
            return every   # (read-only: a round no loss covers)
        return self._lose(every.copy(), t, l)

    def _lose(self, out: np.ndarray, t: int, l: int) -> np.ndarray:
        """out (runs, N, N) without the iterates of round l of step t that the losses lose."""
        rules = [r for r in self.losses if r.covers(t)]
        if rules:
            snd = np.array([r.sender for r in rules])
            rcv = np.array([r.receiver for r in rules])
            p = np.array([r.p for r in rules])
            lost = loss.draw(self._salt_in[:, rcv], "est", t + 1, snd[None, :] + 1, l) < p   # (ids as on the bus)
            out[:, rcv, snd] *= ~lost
        for j, r in self._own_sensors:   # (every neighbour misses the same iterate: the sender's salt)
            if r.covers(t):
                out[:, :, j] *= ~(loss.draw(self._salt_out[r.node], "est", t + 1, j + 1, l) < r.p)[:, None]
        return out

    def seeds(self, t: int, j: int) -> np.ndarray:
        """(runs, N): the neighbours whose round-0 iterates xbar_{i,0}(t+1) a sensor rejoining in step t receives
        (I32): those computing step t, over links no other fault cuts, the iterate not lost."""
        row = np.asarray(self.adjacency[j], dtype=float).copy()
        for i in np.flatnonzero(row):
            steps = self._others.get(edge_of(j, int(i)))
            if steps is not None and is_cut(steps, t):
                row[i] = 0.0
        row[self.dead(t)] = 0.0
        out = np.zeros((len(self.runs), *self.adjacency.shape))
        out[:, j] = row
        return self._lose(out, t, 0)[:, j] > 0

    def final_lost(self, t: int) -> np.ndarray | None:
        """(runs, N): True where sensor j's final xhat_j(t) to the center (round L of step t - 1) is lost by its own
        loss; None where no sensor's loss covers that step."""
        own = [(j, r) for j, r in self._own_sensors if r.covers(t - 1)]
        if not own:
            return None
        out = np.zeros((len(self.runs), len(self.adjacency)), dtype=bool)
        for j, r in own:
            out[:, j] = loss.draw(self._salt_out[r.node], "est", t, j + 1, self.rounds) < r.p
        return out

    def y_lost(self, t: int) -> np.ndarray | None:
        """(runs, N): True where y_i(t) (and the tick(t) on it) is lost by the plant's own loss; None: none is."""
        rule = self._own_rule("plant", t)
        if rule is None:
            return None
        ids = np.arange(1, len(self.adjacency) + 1, dtype=np.uint64)
        return loss.draw(self._salt_out["plant"][:, None], "y", t, ids[None, :], 0) < rule.p

    def u_lost(self, t: int) -> np.ndarray | None:
        """(runs,): True where u(t) is lost by the center's own loss; None: it is not."""
        rule = self._own_rule("center", t)
        return None if rule is None else loss.draw(self._salt_out["center"], "u", t, 0, 0) < rule.p

    def _own_rule(self, node: str, step: int):
        return next((r for r in self.own if r.node == node and r.covers(step)), None)

    def summed(self, t: int, i: int, neighbours: Sequence[int], rounds: int,
               run: int = 0) -> tuple[tuple[int, ...], ...]:
        """The neighbours sensor i sums in each of the rounds of step t of the run-th bound run
        (model/realised.Step's view of the same network)."""
        if not self.lossy:
            cut = self.cut_at(t)
            return (tuple(j for j in neighbours if edge_of(i, j) not in cut),) * rounds
        if self._step_received[0] != (t, rounds):   # (asked for every sensor of a step in turn)
            self._step_received = ((t, rounds), [self.received(t, l) for l in range(rounds)])
        got = self._step_received[1]
        return tuple(tuple(j for j in neighbours if got[l][run, i, j]) for l in range(rounds))


def _host_refusal(f: Fault, sc: Scenario, faults: Sequence[Fault], where: dict[str, str] | None) -> str | None:
    """Why the engine does not apply this partition or reconnect of a host (None: it does, I33)."""
    if where is None:
        return f"{f.action} {f.host}: the engine needs the run's hosts (--hosts N|FILE) to know whose links go down"
    on = [n for n, h in where.items() if h == f.host]
    if "plant" in on or "center" in on:
        return f"{f.action} {f.host}: it holds {' and '.join(n for n in on if n in ('plant', 'center'))}, " \
               "which the engine does not take out"
    sensors = {sensor_index(n) for n in on if n.startswith("sensor/")}
    if sensors & {int(s) for s in sc.schedule}:
        return f"{f.action} {f.host}: it holds a sensor the schedule names, and the center's failover back to it is " \
               "not in the engine yet"
    own = outages_of([g for g in faults if g.host == f.host], None, where)
    if not own:
        return f"{f.action} {f.host}: a partition is applied until its reconnect (none follows)"
    outages = outages_of(faults, None, where)
    if any(outages.get(i) != own.get(i) for i in sensors):
        return f"{f.action} {f.host}: its sensors have another outage (a kill, a pause) the engine would overlay"
    alive = [j for j in range(sc.n_sensors) if j not in sensors and j not in kills_of(faults)]
    if not is_connected(np.asarray(sc.adjacency)[np.ix_(alive, alive)]):
        return f"{f.action} {f.host}: the rest of the graph would be in parts, and the center would read another " \
               "part (I22)"
    return None


def _refusal(f: Fault, sc: Scenario, kills: dict[int, int], outages: dict[int, tuple[int, int]],
             faults: Sequence[Fault]) -> str | None:
    """Why the engine does not apply this fault (None: it does, or it only costs time)."""
    if paused_for_good(faults) == f:
        return f"pause {f.node} with no resume after it (nor for_s): no tick would pass from there, and the run " \
               "could not end"
    if _timing_only(f):
        return None
    if f.action in ("pause", "resume") and f.node.startswith("sensor/") and sensor_index(f.node) not in outages:
        return f"{f.action} {f.node} is not applied by the engine yet unless a pause (without for_s: that resumes by " \
               "wall time) is followed by a resume entry: run it with `tasknet up`"
    if f.action in ("kill", "restart", "pause", "resume") and f.node.startswith("sensor/"):
        i = sensor_index(f.node)
        if i not in kills and i not in outages:
            return f"restart {f.node} without a kill before it is not applied by the engine yet (a live restart)"
        if i in outages:
            if sum(1 for g in faults if g.node == f.node and g.action in ("kill", "restart", "pause", "resume")) > 2:
                return f"{f.action} {f.node}: the engine applies one kill and restart, or pause and resume, of a " \
                       "sensor (then live)"
            if i in {int(s) for s in sc.schedule}:
                return f"{f.action} {f.node}: the schedule names it, and the center's failover back to it is not in " \
                       "the engine yet"
            if f.action != "kill":
                return None
        alive = [j for j in range(sc.n_sensors) if j not in kills and j not in outages]
        if not is_connected(np.asarray(sc.adjacency)[np.ix_(alive, alive)]):
            return f"kill {f.node}: the sensors killed leave the graph in parts, and the center would read " \
                   "another part (I22), which the engine does not model"
        return None
    if f.action in LINK_KINDS or is_link_loss(f) or is_own_loss(f) or f.action in PLANNED:
        return None   # (a heal of the plant or the center ends its own loss; model/kinds/ are applied by their class)
    what = f"{f.action} of {f.node} with loss" if f.action == "delay" else f"{f.action} {f.node}"
    return f"{what} is not applied by the engine yet (only link cuts, heals, losses -- a link's, delay A --to B, or " \
           "a node's own, delay NODE -- and kills of sensors for good): run it with `tasknet up`"


def _timing_only(f: Fault) -> bool:
    """A fault that only costs time in lock-step: a freeze, a delay without loss, a pause of the plant or the center
    (no tick passes meanwhile)."""
    return KINDS[f.action].timing_only or (f.action == "delay" and f.loss == 0) or \
        (f.action in ("pause", "resume") and f.node in ("plant", "center"))
