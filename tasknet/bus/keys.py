"""Every Zenoh key expression of tasknet; no key string is written anywhere else.

All keys live under a per-run namespace `tasknet/<run_id>`, so runs never mix.
Sensor ids on the wire are 1-based as in the paper.

    plant/<i>/y/<t>        plant -> sensor i          y_i(t)
    plant/x/<t>            plant -> recorder          true x(t) (never read by center or sensors)
    net/<i>/est/<t>/<l>    sensor i -> neighbours     xbar_{i,l}(t), l < L; l = L: final xhat_i(t) (center)
    net/<i>/dev/<q>        sensor i -> center         its q-th report of a step that was not as the one before
                                                      (what it summed, used, seeded: center/certificate.py)
    net/<i>/head           queryable of sensor i      its newest report's number, asked by the center when it may
                                                      have lost reports (center/certificate.py)
    center/u/<t>           center -> plant            u(t); center/u/start releases tick 0
    center/tick/<t>        center -> sensors          the end of the run (tick(t) = {eta, t_eta, s, s_next}
                                                      valid at t comes with y_i(t), relayed by the plant)
    center/status/<t>      center -> recorder         what the center computed at t
    alive/<role>           liveliness token per process (role = plant, center, sensor/<i>, recorder)
    ready/<role>           liveliness token: this process has heard every sender it reads (a sensor
                           withdraws it while it resynchronises, agents/process.py _rejoin)
    ctl/<role>             launcher -> node           delay / heal that node's outgoing messages
    health/<role>          node -> launcher           tick, degree now, counters (about twice a second)
    tel/<role>             sensor -> launcher         its Rerun rows, relayed into the recording (bus/telemetry.py)
    launcher/control       queryable of the launcher: control requests from other terminals
A key whose <t> chunk is `hello` carries a start-up hello (bus/session.py, handshake).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

HELLO = "hello"
START = "start"


def role_name(role: str, node_id: int | None = None) -> str:
    """'plant', 'center', 'recorder' or 'sensor/<i>'."""
    return f"sensor/{node_id}" if role == "sensor" else role


@dataclass(slots=True)   # (not frozen: a frozen dataclass costs 1 us to build, 5 times a tick)
class ParsedKey:
    kind: str                 # "y", "x", "est", "dev", "head", "u", "tick", "status", "start", "ctl", "health", "tel"
    t: int | None             # None for hello / start
    i: int | None = None      # sensor id of y / est keys
    l: int | None = None      # consensus round of est keys
    hello: bool = False
    role: str | None = None   # ctl / health / tel keys: the node addressed or reporting


class Keys:
    """Key expressions of one run."""

    def __init__(self, run_id: str) -> None:
        if not run_id or any(c in run_id for c in "/*$?#"):
            raise ValueError(f"run id {run_id!r} must be one key chunk")
        self.run_id = run_id
        self.ns = f"tasknet/{run_id}"
        self._ns_slash, self._cut = self.ns + "/", len(self.ns) + 1
        # every data key in one match (a tick brings a sensor five of them): est, y, u/tick/status, x
        number, tick = r"(0|[1-9]\d{0,8})", r"(0|[1-9]\d{0,8}|hello)"
        self._data = re.compile(rf"{re.escape(self.ns)}/(?:net/{number}/est/{tick}/{number}|plant/{number}/y/{tick}"
                               rf"|center/(u|tick|status)/{tick}|plant/x/{tick})", re.ASCII)

    # data keys
    def y(self, i: int, t: int | str) -> str:
        return f"{self.ns}/plant/{i}/y/{t}"

    def x(self, t: int | str) -> str:
        return f"{self.ns}/plant/x/{t}"

    def est(self, i: int, t: int | str, l: int) -> str:
        return f"{self.ns}/net/{i}/est/{t}/{l}"

    def u(self, t: int | str) -> str:
        return f"{self.ns}/center/u/{t}"

    def tick(self, t: int | str) -> str:
        return f"{self.ns}/center/tick/{t}"

    def status(self, t: int | str) -> str:
        return f"{self.ns}/center/status/{t}"

    # subscription patterns
    def y_of(self, i: int) -> str:
        return f"{self.ns}/plant/{i}/y/*"

    def x_all(self) -> str:
        return f"{self.ns}/plant/x/*"

    def est_of(self, j: int, rounds: int) -> str:
        """Neighbour j's consensus iterates.  With L = 1 only round 0 is needed, and the pattern
        leaves out j's final estimate (meant for the center), so Zenoh never sends it here."""
        return f"{self.ns}/net/{j}/est/*/0" if rounds == 1 else f"{self.ns}/net/{j}/est/**"

    def dev(self, i: int, q: int) -> str:
        return f"{self.ns}/net/{i}/dev/{q}"

    def devs(self) -> str:
        return f"{self.ns}/net/*/dev/*"

    def head(self, i: int) -> str:
        return f"{self.ns}/net/{i}/head"

    def heads(self) -> str:
        return f"{self.ns}/net/*/head"

    def finals(self, rounds: int) -> str:
        return f"{self.ns}/net/*/est/*/{rounds}"

    def outputs(self, role: str) -> str:
        """Every data key `role` publishes (its queryable of recent puts answers on it, bus/recovery.py)."""
        if role.startswith("sensor/"):
            return f"{self.ns}/net/{role.split('/', 1)[1]}/**"
        return f"{self.ns}/{role}/**"

    def ctl(self, role: str) -> str:
        return f"{self.ns}/ctl/{role}"

    def ctl_all(self) -> str:
        return f"{self.ns}/ctl/**"

    def health(self, role: str) -> str:
        return f"{self.ns}/health/{role}"

    def health_all(self) -> str:
        return f"{self.ns}/health/**"

    def tel(self, role: str) -> str:
        return f"{self.ns}/tel/{role}"

    def tel_all(self) -> str:
        return f"{self.ns}/tel/**"

    def control(self) -> str:
        return f"{self.ns}/launcher/control"

    def everything(self) -> str:
        return f"{self.ns}/**"

    def u_all(self) -> str:
        return f"{self.ns}/center/u/*"

    def tick_all(self) -> str:
        return f"{self.ns}/center/tick/*"

    def status_all(self) -> str:
        return f"{self.ns}/center/status/*"

    # membership
    def alive(self, role: str) -> str:
        return f"{self.ns}/alive/{role}"

    def alive_all(self) -> str:
        return f"{self.ns}/alive/**"

    def ready(self, role: str) -> str:
        return f"{self.ns}/ready/{role}"

    def ready_all(self) -> str:
        return f"{self.ns}/ready/**"

    def role_of_token(self, key: str) -> str:
        """'tasknet/<run>/alive/sensor/3' -> 'sensor/3'."""
        rest = key[len(self.ns) + 1:]
        return rest.split("/", 1)[1]

    def parse(self, key: str) -> ParsedKey:
        """Split a data key into its parts; raises ValueError for anything that is not one of ours.

        (Every message of a tick passes here: one regular expression parses the data keys, numbers
        without leading zeros and at most 9 digits.)"""
        data = self._data.fullmatch(key)
        if data is not None:
            i, t, l, y_i, y_t, kind, c_t, x_t = data.groups()
            if i is not None:
                return ParsedKey("est", None if t == HELLO else int(t), int(i), int(l), t == HELLO)
            if y_i is not None:
                return ParsedKey("y", None if y_t == HELLO else int(y_t), int(y_i), None, y_t == HELLO)
            if kind is not None:
                return ParsedKey(kind, None if c_t == HELLO else int(c_t), None, None, c_t == HELLO)
            return ParsedKey("x", None if x_t == HELLO else int(x_t), None, None, x_t == HELLO)
        if not key.startswith(self._ns_slash):
            raise ValueError("outside this run's namespace")
        parts = key[self._cut:].split("/")
        if parts == ["center", "u", START]:
            return ParsedKey("start", None)
        if len(parts) == 4 and parts[0] == "net" and parts[2] == "dev" and _number(parts[1]) and _number(parts[3]):
            return ParsedKey("dev", int(parts[3]), int(parts[1]))   # (t: the report's number q)
        if len(parts) == 3 and parts[0] == "net" and parts[2] == "head" and _number(parts[1]):
            return ParsedKey("head", None, int(parts[1]))
        if parts[0] in ("ctl", "health", "tel") and is_role(parts[1:]):
            return ParsedKey(parts[0], None, role="/".join(parts[1:]))
        raise ValueError("unknown key")


def _number(chunk: str) -> bool:
    """A key's number: at most 9 digits, no leading zero."""
    return chunk.isascii() and chunk.isdigit() and len(chunk) <= 9 and (chunk == "0" or chunk[0] != "0")


def is_role(parts: list[str]) -> bool:
    return parts in (["plant"], ["center"]) or (len(parts) == 2 and parts[0] == "sensor" and parts[1].isascii()
                                                and parts[1].isdigit() and len(parts[1]) <= 9)
