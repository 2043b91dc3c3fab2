"""What reaches each role in the engine's runs under a node's own loss (I30) or the kill of a scheduled sensor (I31):
what each run's center reads, each sensor steps on and the plant applies.

A scripted `delay NODE ... loss p` (no --to) loses what NODE sends, message by message by identity (model/loss.py,
the sender's salt), from its tick's step until a later delay of NODE or its heal (model/schedule.own_loss_schedule):

    sensor j   its iterates xbar_{j,l}(t+1) (every neighbour misses the same one: LinkFaults.received) and its final
               xhat_j(t+1) to the center;
    plant      y_i(t) to sensor i, with the tick(t) riding on it: sensor i predicts without correction and steps on
               the last decision it has (agents/process.py);
    center     u(t): the plant holds the u it applied last, and relays the decision that came with it
               (plant/process.py).

A scripted kill for good of a sensor the schedule names (I29, I31) leaves s(t) without finals from its tick on.

What a lock-step cluster does then, and so the engine (run by run, vectorised):

    the center at tick t reads s(t)'s final if it came; else, if s(t) is alive (its final lost, or never sent: it
    did not know it was s(t)), the backup's -- s_next of the decision it sent with u(t-1) -- for this tick, if
    that came; else it predicts open loop from its own xhat_s(t-1) through its u(t-1) (center/failover.py,
    center/late.py, I23).  If s(t) was killed, the backup's final makes the backup s(t) for the rest of the stage
    from t; without it the center predicts open loop and reads the sensor model/failover.backup_sensor picks from
    t + 1 (I22);
    a sensor sends its final of tick t+1 in step t if the decision it has names it s or s_next, if its tick(t) was
    lost (it guesses), or as the pace's beacon (model/pace.beacon_at);
    the decision valid at t+1 goes with u(t): eta and t_eta after Algorithm 1's tick t, s(t+1), and s_next: the
    next stage's sensor, or where that is s(t+1) or killed, the backup model/failover.backup_sensor picks.

Pure numpy, no I/O.
"""

from __future__ import annotations

import numpy as np

from tasknet.model.engine_faults import LinkFaults
from tasknet.model.failover import backup_sensor, hop_matrix
from tasknet.model.law import CenterLaw, open_loop
from tasknet.model.pace import beacon_at
from tasknet.model.realised import CHAIN
from tasknet.model.system import Scenario

ETA, T_ETA, S, S_NEXT = range(4)   # a decision's fields, as the sensors' tick(t) carries them (0-based sensors)


class Delivery:
    """The per-run state what reaches each role leaves: each sensor's last decision, the plant's held u and the
    decision it relays, the center's backup and its last estimate; and run 0's deviations, for its realised
    network."""

    def __init__(self, sc: Scenario, faults: LinkFaults, law: CenterLaw) -> None:
        self.sc, self.faults, self.law = sc, faults, law
        runs = len(faults.runs)
        self.rows = np.arange(runs)
        self.hops = hop_matrix(sc.adjacency)
        self._backups: dict[frozenset[int], np.ndarray] = {}
        first = self.decision(0)
        self.plant_decision = first                                        # (R, 4): relayed with y(t)
        self.known = np.repeat(first[:, None, :], sc.n_sensors, axis=1)    # (R, N, 4): each sensor's last
        self.backup = first[:, S_NEXT]                                     # the center's, for the tick under way
        self.sends_final = self._sends(1, np.zeros((runs, sc.n_sensors), dtype=bool), 0)   # finals of tick 1
        self.held = np.zeros((runs, sc.p))      # the u the plant applied last ...
        self.held_at = np.zeros(runs, dtype=int)   # ... and its tick
        self.xhat_s = np.broadcast_to(sc.initial_estimate, (runs, sc.n)).copy()
        self.u_prev = np.zeros((runs, sc.p))
        self.newest = np.zeros(runs, dtype=int)   # the tick the center's estimate rests on
        self._deferred: dict[int, int] = {}       # run -> s(t) of a tick whose failover reads another from t + 1
        self.first: dict[str, list] = {"src": [], "u_applied": [], "u_from": [], "y_used": [], "tick": []}   # run 0

    # -- the decision sent with u(t) ---------------------------------------------------------------------------
    def decision(self, t: int) -> np.ndarray:
        """(R, 4): {eta, t_eta, s, s_next} sent with u(t), valid at t + 1 (center/failover.Failover.decision)."""
        law, sc = self.law, self.sc
        eta, s = law.state.eta, law.sensor()
        nxt = sc.schedule[np.minimum(eta + 1, sc.n_stages - 1)].astype(int)
        dead = self.faults.dead(t)
        other = (nxt == s) | np.isin(nxt, dead)
        if other.any():
            table = self._backup_table(frozenset(dead))
            nxt = np.where(other, table[np.minimum(eta, sc.n_stages), s], nxt)
        return np.stack([eta, law.state.t_eta, s, nxt], axis=1)

    def _backup_table(self, dead: frozenset[int]) -> np.ndarray:
        """[eta, s]: who stands by for s in stage eta with these sensors killed (s itself if nobody can)."""
        if dead not in self._backups:
            sc = self.sc
            live = set(range(sc.n_sensors)) - dead
            table = np.zeros((sc.n_stages + 1, sc.n_sensors), dtype=int)
            for eta in range(sc.n_stages + 1):
                for s in range(sc.n_sensors):
                    other = backup_sensor(sc, eta, s, live, self.hops)
                    table[eta, s] = s if other is None else other
            self._backups[dead] = table
        return self._backups[dead]

    # -- the center's estimate ---------------------------------------------------------------------------------
    def center_reads(self, t: int, xhat: np.ndarray, s: np.ndarray) -> np.ndarray:
        """xhat_s(t) as each run's center has it: s(t)'s final, else the backup's, else open loop (I23); a killed
        s(t) is failed over from (I31)."""
        if t == 0:
            self.first["src"].append((int(s[0]), 0))
            return xhat[self.rows, s]
        lost = self.faults.final_lost(t)
        came = self.sends_final if lost is None else self.sends_final & ~lost
        b = self.backup
        from_s = came[self.rows, s]
        from_b = ~from_s & (b != s) & came[self.rows, b]
        gone = np.isin(s, self.faults.dead(t - 1)) & ~from_s
        if gone.any():
            self._fail_over(t, gone, from_b, b)
        predicted = open_loop(self.xhat_s, [self.u_prev], self.sc.A, self.sc.B)
        xhat_s = np.where(from_s[:, None], xhat[self.rows, s], np.where(from_b[:, None], xhat[self.rows, b], predicted))
        read = from_s | from_b
        self.newest = np.where(read, t, self.newest)
        self.first["src"].append((int(s[0]) if from_s[0] else int(b[0]) if from_b[0] else CHAIN, int(self.newest[0])))
        self.xhat_s = xhat_s
        return xhat_s

    def _fail_over(self, t: int, gone: np.ndarray, from_b: np.ndarray, b: np.ndarray) -> None:
        """s(t) killed: the backup whose final came is s(t) from t; else the one backup_sensor picks, from t + 1
        (center/failover.Failover._fail_over)."""
        law = self.law
        taken = gone & from_b
        if taken.any():
            law.reassign(b, t, runs=taken)
        dead = self.faults.dead(t - 1)
        live = set(range(self.sc.n_sensors)) - set(dead)
        s, eta = law.sensor(), law.state.eta
        self._deferred = {}
        for run in np.flatnonzero(gone & ~from_b):
            nxt = backup_sensor(self.sc, int(eta[run]), int(s[run]), live)
            if nxt is not None:
                self._deferred[int(run)] = int(s[run])
                law.reassign(nxt, t + 1, runs=[run])

    def recorded_s(self, s: np.ndarray) -> np.ndarray:
        """s(t) per run as a tick's row has it (the law's, after the tick): the gone sensor where the failover
        reads another only from t + 1, as the cluster's center records it (center/failover.Failover._fail_over)."""
        if not self._deferred:
            return s
        out = s.copy()
        for run, gone in self._deferred.items():
            out[run] = gone
        self._deferred = {}
        return out

    # -- what the sensors step on ------------------------------------------------------------------------------
    def sensor_inputs(self, t: int) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(y_used (R, N) or None: every y(t) came; r_i(t) (R, N, n) and u_{r,i}(t) (R, N, p) on each sensor's
        decision), and the finals each will send in step t noted."""
        y_lost = self.faults.y_lost(t)
        got = np.ones(self.known.shape[:2], dtype=bool) if y_lost is None else ~y_lost
        self.known = np.where(got[..., None], self.plant_decision[:, None, :], self.known)
        self.sends_final = self._sends(t + 1, ~got, t)
        t_eta = self.known[..., T_ETA]
        for kind, rules in self.faults.kind_parts:   # (model/kinds/: a slow clock steps on a later t_eta)
            t_eta = kind.decisions(rules, t, t_eta)
        r, u_r = self.law.table.lookup(self.known[..., ETA], t, t_eta)
        self.first["y_used"].append(got[0].copy())
        self.first["tick"].append(np.stack([self.known[0, :, ETA], t_eta[0]], axis=1))
        return (None if y_lost is None else got), r, u_r

    def _sends(self, t1: int, guessing: np.ndarray, t: int) -> np.ndarray:
        """(R, N): who sends its final of tick t1 in step t1 - 1 (agents/process.Sensor.step, may_be_s)."""
        ids = np.arange(self.sc.n_sensors)
        named = (self.known[..., S] == ids) | (self.known[..., S_NEXT] == ids)
        out = guessing | named | beacon_at(ids + 1, t1)
        dead = self.faults.dead(t)
        if dead:
            out[:, dead] = False
        return out

    # -- what the plant applies, and what it relays ---------------------------------------------------------------
    def applied(self, t: int, u: np.ndarray) -> np.ndarray:
        """u(t) where it came, else the u the plant held; the decision sent with it, where it came, is relayed with
        y(t+1).  Call after the law's tick t."""
        lost = self.faults.u_lost(t)
        came = np.ones(len(u), dtype=bool) if lost is None else ~lost | self.law.complete   # (the last u is never lost)
        sent = self.decision(t)
        self.held = np.where(came[:, None], u, self.held)
        self.held_at = np.where(came, t, self.held_at)
        self.plant_decision = np.where(came[:, None], sent, self.plant_decision)
        self.backup = sent[:, S_NEXT]
        self.u_prev = u
        self.first["u_applied"].append(self.held[0].copy())
        self.first["u_from"].append(int(self.held_at[0]))
        return self.held.copy()
