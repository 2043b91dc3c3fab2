"""`tasknet.observe(run)`: a read-only live client of a running cluster.

A notebook plotting its own metric, or a bridge to another tool, attaches to a run with the run's `observer`
identity (bus/access.py: it may subscribe to the plant's x(t), the center's u(t) and status, the nodes' health
and liveliness tokens, and the sensors' estimates, and may put, query and declare nothing that reaches a role;
an insecure run needs none) and receives what the roles publish, decoded and checked by the codec the roles
use:

    import tasknet
    for obs in tasknet.observe("runs/20261222-101500-paper-ab12"):
        if obs.kind == "status":
            print(obs.t, obs.body["eta"], obs.body["f"])

Kinds: "x" (plant state), "u" (control input, with the decision it carries), "status" (the center's tick:
eta, s, xhat_s, r, u, f, chi, phi, cause), "switch" (a status whose cause is a switch, once more as its own
kind), "health" (a node's twice-a-second report), "estimate" (a sensor's final estimate, net/<i>/est/<t>/<L>),
"joined" / "left" (a node's liveliness token appeared or went).  The iterator ends after the center's last
status (done), when the launcher is gone, or after `timeout` seconds without a message.  Faults and the
launcher's events are not on the bus: they are in the recording and the run's records.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tasknet.bus.access import OBSERVER

KINDS = ("x", "u", "status", "switch", "health", "joined", "left")   # the default; "estimate" on request
ALL_KINDS = KINDS + ("estimate",)
POLL_S = 0.5            # how often it looks whether the launcher still runs


class ObserveError(RuntimeError):
    """A run that cannot be observed (one line)."""


@dataclass(frozen=True)
class Observation:
    kind: str
    t: int | None      # the tick (None for tokens)
    role: str          # who published it ("plant", "center", "sensor/3")
    body: dict[str, Any]


def observe(run: str | Path | None = None, kinds: Iterable[str] = KINDS, timeout: float | None = 30.0,
            dropped: list[int] | None = None) -> Iterator[Observation]:
    """Observations of a running cluster (a run folder or id; the newest running one by default), as they
    come.  dropped, if given, gets one count per message the codec refused (a malformed message is never
    yielded, and never ends the iteration)."""
    import zenoh

    from tasknet.bus.codec import BadMessage
    from tasknet.bus.keys import Keys
    from tasknet.bus.runtime import scenario_codec
    from tasknet.bus.security import Credentials
    from tasknet.bus.session import zenoh_config
    from tasknet.deploy.cli.remote import ControlError, find_run, launcher_alive
    from tasknet.model.switching import NO_SWITCH
    from tasknet.model.system import ScenarioError, load_scenario

    kinds = set(kinds)
    if not kinds <= set(ALL_KINDS):
        raise ObserveError(f"kinds: {', '.join(sorted(kinds - set(ALL_KINDS)))}: not one of {', '.join(ALL_KINDS)}")
    try:
        path, info = find_run(None if run is None else str(run))
        sc = load_scenario(path / "scenario.toml", check_bounds=False)
    except (ControlError, ScenarioError) as exc:
        raise ObserveError(str(exc)) from None
    keys, endpoint = Keys(info["run_id"]), info.get("endpoint")
    if not endpoint:
        raise ObserveError(f"run {info['run_id']}: run.json names no endpoint to connect to")
    creds = None
    if info.get("credentials"):
        creds = Credentials.for_node(Path(info["credentials"]), OBSERVER, "client", [endpoint],   # (the run's own,
                                     login=info.get("topology", "router") == "router")            # find_run)
    codec = scenario_codec(keys, sc)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    try:
        session = zenoh.open(zenoh_config("client", connect=[endpoint], credentials=creds))
    except zenoh.ZError:
        raise ObserveError(f"run {info['run_id']}: cannot reach it at {endpoint}") from None
    declared = []
    try:
        wanted = {"x": [keys.x_all()], "u": [keys.u_all()], "status": [keys.status_all()],
                  "switch": [keys.status_all()], "health": [keys.health_all()], "estimate": [keys.finals(sc.L)]}
        for key in sorted({k for kind in kinds for k in wanted.get(kind, [])}):
            declared.append(session.declare_subscriber(
                key, lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes()))))
        if kinds & {"joined", "left"}:
            declared.append(session.liveliness().declare_subscriber(
                keys.alive_all(), lambda s: inbox.put((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)),
                history=True))
        quiet_since, looked = time.monotonic(), 0.0
        while True:
            try:
                key, payload = inbox.get(timeout=POLL_S)
            except queue.Empty:
                now = time.monotonic()
                if timeout is not None and now - quiet_since > timeout:
                    return
                if now - looked > 2 * POLL_S:
                    looked = now
                    if not launcher_alive(info):
                        return
                continue
            quiet_since = time.monotonic()
            if isinstance(payload, bool):   # a liveliness token
                kind = "joined" if payload else "left"
                if kind in kinds:
                    yield Observation(kind, None, keys.role_of_token(key), {})
                continue
            try:
                msg = codec.decode(key, payload)
            except BadMessage:
                if dropped is not None:
                    dropped.append(1)
                continue
            if msg.hello:
                continue
            yield from _observations(msg, kinds, NO_SWITCH)
            if msg.kind == "status" and msg.body.get("done"):
                return
    finally:
        for d in declared:
            d.undeclare()
        session.close()


def _observations(msg: Any, kinds: set[str], no_switch: int) -> list[Observation]:
    role = {"x": "plant", "u": "center", "status": "center"}.get(msg.kind) or \
        (f"sensor/{msg.i}" if msg.kind == "est" else str(msg.body.get("role", "")))
    kind = "estimate" if msg.kind == "est" else msg.kind
    out = [Observation(kind, msg.t, role, msg.body)] if kind in kinds else []
    if msg.kind == "status" and "switch" in kinds and msg.body.get("cause", no_switch) != no_switch:
        out.append(Observation("switch", msg.t, role, msg.body))
    return out
