"""What sensor i has received and not yet used, and who it still waits for.

Kept apart from the main loop (agents/process.py) so the loop reads like
Algorithm 2.  Membership rule (docs/architecture.md, "Membership and failover"): a neighbour is
waited for in the rounds of tick t iff its liveliness token is alive, it holds
`ready` (a sensor withdraws it while it resynchronises), and it is admitted
for t.  A neighbour whose token went away is no longer admitted; it is
admitted again by the first iterate it sends while it holds `ready`, at most
AHEAD ticks behind (a restarted or resumed sensor announces itself that way),
and waited for from the step under way on; nobody waits for a sensor that is
still resynchronising (it has withdrawn `ready`).  Nor is an iterate waited for
once a later one from the same neighbour is here (a link keeps its order, so
it was dropped on the way): `overtaken`, and `inputs` for y(t).  tick(t), the center's
{eta, t_eta, s, s_next} valid at t, comes with y(t) (the plant relays it, plant/process.py; `held`:
the plant held u(t-1), and this is the last decision it had).  Only the end of the run comes as a
tick message of its own, from the center, and in realtime the release of tick 0 (its t0, for the warm-up).
In lock-step a message dropped on the way may still come, asked again from
its sender (bus/recovery.py: a plant that reconnected after a pause published
before it knew its subscribers again): it is asked for at once and given
OVERTAKEN_GRACE_S (a reply takes milliseconds).
"""

from __future__ import annotations

import time

import numpy as np

from tasknet.bus import codec
from tasknet.bus.clock import MESSAGE_WINDOW
from tasknet.bus.keys import role_name
from tasknet.bus.runtime import RoleRuntime
from tasknet.model.plan import SensorScript
from tasknet.model.schedule import Received, is_cut, lost_on_link

AHEAD = 2 * MESSAGE_WINDOW     # the center this far ahead: this sensor fell behind and resynchronises
RESUMED_S = 2.0        # after SIGCONT, this long: the center more than a tick ahead means the run moved on
OVERTAKEN_GRACE_S = 0.3   # lock-step: an overtaken message is asked again at once and waited for this long
NEVER = -1e9


class Inbox:
    def __init__(self, rt: RoleRuntime, nbrs: list[int], alive: set[str], syncing: bool,
                 synced: set[str] | None = None, script: SensorScript | None = None) -> None:
        self.rt = rt
        self.script = script = script or SensorScript.none()
        self.synced = synced   # neighbours holding `ready`: not resynchronising (None: everyone counts as such)
        self.sensor_id = int(rt.role.split("/")[1])
        self.nbrs = nbrs
        self.alive = alive
        # None where a null message came instead (lost in lock-step): there, and nothing to use
        self.y: dict[int, np.ndarray | None] = {}
        self.ticks: dict[int, dict | None] = {}
        self.iterates: dict[tuple[int, int], dict[int, np.ndarray | None]] = {}
        self.cones: dict[tuple[int, int], dict[int, list[int]]] = {}   # the cones some iterates carried (reports.py)
        self.t: int | None = None if syncing else 0    # the step under way; None while resynchronising
        self.newest = -1                                # the newest tick announced (a y(t), or the end)
        self.done_at: int | None = None
        self.admitted: dict[int, int | None] = {j: 0 for j in nbrs}
        # the newest iterate (tick, round) heard from each neighbour, and the newest y: one link keeps
        # its order, so anything older that has not come by then never will (dropped on the way)
        self.heard: dict[int, tuple[int, int]] = {j: (-1, -1) for j in nbrs}
        self.newest_y = -1
        self._overtaken_at: dict[tuple, float] = {}   # lock-step: (tick, kind, ...) -> when first seen overtaken
        self._roles = {j: role_name("sensor", j) for j in nbrs}   # (polled many times a round)
        self._continued_at = NEVER   # when SIGCONT came: this process was paused, what it buffered may be stale
        self._last_step = rt.sc.horizon - 1   # no step of a run goes past it
        # the run's scripted link cuts (I26): neighbour -> the steps whose iterates from it are dropped and not
        # waited for, whenever they come (so the steps are exactly the engine's, model/schedule.py)
        self.cut_steps: dict[int, list[tuple[int, int | None]]] = script.cut_steps
        # ... and the scripted losses on the links into it (I27): neighbour -> the losses, whose iterates it takes
        # as their null messages
        self.losses: dict[int, Received] = script.losses
        # ... and its neighbours killed and restarted by script (I32): neighbour -> the step from which it is waited
        # for again, whatever its tokens say (it rejoins at exactly that tick; forgotten once it has)
        self.back_at: dict[int, int] = dict(script.neighbours_back_at)
        rt.stop.on_continue.append(self._on_continue)

    def wait_by_script_from(self, tau: int, nbrs: list[int]) -> None:
        """Wait for these neighbours from step tau by the script, whatever their tokens say (a rejoin's)."""
        for j in nbrs:
            self.back_at.setdefault(j, tau)

    def back_from(self, j: int, tau: int) -> None:
        """Neighbour j rejoins at step tau (restarted or resumed at a hold): waited for from then, whatever its
        tokens say, as after a scripted outage (I32)."""
        self.back_at[j] = tau

    def own_outage_over(self) -> None:
        """Its scripted pause is over: the cuts its own outage covered no longer apply (I32)."""
        self.cut_steps = self.script.cut_steps_rejoined

    def _on_continue(self) -> None:
        self._continued_at = time.monotonic()

    @property
    def frozen(self) -> bool:
        return self._continued_at != NEVER and time.monotonic() - self._continued_at < RESUMED_S

    # ------------------------------------------------------------------ input

    def on_message(self, msg: codec.Message) -> None:
        rt = self.rt
        kind = msg.kind
        if kind == "y" or kind == "tick":
            self.newest = max(self.newest, msg.t)
            if kind == "tick":   # the end of the run, or (realtime) the release of tick 0 with t0
                if not msg.lost:
                    rt.clock.start(msg.body["t0"])
                    if msg.body["done"]:
                        self.done_at = msg.t
                return
            if not msg.lost and msg.body["tick"] is not None:
                rt.clock.start(msg.body["tick"]["t0"])
        lo, hi = self._window()
        if msg.kind == "est":
            j = msg.i
            rt.count_iterate(j)
            if j not in self.admitted:
                rt.counters.dropped_invalid += 1
                return
            if msg.t <= hi + 1:   # (one from further ahead than a neighbour can be proves nothing)
                self.heard[j] = max(self.heard[j], (msg.t, msg.l))
            if self.cut_steps and self.is_cut(j, msg.t):
                rt.counters.cut_dropped += 1   # (heard: where it is, e.g. for a sensor stopping at its kill)
                return
            if msg.l >= rt.sc.L:
                rt.counters.ignored += 1   # a neighbour's final estimate, meant for the center
                return
            # readmitted by any iterate from a neighbour in sync (it holds `ready`) at most AHEAD ticks
            # behind, and waited for from the step under way on: it catches up (it has every input), and
            # lock-step waits for it meanwhile.  (Only by one "for a round still to come", a sensor that had
            # left out a slower neighbour never readmitted it -- it finishes each step before the other's
            # iterate for it comes -- and ran its local filter alone: found by `tasknet chaos`.)
            if self.admitted[j] is None and self.t is not None and msg.t > self.t - AHEAD and self.live(j):
                self.admitted[j] = max(msg.t, self.t + 1)
                if not self.frozen:   # just resumed: its tokens flapped, not the neighbour's
                    rt.event(self.t, f"neighbour sensor {j} is back (from tick {self.admitted[j]})")
            if not lo < msg.t <= hi + 1:     # an iterate of xhat(t') belongs to step t' - 1
                rt.counters.late += 1
                return
            x = _data(msg, "x")
            if self.losses and x is not None and self._lost(j, msg.t, msg.l):
                x = None   # (taken as its null message: no data, no cone)
            _store(rt, self.iterates.setdefault((msg.t, msg.l), {}), j, x)
            if x is not None and "c" in msg.body:
                self.cones.setdefault((msg.t, msg.l), {})[j] = msg.body["c"]
            return
        if not lo <= msg.t <= hi:
            rt.counters.late += 1
            return
        if kind == "y":
            self.newest_y = max(self.newest_y, msg.t)
            if msg.t in self.y:
                rt.counters.duplicate += 1
                return
            self.y[msg.t] = _data(msg, "y")
            self.ticks[msg.t] = None if msg.lost else msg.body["tick"]

    def express_round(self, t: int, l: int, got: dict[int, np.ndarray | None], waited: list[int],
                      timeout: float) -> None:
        """The iterates xbar_{j,l}(t) of the step under way from the neighbours `waited` for (each expected(j, t):
        admitted, and the round in its window), by the express lane within the round's `timeout`, into `got`:
        what on_message does with them."""
        rt = self.rt
        keys, codec, count_iterate = rt.keys, rt.codec, rt.count_iterate
        want = {keys.est(j, t, l): j for j in waited}
        if not want:
            return
        for key, payload in rt.take_expected(want, len(want), timeout):
            j = want[key]
            x = codec.est_x(payload, j, t, l)
            if x is None:
                msg = rt.admit(key, payload)   # (not the fixed layout of these ids: the general way says why)
                if msg is not None:
                    self.on_message(msg)
                continue
            count_iterate(j)
            self.heard[j] = max(self.heard[j], (t, l))
            if self.losses and self._lost(j, t, l):
                x = None
            _store(rt, got, j, x)

    def cones_of(self, t: int, l: int, senders: list[int]) -> list[list[int] | None]:
        """The cones the round's iterates of `senders` carried (agents/reports.py); [] when none did."""
        got = self.cones.get((t, l))
        return [got.get(j) for j in senders] if got else []

    def _window(self) -> tuple[int, int]:
        if self.t is None and self.newest < 0:
            return -1, 1 << 30          # a restarted sensor before its first tick message: keep all
        if self.t is None:
            return self.newest - MESSAGE_WINDOW, self.newest + MESSAGE_WINDOW
        return self.t, self.t + AHEAD

    # ------------------------------------------------------------------ state

    def live(self, j: int) -> bool:
        """Neighbour j runs with the cluster: its token is alive and it is not resynchronising."""
        role = self._roles[j]
        return role in self.alive and (self.synced is None or role in self.synced)

    def expected(self, j: int, tick: int) -> bool:
        """Whether neighbour j's iterates for xhat(tick) are waited for."""
        if self.cut_steps and self.is_cut(j, tick):
            return False   # (a scripted cut: not a going, nothing to readmit after it)
        if self.back_at and tick - 1 >= self.back_at.get(j, 1 << 30) and self._back_by_script(j):
            return True    # (its tokens come and go with its restart, or its host's reconnect)
        if not self.live(j):
            if self.admitted[j] is not None:
                self.admitted[j] = None
                if not self.frozen:   # after a pause every token flaps once; that is not news
                    self.rt.event(tick - 1, f"neighbour sensor {j} is gone: left out of the consensus", "WARN")
            return False
        since = self.admitted[j]
        return since is not None and tick >= since

    def _back_by_script(self, j: int) -> bool:
        """Neighbour j, back from a scripted outage (I32, I33), is waited for from its step on until its tokens and
        an iterate of it say it is back; from then on the usual rule holds (a later going of it leaves it out)."""
        back = self.back_at[j]
        if not (self.live(j) and self.heard[j] >= (back + 1, 0)):
            return True
        del self.back_at[j]
        if self.admitted[j] is None:
            self.admitted[j] = back + 1
        return False

    def is_cut(self, j: int, tick: int) -> bool:
        """Whether the run's scripted cuts drop neighbour j's iterates for xhat(tick) (step tick - 1)."""
        steps = self.cut_steps.get(j)
        return steps is not None and is_cut(steps, tick - 1)

    def _lost(self, j: int, tick: int, l: int) -> bool:
        """Whether the run's scripted losses lose neighbour j's iterate xbar_{j,l}(tick) here (counted)."""
        rules = self.losses.get(j)
        if rules is None or not lost_on_link(rules, tick, j, l):
            return False
        self.rt.counters.scripted_lost += 1
        return True

    def overtaken(self, j: int, tick: int, l: int) -> bool:
        """Neighbour j's iterate xbar_{j,l}(tick) will not come: a later one of its iterates is here."""
        return self.heard[j] > (tick, l) and self._given_up((tick, "est", j, l))

    def _given_up(self, what: tuple) -> bool:
        """An overtaken message is not coming: at once in realtime, after OVERTAKEN_GRACE_S in lock-step."""
        if self.rt.clock.realtime:
            return True
        now = time.monotonic()
        first = self._overtaken_at.get(what)
        if first is None:
            self._overtaken_at[what] = first = now
            self._ask(what)
        return now - first >= OVERTAKEN_GRACE_S

    def _ask(self, what: tuple) -> None:
        keys, node = self.rt.keys, getattr(self.rt, "node", None)
        if node is not None:
            t, kind = what[0], what[1]
            node.ask(keys.est(what[2], t, what[3]) if kind == "est" else keys.y(self.sensor_id, t))

    def inputs(self, t: int) -> bool:
        """y(t), and with it tick(t), is here, or will not come (a later y from the plant is here)."""
        return not self._y_to_come(t)

    def _y_to_come(self, t: int) -> bool:
        return t not in self.y and (self.newest_y <= t or not self._given_up((t, "y")))

    def inputs_missing(self, t: int) -> int:
        """1 while y(t) (and the tick(t) it carries) is still to come: neither here nor overtaken by a later
        one from the plant; 0: the step can start."""
        return self._y_to_come(t)

    def inputs_keys(self, t: int) -> list[str]:
        """The key of y(t) while it is still to come (asked again after a long wait)."""
        return [self.rt.keys.y(self.sensor_id, t)] if self._y_to_come(t) else []

    def finished(self) -> bool:
        # tick(t_c + 1) says done: steps up to t_c - 1 (which give xhat(t_c)) still belong to the run.
        # No run goes past its horizon either: a sensor whose link lapsed when the done tick went out
        # (realtime overload) stops there instead of stepping on alone
        t = self.t
        if t is not None and t >= self._last_step:
            return True
        return self.done_at is not None and (t is None or t >= self.done_at - 1)

    def interrupted(self) -> bool:
        """The step under way cannot go on: the run ended, or this sensor must resynchronise."""
        return self.finished() or self.behind()

    def behind(self) -> bool:
        """Resynchronise: the center is far ahead, or this process was paused and the run moved on."""
        t = self.t
        if t is None:
            return False
        if self.newest > t + AHEAD:
            return True
        clock = self.rt.clock
        if not self.frozen or not clock.realtime:
            # (lock-step: a frozen sensor is waited for by its neighbours, deploy/launch/freezes.py; the run gets a few
            # ticks ahead of it at most and it goes on where it was; one left out on purpose, paused by a fault,
            # finds the run far ahead and rejoins by the rule above)
            return False
        # an overloaded sensor behind the wall clock skips ahead instead (agents/process.py); a resumed one
        # rejoins, as its own estimate is as old as its pause
        return self.newest > t + 1 or (clock.started and clock.current_tick() > t + 1)

    def start_sync(self) -> None:
        """Forget what is buffered (stale: this sensor is behind) and take the next fresh tick."""
        self.t = None
        self._continued_at = NEVER
        self.admitted = {j: 0 for j in self.nbrs}   # a rejoining sensor waits for every live neighbour
        self.y.clear()
        self.ticks.clear()
        self.iterates.clear()
        self.cones.clear()

    def resume_at(self, tau: int) -> None:
        self.t = tau
        self._trim(tau)

    def advance(self, t: int) -> None:
        self.t = t
        for key in [k for k in self.iterates if k[0] <= t]:   # stragglers of rounds already summed
            del self.iterates[key]
        if self.cones:
            self.cones = {k: v for k, v in self.cones.items() if k[0] > t}
        if self._overtaken_at:
            self._overtaken_at = {k: v for k, v in self._overtaken_at.items() if k[0] >= t}

    def _trim(self, floor: int) -> None:
        for box in (self.y, self.ticks):
            for k in [k for k in box if k < floor]:
                del box[k]
        for k in [k for k in self.iterates if k[0] < floor]:
            del self.iterates[k]
        self.cones = {k: v for k, v in self.cones.items() if k[0] >= floor}

    def seed_candidate(self, rounds: int) -> int | None:
        """The newest fresh tick tau with y(tau), tick(tau) and (if L >= 1) some neighbour's xbar_{j,0}(tau).

        Fresh: the center has announced at most tau + 1 (it cannot be further on while the neighbours
        still compute xhat(tau)), and in realtime the wall clock is at most two ticks past tau."""
        self._trim(self.newest - MESSAGE_WINDOW)
        clock = self.rt.clock
        floor = max(self.newest - 1, clock.current_tick() - 2 if clock.realtime and clock.started else -1)
        ready = [tau for tau in self.ticks if tau >= floor and self.ticks[tau] is not None
                 and self.y.get(tau) is not None
                 and (rounds == 0 or any(x is not None for x in self.iterates.get((tau, 0), {}).values()))]
        return max(ready) if ready else None


def _data(msg: codec.Message, field: str) -> np.ndarray | None:
    """The message's vector, or None for a null message (lost by its sender's loss fault, lock-step)."""
    return None if msg.lost else msg.body[field]


def _store(rt: RoleRuntime, box: dict, key: int, value: object) -> None:
    if key in box:
        rt.counters.duplicate += 1
    else:
        box[key] = value
