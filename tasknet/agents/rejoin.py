"""A sensor's way back into a running cluster, and its records (agents/process.py's named parts).

    rejoin               a restart, or a sensor that fell behind: resynchronise on the newest tick with y, tick
                         and a neighbour's round-0 iterate, seeded with the mean of those iterates (or its own
                         prediction, or the initial estimate, when no neighbour is in sync)
    rejoin_as_scripted   a scripted restart or resume (I32, I33): at exactly its tick, seeded from the neighbours
                         the script says compute the step before
    Skips, Predictor     realtime catch-up: ticks predicted open loop, without inputs
    record               one row per tick of the sensor's estimate and of how its step went (I24)
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tasknet.agents.inbox import Inbox
from tasknet.agents.reports import StepReports
from tasknet.bus.health import Phase
from tasknet.bus.runtime import RoleRuntime, wait_until
from tasknet.model.estimator import prediction
from tasknet.model.reference import ReferenceTable
from tasknet.model.system import Scenario

REJOIN_TIMEOUT_S = 60.0   # lock-step only: in realtime a sensor never gives up while the run goes on
SKIP_EVENT_S = 1.0        # at most one skip event a second (overload skips many times)
SEED_GRACE_S = 0.2    # after the first usable tick, how long to wait for more neighbours' iterates
SEED_ALONE_S = 1.0    # rejoining with no neighbour in sync this long: seed from the sensor's own estimate
SETTLE_S = 0.3        # a rejoining sensor first lets stale queued messages pass


def rejoin(rt: RoleRuntime, sc: Scenario, box: Inbox, nbrs: list[int], why: str, reports: StepReports,
            own: Predictor | None = None) -> tuple[int, np.ndarray] | None:
    """Resynchronise with the running cluster: (tau, xhat(tau)) to resume from, or None.

    tau is the newest tick whose y(tau) and tick(tau) (eta, t_eta, s from the center) are here along
    with some neighbour's xbar_{j,0}(tau); xhat(tau) is the mean of those neighbours' iterates.  While
    it resynchronises it withdraws its `ready` token, so the center does not wait for it as s(t) and
    its neighbours know it sends nothing.  When no live neighbour holds `ready` (they resynchronise
    too: a part of the graph that fell behind or restarted together) for SEED_ALONE_S, it seeds
    itself: own(tau), its estimate predicted to tau, or the initial estimate after a restart.  With
    L = 0 every rejoin starts from the initial estimate.
    """
    rt.health.show(Phase.REJOINING)
    rt.tokens.set_ready(False)
    box.start_sync()
    if why != "restarted":
        # let what was queued before a pause flow in and go (stale), keeping only how far the center is
        wait_until(rt, lambda: rt.stop.is_set(), box.on_message, SETTLE_S)
        box.start_sync()
    alone = _wait_for_seed(rt, sc, box, nbrs)
    if rt.stop.is_set() or box.finished():
        return None
    tau = box.seed_candidate(0 if alone else sc.L)
    if tau is None:
        return None
    xhat, how, seeded = _seed(rt, sc, box, nbrs, reports, tau, alone, own)
    box.resume_at(tau)
    rt.counters.rejoins += 1
    tick = box.ticks[tau]
    rt.event(tau, f"rejoined ({why}) at tick {tau}: eta {tick['eta']}, s(t) = sensor {tick['s']}, "
                  f"estimate seeded from {seeded}", "WARN")
    record(rt, tau, xhat, dev=how)
    rt.health.show(Phase.RUNNING)
    rt.tokens.set_ready(True)
    return tau, xhat


def _wait_for_seed(rt: RoleRuntime, sc: Scenario, box: Inbox, nbrs: list[int]) -> bool:
    """Until a tick to seed from is here (or the run ends); True: it seeds alone, no live neighbour being in sync
    for SEED_ALONE_S (lock-step gives up after REJOIN_TIMEOUT_S, realtime never while the run goes on)."""
    limit = float("inf") if rt.clock.realtime else REJOIN_TIMEOUT_S

    def nobody_in_sync() -> bool:
        return not any(box.live(j) for j in nbrs)

    while not (rt.stop.is_set() or box.finished()):
        if not wait_until(rt, lambda: box.seed_candidate(sc.L) is not None or box.finished() or nobody_in_sync(),
                          box.on_message, limit):
            return False
        if box.seed_candidate(sc.L) is not None or box.finished():
            return False
        # every live neighbour resynchronises too: give the tokens SEED_ALONE_S to settle, then seed alone
        if not wait_until(rt, lambda: box.seed_candidate(sc.L) is not None or not nobody_in_sync(),
                          box.on_message, SEED_ALONE_S) and nobody_in_sync():
            wait_until(rt, lambda: box.seed_candidate(0) is not None or box.finished(), box.on_message, limit)
            return True
    return False


def _seed(rt: RoleRuntime, sc: Scenario, box: Inbox, nbrs: list[int], reports: StepReports, tau: int, alone: bool,
          own: Predictor | None) -> tuple[np.ndarray, dict, str]:
    """xhat(tau) a rejoin starts from, reported (I24); how, as its record's `dev` has it; and the same in words."""
    if sc.L == 0 or alone:
        xhat, seeds = (own(tau) if alone and own is not None else np.array(sc.initial_estimate, dtype=float)), []
        how = own.how if alone and own is not None else {"seed": "initial"}
        if alone and own is not None:
            reports.predicted(own.t, tau, own.how["tk"])
        else:
            reports.seeded(tau, "initial", [])
    else:
        got = box.iterates[(tau, 0)]
        wait_until(rt, lambda: all(j in got or not box.live(j) or box.overtaken(j, tau, 0) for j in nbrs),
                   box.on_message, SEED_GRACE_S)
        seeds = sorted(j for j in got if got[j] is not None)
        xhat = np.mean([got[j] for j in seeds], axis=0)
        how = {"seed": seeds}
        reports.seeded(tau, seeds, box.cones_of(tau, 0, seeds))
        del box.iterates[(tau, 0)]
    seeded = f"sensors {seeds}" if seeds or sc.L == 0 else \
        f"{'its own prediction' if own is not None else 'the initial estimate'} (no neighbour was in sync)"
    return xhat, how, seeded


class Predictor:
    """tau -> xhat(t) predicted open loop to tau on the last tick(t)'s eta, t_eta (model/estimator.py); `how`: the
    steps t..tau-1 as the realised map reads them (predicted without y or neighbours, on that tick)."""

    def __init__(self, sc: Scenario, table: ReferenceTable, t: int, xhat: np.ndarray, tick: dict) -> None:
        self.sc, self.table, self.t, self.xhat, self.tick = sc, table, t, xhat, tick
        self.how = {"seed": "own", "from": t, "tk": [tick["eta"], tick["t_eta"]]}

    def __call__(self, tau: int) -> np.ndarray:
        sc, tick, x = self.sc, self.tick, self.xhat
        for k in range(self.t, tau):
            r, u_r = self.table.lookup_one(tick["eta"], k, tick["t_eta"])
            x = prediction(x, r, u_r, k >= sc.T_u, sc.A, sc.B, sc.K)
        return x


class Skips:
    """Realtime catch-up: ticks predicted open loop (no y, no neighbours) to reach the wall clock's tick."""

    def __init__(self, rt: RoleRuntime) -> None:
        self.rt = rt
        self._event_at = -1e9
        self._unreported = 0

    def skip(self, sc: Scenario, table: ReferenceTable, box: Inbox, t: int, xhat: np.ndarray, tick: dict,
             to: int, reports: StepReports) -> tuple[int, np.ndarray]:
        predictor = Predictor(sc, table, t, xhat, tick)   # (the center's newer eta, t_eta are stale now)
        xhat = predictor(to)
        rt = self.rt
        rt.counters.skipped += to - t
        self._unreported += to - t
        box.resume_at(to)
        reports.predicted(t, to, predictor.how["tk"])
        record(rt, to, xhat, dev={**predictor.how, "seed": "skip"})
        now = time.monotonic()
        if now - self._event_at >= SKIP_EVENT_S:
            self._event_at = now
            rt.event(to, f"behind the wall clock: skipped {self._unreported} tick(s) up to tick {to}, predicted "
                         f"without inputs ({rt.counters.skipped} skipped so far)", "WARN")
            self._unreported = 0
        return to, xhat


def rejoin_as_scripted(rt: RoleRuntime, sc: Scenario, box: Inbox, nbrs: list[int], reports: StepReports, tau: int,
                       why: str, computes: Callable[[int, int], bool]) -> tuple[int, np.ndarray] | None:
    """A scripted restart or resume at tick tau (I32, I33): xhat(tau) is the mean of the round-0 iterates
    xbar_{j,0}(tau) of the neighbours computing step tau - 1 (computes(j, t), by the script) over links no other
    fault cuts -- asked of them, as they came before this process was back -- or the initial estimate if none came;
    then Algorithm 2 from step tau on y(tau), tick(tau).  The neighbours left it out in steps k .. tau - 1 and wait
    for it from step tau, whatever its tokens.  None: the run ended, or nothing came within the watchdog."""
    keys = rt.keys
    rt.tick = tau   # (its tick: at a hold there, it says it waits at it, deploy/launch/hold.py)
    rt.health.show(Phase.REJOINING)
    rt.tokens.set_ready(False)
    box.start_sync()
    seeds = [j for j in nbrs if computes(j, tau - 1) and not box.is_cut(j, tau)] if sc.L else []
    got = box.iterates.setdefault((tau, 0), {})

    def missing() -> list[str]:
        return ([keys.y(box.sensor_id, tau)] if tau not in box.y else []) + \
            [keys.est(j, tau, 0) for j in seeds if j not in got]

    for key in missing():
        rt.ask(key)
    if not wait_until(rt, lambda: not missing() or box.finished(), box.on_message,
                      rt.clock.timeout(tau + 1, scale=6), recover=missing) or box.finished():
        return None
    used = sorted(j for j in seeds if got[j] is not None)
    xhat = np.mean([got[j] for j in used], axis=0) if used else np.array(sc.initial_estimate, dtype=float)
    how = used if used else "initial"
    reports.seeded(tau, how, box.cones_of(tau, 0, used) if used else [])
    del box.iterates[(tau, 0)]
    box.resume_at(tau)
    # it waits for its neighbours from step tau by the script too: after a partition their tokens come back late
    box.wait_by_script_from(tau, [j for j in nbrs if computes(j, tau)])
    rt.counters.rejoins += 1
    rt.event(tau, f"rejoined ({why}, as scripted) at tick {tau}: estimate seeded from "
                  f"{f'sensors {used}' if used else 'the initial estimate'}", "WARN")
    record(rt, tau, xhat, dev={"seed": how})
    rt.health.show(Phase.RUNNING)
    rt.tokens.set_ready(True)
    return tau, xhat


def record(rt: RoleRuntime, t: int, xhat: np.ndarray, received: list[int] | None = None, missed: int = 0,
            degree: int = 0, rounds: int = 0, dev: dict | None = None) -> None:
    """One row per tick: xhat_i(t), when it was done, how its consensus went (effective degree and L in the last
    step), and what the step did where it was not Algorithm 2 on the whole graph (model/realised.py, I24): P the
    neighbours summed per round, m False where y was not used, tk the stale tick it stepped on, seed how a
    rejoin seeded xhat(t) (neighbours' ids, "initial", "own" or "skip": predicted from tick `from` on tk)."""
    rt.health.estimate = (t, xhat)
    row = {"t": t, "wall": time.time(), "xhat": xhat.tolist(), "received": received or [], "missing": missed,
           "degree": degree, "rounds": rounds}
    if dev:
        row["dev"] = dev
    rt.record(row)
