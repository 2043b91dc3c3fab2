"""msgpack codec: a small versioned schema per message kind, with strict validation.

Every payload is a msgpack map {"v": 1, "k": kind, ...}; vectors travel as raw
little-endian float64 bytes (exact, and cheap to pack).  `Codec.decode` checks
type, shape, finite values, that the sender id of the payload matches its key,
and the tick range; anything else raises BadMessage, which the roles count,
log and drop (never crash).  A null message {"v": 1, "k": kind, "lost": true,
ids} carries only the ids of a y, est or u message that a loss fault
lost in lock-step (bus/impair.py).  est and y, most of a tick's messages, are
written as their maps in one fixed byte layout each and read without unpacking
(bus/wire.py); the checks are the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import isfinite
from typing import Any

import msgpack
import numpy as np
from msgpack import unpackb

from tasknet.bus import entities, wire
from tasknet.bus.control_actions import CTL_ACTIONS
from tasknet.bus.keys import Keys, ParsedKey, is_role

VERSION = 1
MAX_PAYLOAD = 64 * 1024
LOSSY = ("y", "est", "u")   # the emulated network's data (tick(t) rides on y(t)); observation and run control never


class BadMessage(ValueError):
    """A message that fails validation; `.reason` says why in a few words."""


@dataclass(slots=True)
class Message:
    kind: str
    t: int | None
    i: int | None
    l: int | None
    hello: bool
    body: dict[str, Any]
    lost: bool = False   # a null message: the sender's loss fault lost this one (lock-step, bus/impair.py)


F8 = np.dtype("<f8")   # (a dtype object: a "<f8" string is parsed again at every call)
I8 = np.dtype("<i8")
KEY_NUMBER_MAX = 10 ** 9   # Keys.parse takes numbers of at most 9 digits


_UNREAD = object()    # a payload not unpacked yet
_GARBAGE = object()   # a payload that is not msgpack


def _unpack(payload: bytes) -> object:
    try:
        return unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # msgpack raises several types for garbage
        return _GARBAGE


def vec(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=F8).tobytes()


def pack(kind: str, **fields: Any) -> bytes:
    return msgpack.packb({"v": VERSION, "k": kind, **fields}, use_bin_type=True)


# one encoder per kind: the only places that build payloads

def hello(role: str) -> bytes:
    return pack("hello", role=role)


def start(t0: float = 0.0, decision: tuple[int, int, int, int] | None = None) -> bytes:
    """Releases tick 0; t0 > 0: realtime mode, tick t begins at wall time t0 + t * period.  decision: the
    center's (eta, t_eta, s, s_next) valid at tick 0, which the plant relays with y(0)."""
    return pack("start", t0=float(t0), **({} if decision is None else {"d": list(decision)}))


# (the messages a tick sends most build their map at once where it has no fixed layout: pack's merge costs
# a third of the encoding)
def y_msg(i: int, t: int, y: np.ndarray, decision: list[int] | None = None, t0: float = 0.0,
          held: bool = False) -> bytes:
    """y_i(t), with the center's decision (eta, t_eta, s, s_next) valid at t that came with u(t-1) (held: the
    plant held u(t-1), and this is the last decision it had) and, in realtime, t0: the sensors' tick(t)
    travels with their y(t).  In bus/wire.py's fixed layout where it fits one."""
    fixed = wire.y_bytes(i, t, y, decision, t0, held)
    if fixed is not None:
        return fixed
    body = {"v": VERSION, "k": "y", "i": i, "t": t, "y": vec(y)}
    if decision is not None:
        body["d"] = decision
        if held:
            body["h"] = True
    if t0:
        body["t0"] = t0
    return msgpack.packb(body, use_bin_type=True)


def x_msg(t: int, x: np.ndarray, held_from: int | None = None) -> bytes:
    """x(t); held_from: the tick of the u the plant applied at t - 1 when it held an earlier one (-1: none had come,
    it applied 0), for the center's certificate (center/certificate.py)."""
    return pack("x", t=t, x=vec(x), **({} if held_from is None else {"h": held_from}))


def est_msg(i: int, t: int, l: int, x: np.ndarray, cone: list[int] | None = None, reports: int = 0) -> bytes:
    """xbar_{i,l}(t), in bus/wire.py's fixed layout where it fits one.  cone: [sensor, q, step, ...], the newest
    report of each sensor whose changed step is in this iterate's past (center/certificate.py); reports: how many
    reports sensor i has sent (on its final estimates).  Both only where there is something to say."""
    if not cone and not reports:
        fixed = wire.est_bytes(i, t, l, x)
        if fixed is not None:
            return fixed
    body = {"v": VERSION, "k": "est", "i": i, "t": t, "l": l, "x": vec(x)}
    if cone:
        body["c"] = cone
    if reports:
        body["q"] = reports
    return msgpack.packb(body, use_bin_type=True)


def dev_msg(i: int, q: int, step: int, summed: list[list[int]] | None, y_used: bool, tick: list[int] | None,
            seed: list[int] | str | None = None, first: int | None = None) -> bytes:
    """Sensor i's q-th report: from step `step` on it summed `summed` (per round; None: every neighbour), used y
    (y_used) and stepped on `tick` ([eta, t_eta], None: the center's), until its next report; seed: at that step it
    was seeded (neighbours' ids, "initial"); first: steps first..step were predicted without inputs (own, skip)."""
    body: dict = {"i": i, "q": q, "s": step, "m": y_used}
    if summed is not None:
        body["P"] = summed
    if tick is not None:
        body["tk"] = tick
    if seed is not None:
        body["seed"] = seed
    if first is not None:
        body["from"] = first
    return pack("dev", **body)


def head_msg(i: int, q: int, step: int, born: int) -> bytes:
    """Sensor i's answer to the center's question: q, the number of its newest report (0: none), at its step, and
    the step its process began at (a restarted one's first; past the horizon while it rejoins)."""
    return pack("head", i=i, q=q, s=step, b=born)


def u_msg(t: int, u: np.ndarray, done: bool, decision: tuple[int, int, int, int] | None = None) -> bytes:
    """u(t), and the center's decision (eta, t_eta, s, s_next) valid at t + 1 for the plant to relay with
    y(t + 1) (none once done)."""
    return pack("u", t=t, u=vec(u), done=done, **({} if decision is None else {"d": list(decision)}))


def tick_msg(t: int, eta: int, t_eta: int, s: int, s_next: int, done: bool, t0: float = 0.0) -> bytes:
    return pack("tick", t=t, eta=eta, t_eta=t_eta, s=s, s_next=s_next, done=done, t0=float(t0))


def lost_msg(kind: str, t: int, i: int | None = None, l: int | None = None) -> bytes:
    """The null message that stands for a lost message of `kind` in lock-step: its ids, no data."""
    ids = {"t": t, **({} if i is None else {"i": i}), **({} if l is None else {"l": l})}
    return pack(kind, lost=True, **ids)


def ctl_msg(action: str, ms: float = 0.0, jitter_ms: float = 0.0, loss: float = 0.0, peer: str = "",
            tick: int = -1, part: str = "", text: str = "") -> bytes:
    """Launcher -> node: one of bus/control_actions.CTL_ACTIONS, applied by RoleRuntime (`tick`: a hold's; `part`
    and `text`: a part of the fault plan amended live, in its kind's text form)."""
    return pack("ctl", action=action, ms=float(ms), jitter_ms=float(jitter_ms), loss=float(loss), peer=peer,
                tick=int(tick), **({"part": part, "text": text} if part else {}))


def health_msg(role: str, t: int, stats: dict[str, int | float | str]) -> bytes:
    return pack("health", role=role, t=t, stats=stats)


MAX_PLAN_TEXT = 60_000   # a live amendment of one part of the fault plan (its rules' text; within MAX_PAYLOAD)
TEL_KINDS = {"points": 2, "scalar": 1, "text": 0}   # relayable row kinds -> floats per row (0: [text, level])
TEL_ROWS_MAX = 1000
TEL_TEXT_MAX = 2000


def tel_msg(role: str, kind: str, entity: str, ticks: list[int], values: list) -> bytes:
    """Sensor -> launcher: rows of one Rerun entity (bus/telemetry.RelayedTelemetry), ticks as int64."""
    floats = TEL_KINDS[kind]
    data = [list(v) for v in values] if floats == 0 else vec(np.asarray(values, dtype=float).reshape(-1))
    return pack("tel", role=role, rows=kind, entity=entity, t=np.asarray(ticks, dtype=I8).tobytes(), vals=data)


def status_msg(t: int, eta: int, s: int, xhat_s: np.ndarray, r: np.ndarray, u: np.ndarray, f: float, chi: float,
               phi: float, cause: int, done: bool = False) -> bytes:
    return pack("status", t=t, eta=eta, s=s, xhat_s=vec(xhat_s), r=vec(r), u=vec(u), f=f, chi=chi, phi=phi,
                cause=cause, done=done)


class Codec:
    """Decoder for one run: knows n, p, the sensors' output sizes, the tick range and L."""

    def __init__(self, keys: Keys, n: int, p: int, output_dims: list[int], horizon: int, rounds: int,
                 n_stages: int) -> None:
        self.keys = keys
        self.n, self.p = n, p
        self.output_dims = output_dims
        self.n_sensors = len(output_dims)
        self.horizon = horizon
        self.rounds = rounds
        self.n_stages = n_stages
        kinds = ("y", "x", "est", "dev", "head", "u", "tick", "status", "start", "ctl", "health", "tel")
        self._checks = {kind: getattr(self, f"_check_{kind}") for kind in kinds}

    def decode(self, key: str, payload: bytes) -> Message:
        fixed = self._fixed(key, payload)
        if fixed is not None:
            return fixed
        body: object = _UNREAD
        if len(payload) <= MAX_PAYLOAD:
            body = _unpack(payload)
            parsed = self._canonical(key, body)
            if parsed is not None:   # (checked as below, in the same order, without parsing the key)
                self._checks[parsed.kind](parsed, body)
                return Message(parsed.kind, parsed.t, parsed.i, parsed.l, False, body)
        return self._decode(key, payload, body)

    def _fixed(self, key: str, payload: bytes) -> Message | None:
        """An est or y message in bus/wire.py's fixed layout that passes every check _check_est or _check_y
        makes, read without unpacking it; None: anything else (decoded the general way, which says what is
        wrong with it)."""
        ids = wire.read_est(payload, self.n)
        if ids is not None:
            i, t, l = ids
            if t <= self.horizon + 1 and 1 <= i <= self.n_sensors and l <= self.rounds and \
                    key == self.keys.est(i, t, l):
                return Message("est", t, i, l, False, {"x": np.frombuffer(payload, F8, self.n, wire.EST_HEAD.size)})
            return None
        fields = wire.read_y(payload)
        if fields is None:
            return None
        i, t, eta, t_eta, s, s_next, held, t0, m = fields
        if t > self.horizon + 1 or not 1 <= i <= self.n_sensors or m != self.output_dims[i - 1] \
                or not isfinite(t0) or t0 < 0 or key != self.keys.y(i, t):
            return None
        try:
            self._decision_range(eta, t_eta, s, s_next)
        except BadMessage:
            return None
        tick = {"eta": eta, "t_eta": t_eta, "s": s, "s_next": s_next, "t0": t0, "held": held}
        return Message("y", t, i, None, False, {"y": np.frombuffer(payload, F8, m, wire.Y_HEAD.size), "tick": tick})

    def est_x(self, payload: bytes, i: int, t: int, l: int) -> np.ndarray | None:
        """x of an est payload in bus/wire.py's fixed layout whose ids are (i, t, l), the ids of the key it came
        on (known valid: the express lane, RoleRuntime.take_expected); None: anything else (decode says what)."""
        if wire.read_est(payload, self.n) != (i, t, l):
            return None
        return np.frombuffer(payload, F8, self.n, wire.EST_HEAD.size)

    def _canonical(self, key: str, body: object) -> ParsedKey | None:
        """The ids of a y or est message (the most frequent by far) whose key is the one its own ids make:
        Keys.parse of that key would give the same.  None: anything else (decoded by _decode)."""
        if type(body) is not dict or body.get("v") != VERSION or "lost" in body:
            return None
        kind, t, i = body.get("k"), body.get("t"), body.get("i")
        if type(t) is not int or type(i) is not int or not (0 <= t < KEY_NUMBER_MAX and 0 <= i < KEY_NUMBER_MAX):
            return None
        if kind == "est":
            l = body.get("l")
            if type(l) is int and 0 <= l < KEY_NUMBER_MAX and key == self.keys.est(i, t, l):
                return ParsedKey("est", t, i, l, False)
        elif kind == "y" and key == self.keys.y(i, t):
            return ParsedKey("y", t, i, None, False)
        return None

    def _decode(self, key: str, payload: bytes, body: object = _UNREAD) -> Message:
        """Any message, its key parsed; body: its payload already unpacked by decode, if it was."""
        try:
            parsed = self.keys.parse(key)
        except ValueError as exc:
            raise BadMessage(f"key: {exc}") from None
        if len(payload) > MAX_PAYLOAD:
            raise BadMessage("payload too large")
        if body is _UNREAD:
            body = _unpack(payload)
        if body is _GARBAGE:
            raise BadMessage("not msgpack")
        if type(body) is not dict or body.get("v") != VERSION:
            raise BadMessage("not a v1 message")
        kind = body.get("k")
        if parsed.hello:
            if kind != "hello" or not isinstance(body.get("role"), str):
                raise BadMessage("bad hello")
            return Message(parsed.kind, None, parsed.i, parsed.l, True, body)
        if kind != parsed.kind:
            raise BadMessage(f"kind {str(kind)[:12]!r} on a {parsed.kind} key")
        if "lost" in body:
            self._check_lost(parsed, body)
            return Message(kind, parsed.t, parsed.i, parsed.l, False, {}, lost=True)
        self._checks[kind](parsed, body)
        return Message(kind, parsed.t, parsed.i, parsed.l, False, body)

    # ------------------------------------------------------------ validators

    def _tick(self, parsed: ParsedKey, body: dict, limit: int | None = None) -> None:
        t = body.get("t")
        if type(t) is not int or t != parsed.t:
            raise BadMessage("tick in payload does not match key")
        if not 0 <= t <= (self.horizon + 1 if limit is None else limit):
            raise BadMessage(f"tick {t} out of range")

    def _sensor(self, parsed: ParsedKey, body: dict) -> int:
        i = body.get("i")
        if type(i) is not int or i != parsed.i:
            raise BadMessage("sender id in payload does not match key")
        if not 1 <= i <= self.n_sensors:
            raise BadMessage(f"unknown sensor {i}")
        return i

    def _vector(self, body: dict, field: str, size: int) -> None:
        raw = body.get(field)
        if type(raw) is not bytes or len(raw) != 8 * size:
            raise BadMessage(f"{field} must be {size} float64")
        arr = np.frombuffer(raw, dtype=F8)
        if not all(map(isfinite, arr.tolist())):   # (a numpy reduction costs more for a few numbers)
            raise BadMessage(f"{field} not finite")
        body[field] = arr

    def _flag(self, body: dict, field: str) -> None:
        if type(body.get(field)) is not bool:
            raise BadMessage(f"{field} must be a bool")

    def _ints(self, body: dict, *fields: str) -> None:
        for f in fields:
            if type(body.get(f)) is not int:
                raise BadMessage(f"{f} must be an int")

    def _check_lost(self, parsed: ParsedKey, body: dict) -> None:
        if body["lost"] is not True or parsed.kind not in LOSSY:
            raise BadMessage(f"a {parsed.kind} message cannot be a null message")
        self._tick(parsed, body)
        if parsed.kind in ("y", "est"):
            self._sensor(parsed, body)
        if parsed.kind == "est":
            self._round(parsed, body)

    def _round(self, parsed: ParsedKey, body: dict) -> None:
        l = body.get("l")
        if type(l) is not int or l != parsed.l or not 0 <= l <= self.rounds:
            raise BadMessage("bad consensus round")

    def _check_y(self, parsed: ParsedKey, body: dict) -> None:
        self._tick(parsed, body)
        i = self._sensor(parsed, body)
        self._vector(body, "y", self.output_dims[i - 1])
        # the sensor's tick(t), relayed by the plant: None where u(t-1) did not come (held)
        d = body.get("d")
        if d is None:
            if "t0" in body:
                self._wall(body)
            body["tick"] = None
            return
        self._decision(body)
        held = body.get("h", False)
        if type(held) is not bool:
            raise BadMessage("h must be a bool")
        body["tick"] = {"eta": d[0], "t_eta": d[1], "s": d[2], "s_next": d[3], "t0": body.setdefault("t0", 0.0),
                        "held": held}
        self._wall(body)

    def _decision(self, body: dict) -> None:
        """An optional `d` = [eta, t_eta, s, s_next]: the center's decision, relayed (y) or to relay (u, start)."""
        d = body.get("d")
        if d is None:
            return
        if type(d) is not list or len(d) != 4 or not all(type(v) is int for v in d):
            raise BadMessage("d must be [eta, t_eta, s, s_next], four ints")
        self._decision_range(*d)

    def _decision_range(self, eta: int, t_eta: int, s: int, s_next: int) -> None:
        if not 0 <= eta <= self.n_stages:
            raise BadMessage("eta out of range")
        if not 0 <= t_eta <= self.horizon:
            raise BadMessage("t_eta out of range")
        if not 1 <= s <= self.n_sensors:
            raise BadMessage("s names no sensor")
        if not 1 <= s_next <= self.n_sensors:
            raise BadMessage("s_next names no sensor")

    def _check_x(self, parsed: ParsedKey, body: dict) -> None:
        self._tick(parsed, body)
        self._vector(body, "x", self.n)
        h = body.get("h")
        if h is not None and (type(h) is not int or not -1 <= h < body["t"] - 1):
            raise BadMessage("h must be the tick of an earlier u (-1: none yet, zero applied)")

    def _check_est(self, parsed: ParsedKey, body: dict) -> None:
        # (_tick, _sensor and _round inline: a sensor decodes several of these a tick)
        t, i, l = body.get("t"), body.get("i"), body.get("l")
        if type(t) is not int or t != parsed.t:
            raise BadMessage("tick in payload does not match key")
        if not 0 <= t <= self.horizon + 1:
            raise BadMessage(f"tick {t} out of range")
        if type(i) is not int or i != parsed.i:
            raise BadMessage("sender id in payload does not match key")
        if not 1 <= i <= self.n_sensors:
            raise BadMessage(f"unknown sensor {i}")
        if type(l) is not int or l != parsed.l or not 0 <= l <= self.rounds:
            raise BadMessage("bad consensus round")
        self._vector(body, "x", self.n)
        if "c" in body or "q" in body:
            self._cone(body)

    def _cone(self, body: dict) -> None:
        """est's optional cone [sensor, q, step, ...] and report count q (center/certificate.py)."""
        cone, q = body.get("c", []), body.get("q", 0)
        if type(q) is not int or not 0 <= q < KEY_NUMBER_MAX:
            raise BadMessage("q must be a report count")
        # (a sensor restarted within the cone's 64 steps has an entry per incarnation: its reports' streams)
        if type(cone) is not list or len(cone) % 3 or len(cone) > 3 * (4 * self.n_sensors + 16) or not all(
                type(v) is int and 0 <= v < KEY_NUMBER_MAX for v in cone) or not all(
                1 <= cone[k] <= self.n_sensors and cone[k + 1] >= 1 and cone[k + 2] <= self.horizon + 1
                for k in range(0, len(cone), 3)):
            raise BadMessage("c must be [sensor, report, step, ...]")

    def _check_head(self, parsed: ParsedKey, body: dict) -> None:
        i, q, step = body.get("i"), body.get("q"), body.get("s")
        if type(i) is not int or i != parsed.i or not 1 <= i <= self.n_sensors:
            raise BadMessage("sender id in payload does not match key")
        if type(q) is not int or not 0 <= q < KEY_NUMBER_MAX:
            raise BadMessage("q must be a report number")
        if type(step) is not int or not -1 <= step <= self.horizon + 1:
            raise BadMessage("s must be a step of the run")
        born = body.get("b")
        if type(born) is not int or not 0 <= born <= self.horizon + 1:
            raise BadMessage("b must be the step its process began at")

    def _check_dev(self, parsed: ParsedKey, body: dict) -> None:
        i, q, step = body.get("i"), body.get("q"), body.get("s")
        if type(i) is not int or i != parsed.i or not 1 <= i <= self.n_sensors:
            raise BadMessage("sender id in payload does not match key")
        if type(q) is not int or q != parsed.t or q < 1:
            raise BadMessage("q in payload does not match key")
        if type(step) is not int or not 0 <= step <= self.horizon:
            raise BadMessage("s must be a step of the run")
        self._flag(body, "m")
        summed = body.get("P")
        if summed is not None and (type(summed) is not list or len(summed) != max(self.rounds, 1) or not all(
                type(p) is list and len(p) <= self.n_sensors and all(
                    type(j) is int and 1 <= j <= self.n_sensors for j in p) for p in summed)):
            raise BadMessage("P must be one list of sensor ids per round")
        tick = body.get("tk")
        if tick is not None and (type(tick) is not list or len(tick) != 2 or not all(type(v) is int for v in tick)
                                 or not 0 <= tick[0] <= self.n_stages or not 0 <= tick[1] <= self.horizon):
            raise BadMessage("tk must be [eta, t_eta]")
        seed = body.get("seed")
        if seed is not None and seed != "initial" and (type(seed) is not list or not seed or not all(
                type(j) is int and 1 <= j <= self.n_sensors for j in seed)):
            raise BadMessage("seed must be sensor ids or \"initial\"")
        first = body.get("from")
        if first is not None and (type(first) is not int or not 0 <= first <= step):
            raise BadMessage("from must be a step before s")

    def _check_u(self, parsed: ParsedKey, body: dict) -> None:
        self._tick(parsed, body)
        self._vector(body, "u", self.p)
        self._flag(body, "done")
        self._decision(body)

    def _check_tick(self, parsed: ParsedKey, body: dict) -> None:
        self._tick(parsed, body)
        self._ints(body, "eta", "t_eta", "s", "s_next")
        self._flag(body, "done")
        self._wall(body)
        self._decision_range(body["eta"], body["t_eta"], body["s"], body["s_next"])

    def _check_status(self, parsed: ParsedKey, body: dict) -> None:
        self._tick(parsed, body)
        self._ints(body, "eta", "s", "cause")
        self._flag(body, "done")
        for f in ("xhat_s", "r"):
            self._vector(body, f, self.n)
        self._vector(body, "u", self.p)
        for f in ("f", "chi", "phi"):
            if not isinstance(body.get(f), float):
                raise BadMessage(f"{f} must be a float")

    def _wall(self, body: dict) -> None:
        t0 = body.get("t0")
        if not isinstance(t0, float) or not isfinite(t0) or t0 < 0:
            raise BadMessage("t0 must be a wall time >= 0")

    def _check_start(self, parsed: ParsedKey, body: dict) -> None:
        self._wall(body)
        self._decision(body)

    def _check_ctl(self, parsed: ParsedKey, body: dict) -> None:
        from tasknet.model.faults import FaultError, check_delay

        action = CTL_ACTIONS.get(body.get("action")) if isinstance(body.get("action"), str) else None
        if action is None:
            raise BadMessage(f"ctl action must be one of {', '.join(CTL_ACTIONS)}")
        peer = body.setdefault("peer", "")
        if not isinstance(peer, str) or (peer and not is_role(peer.split("/"))):
            raise BadMessage("ctl peer must be a role name")
        if action.needs_peer and not peer:
            raise BadMessage(f"ctl {body['action']} needs a peer")
        tick = body.setdefault("tick", -1)
        if type(tick) is not int or not -1 <= tick <= self.horizon or (action.name == "hold" and tick < 0):
            raise BadMessage(f"ctl tick must be a tick of the run (0..{self.horizon}), got {tick!r}")
        try:
            check_delay(body.get("ms"), body.get("jitter_ms"), body.get("loss"))
        except FaultError as exc:
            raise BadMessage(f"ctl {exc}") from None
        if action.name == "plan":
            body["rules"] = self._plan_part(body.get("part"), body.get("text"))

    def _plan_part(self, part: object, text: object) -> tuple:
        """A live amendment's rules: a part of model/plan.PARTS' kinds, its text read and checked as plan.json's."""
        from tasknet.model.plan import KIND_OF_PART

        kind = KIND_OF_PART.get(part) if isinstance(part, str) else None
        if kind is None:
            raise BadMessage(f"ctl plan part must be one of {', '.join(KIND_OF_PART)}")
        if not isinstance(text, str) or len(text) > MAX_PLAN_TEXT:
            raise BadMessage(f"ctl plan text must be a string of at most {MAX_PLAN_TEXT} characters")
        try:
            rules = kind.parse(text)
            kind.check_part(rules, self.n_sensors, self.horizon + 1)
        except ValueError as exc:
            raise BadMessage(f"ctl plan {exc}") from None
        return rules

    def _check_tel(self, parsed: ParsedKey, body: dict) -> None:
        role = body.get("role")
        if role != parsed.role:
            raise BadMessage("role in payload does not match key")
        kind, entity, raw = body.get("rows"), body.get("entity"), body.get("t")
        if type(kind) is not str or kind not in TEL_KINDS:
            raise BadMessage(f"tel kind must be one of {', '.join(TEL_KINDS)}")
        # a sensor logs its own estimate and its events, nothing of anyone else's
        if not role.startswith("sensor/") or entity not in (_own_entity(role), entities.EVENTS):
            raise BadMessage("tel entity is not the sender's")
        if type(raw) is not bytes or len(raw) % 8 or not 0 < len(raw) // 8 <= TEL_ROWS_MAX:
            raise BadMessage(f"tel t must be 1..{TEL_ROWS_MAX} int64")
        ticks = np.frombuffer(raw, dtype=I8)
        if ticks.min() < 0 or ticks.max() > self.horizon + 1:
            raise BadMessage("tel tick out of range")
        body["t"] = ticks
        floats = TEL_KINDS[kind]
        if floats:
            self._vector(body, "vals", floats * len(ticks))
            body["vals"] = body["vals"].reshape(len(ticks), floats) if floats > 1 else body["vals"]
            return
        rows = body.get("vals")
        if type(rows) is not list or len(rows) != len(ticks) or not all(
                type(r) is list and len(r) == 2 and all(type(f) is str and len(f) <= TEL_TEXT_MAX for f in r)
                for r in rows):
            raise BadMessage("tel text rows must be [text, level] pairs")

    def _check_health(self, parsed: ParsedKey, body: dict) -> None:
        if body.get("role") != parsed.role:
            raise BadMessage("role in payload does not match key")
        if type(body.get("t")) is not int:
            raise BadMessage("t must be an int")
        stats = body.get("stats")
        if not isinstance(stats, dict) or len(stats) > 64 or not all(
                isinstance(k, str) and (v is None or isinstance(v, (int, float, str))) for k, v in stats.items()):
            raise BadMessage("stats must be a small map of numbers")


def _own_entity(role: str) -> str | None:
    """A relaying sensor's own Rerun entity (bus/entities.py), None for a role that is no sensor."""
    tail = role[len("sensor/"):]
    return entities.sensor(int(tail)) if role.startswith("sensor/") and tail.isdigit() else None
