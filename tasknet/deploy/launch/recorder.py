"""The launcher's own Zenoh session: truth x(t) and the center's status give the live errors and progress.

It also tracks every node's liveliness token and health report (for `tasknet
status` and for supervision) and reports each change of the live sensor set
(connectivity, collective detectability).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from tasknet.bus import codec, entities
from tasknet.bus.records import RecordWriter
from tasknet.bus.runtime import log_event, scenario_codec
from tasknet.bus.session import WAKE, BusNode, Handshake, lease_ms
from tasknet.bus.telemetry import Telemetry
from tasknet.bus.telemetry_scene import graph_edges, graph_nodes
from tasknet.deploy.launch.cluster import RunProcesses
from tasknet.model.certificate import TOLERANCE, switch_check
from tasknet.model.membership import membership_report
from tasknet.model.switching import CAUSES, EVENT

log = logging.getLogger("tasknet.up")

RECORDER = "recorder"
MEMBERSHIP_SETTLE_S = 0.3   # report a change of the live set once it has held this long (tokens flap on resume)
TRUTH_KEPT = 2000           # ticks of x(t) kept to score the sensors' reported estimates
COLOURS_EVERY_S = 0.5       # the graph's colours (each sensor's own error) change at most this often
TRAIL_TICKS, TRAIL_EVERY = 300, 3   # the state plane's trails of x and xhat_s: a point every 3 ticks


class Recorder:
    """The launcher's own session: truth x(t) and the center's status give the live errors and progress."""

    def __init__(self, cluster: RunProcesses) -> None:
        sc = cluster.sc
        self.sc = sc
        self.keys = cluster.keys
        place = cluster.placement(RECORDER)
        self.node = BusNode(self.keys, RECORDER, mode=place.mode, connect=place.connect, listen=place.listen,
                         links_only=place.links_only, lease=lease_ms(sc.n_sensors), credentials=cluster.credentials)
        self.codec = scenario_codec(self.keys, sc)
        self.telemetry = Telemetry(cluster.rerun_url, cluster.run_id, send_properties=True)
        self.node.subscribe(self.keys.status_all())
        self.node.subscribe(self.keys.x_all())
        self.node.subscribe(self.keys.health_all())
        if self.telemetry.enabled:
            self.node.subscribe(self.keys.tel_all())   # the sensors' rows (bus/telemetry.RelayedTelemetry)
        self.node.token(self.keys.alive(RECORDER))
        self.events = RecordWriter(cluster.records / "launcher" / "events", batch_rows=1)
        self.health: dict[str, dict] = {}
        self.live_sensors: set[int] = set()     # from liveliness tokens (0-based)
        self.sensors_seen = False               # some sensor's token has been seen (tick 0 needs them all)
        self.gone_since: dict[str, float] = {}  # plant / center: when their token went (they hold the run)
        self._sensor_gone: dict[str, float] = {}   # sensors whose token is gone: since when
        self.plant_tick = -1                    # the newest x(t) the plant has published
        self.plant_moved_at = time.monotonic()  # when plant_tick last grew
        self._membership_changed = False
        self._changed_at = 0.0
        self.membership: list[dict] = []        # the report after each change (tick, live, connected, ...)
        hosts = cluster.opts.hosts
        self.hosts = [hosts.host_of(f"sensor/{i}") for i in range(1, sc.n_sensors + 1)] if hosts else None
        self.cut: set[frozenset[int]] = set()   # links cut now (tasknet cut), drawn without them
        self.node.watch(self.keys.alive_all(), self._on_token)
        self.handshake = Handshake(self.node, [], {"plant", "center"}, codec.hello(RECORDER))
        self.x: dict[int, np.ndarray] = {}
        self.status: dict[int, dict] = {}
        self.last_tick = -1
        self.period_s = cluster.opts.period_s
        self.realtime = self.period_s is not None
        self._t0 = float("inf")   # realtime: the wall time of tick 0, as early as an x(t) says (it left at t0 + t P)
        self.first_status_at: float | None = None
        self.est_error = float("nan")
        self.dropped = 0
        self.current_s: int | None = None
        self.last_status: dict = {}
        self.complete = False    # the center said done: tokens that go now are the run ending
        self.truth: dict[int, np.ndarray] = {}          # x(t) of the last TRUTH_KEPT ticks
        self.sensor_errors: dict[int, float] = {}      # 1-based id -> ||xhat_i - x|| of its last report
        self._colours_at = 0.0
        self._errors_new = False
        self._trails: dict[str, deque] = {"x": deque(maxlen=TRAIL_TICKS // TRAIL_EVERY),
                                          "xhat_s": deque(maxlen=TRAIL_TICKS // TRAIL_EVERY)}
        self.bound = cluster.opts.bound or sc.bound_kind
        self.violated_at: int | None = None     # the first tick whose ||xhat_s - x|| exceeded chi
        self.unsafe: list[int] = []             # event switches with x(t) outside the target ball

    def _on_token(self, key: str, alive: bool) -> None:   # from pump(): note the change, reported later
        role = self.keys.role_of_token(key)
        if role in ("plant", "center"):
            if alive:
                self.gone_since.pop(role, None)
            else:
                self.gone_since.setdefault(role, time.monotonic())
        if role.startswith("sensor/") and role[7:].isascii() and role[7:].isdigit():
            self.sensors_seen = True
            (self.live_sensors.add if alive else self.live_sensors.discard)(int(role[7:]) - 1)
            if alive:
                self._sensor_gone.pop(role, None)
            else:
                self._sensor_gone.setdefault(role, time.monotonic())
            self._membership_changed = True
            self._changed_at = time.monotonic()

    def stats_of(self, role: str) -> dict:
        """What role's last health report said of it (empty before its first)."""
        return self.health.get(role, {}).get("stats", {})

    def reached(self) -> int:
        """The tick the run has reached, scripted faults' clock: the center's (its status and x(t) both seen); in
        realtime the wall clock's (tick t spans [t0 + t P, t0 + (t + 1) P), t0 as the plant's x(t) show it) if it is
        further on -- a partition of the center's host, or the plant's, stops their ticks reaching here, not the
        run's clock."""
        if not self.realtime:
            return self.last_tick
        wall = int((time.time() - self._t0) // self.period_s) if self._t0 < float("inf") else -1
        return max(self.last_tick, self.plant_tick, min(wall, self.sc.horizon))

    def sensor_gone_at(self, role: str) -> float | None:
        """When sensor `role`'s token went (None: it is up, or was never seen)."""
        return self._sensor_gone.get(role)

    def event(self, t: int, text: str, level: str = "INFO", action: str | None = None,
              target: str | None = None) -> None:
        log_event(log, self.events, self.telemetry, "launcher", t, text, level, action, target)
        if action and np.isfinite(self.est_error):
            self.telemetry.scalar(entities.FAULT_MARKS, t, self.est_error)
            self.telemetry.scalar(f"{entities.LOG10}/faults", t, _log10(self.est_error))

    def check_membership(self, finished: Callable[[], set[int]]) -> None:
        """After tick 0, every change of the live sensor set: connectivity and collective detectability.

        finished(): sensors (0-based) whose process ended normally (the run is over for them, not a fault)."""
        if not self._membership_changed or self.first_status_at is None or self.complete:
            return
        if time.monotonic() - self._changed_at < MEMBERSHIP_SETTLE_S:
            return
        self._membership_changed = False
        live = set(self.live_sensors) | finished()
        previous = set(self.membership[-1]["live"]) if self.membership else None
        report = membership_report(self.sc, live)
        t = max(self.last_tick, 0)
        ids = {i + 1 for i in live}
        if previous is not None and ids == previous:
            return
        change = "" if previous is None else \
            "".join(f" sensor/{i} gone;" for i in sorted(previous - ids)) + \
            "".join(f" sensor/{i} back;" for i in sorted(ids - previous))
        self.membership.append({"t": t, **report.as_dict()})
        self.event(t, f"membership:{change} {len(live)}/{self.sc.n_sensors} sensors live, graph "
                      f"{'connected' if report.connected else f'split in {report.components} parts'}, "
                      f"{'collectively detectable' if report.detectable else 'NOT collectively detectable'} "
                      f"(rho(A - G'C') = {report.detectability_radius:.4g})",
                   "INFO" if report.connected and report.detectable else "WARN")
        self._graph(t, set(range(1, self.sc.n_sensors + 1)) - ids)
        if previous is None:
            self.show_links(self.cut, 0)
        self.telemetry.scalar(entities.LIVE_SENSORS, t, float(len(live)))

    def _plot(self, t: int, x: np.ndarray, st: dict, tracking: float) -> None:
        """The errors (linear and log10), the bound's f and g, the target radius, and the trails."""
        tel, sc = self.telemetry, self.sc
        tel.scalar(entities.ESTIMATION, t, self.est_error)
        tel.scalar(entities.TRACKING, t, tracking)
        target = min(int(st["eta"]) + 1, sc.n_stages)
        for name, value in (("estimation", self.est_error), ("tracking", tracking), ("f", st["f"]),
                            ("g", st["phi"] + float(np.linalg.norm(st["r"] - sc.ball_centers[target]))),
                            ("target_radius", float(sc.ball_radii[target]))):
            tel.scalar(f"{entities.LOG10}/{name}", t, _log10(value))
        if t % TRAIL_EVERY == 0 and sc.n >= 2:
            for name, point in (("x", x), ("xhat_s", st["xhat_s"])):
                self._trails[name].append(np.asarray(point, dtype=float)[:2])
                if len(self._trails[name]) > 1:
                    tel.strip(entities.trail(name), t, np.array(self._trails[name]))

    def _certificate(self, t: int, x: np.ndarray, st: dict) -> None:
        """The truth against the center's certificate, as the ticks come (model/certificate.py does it exactly at
        the end): WARN at the first tick whose chi was false and at each event switch with x outside its ball."""
        chi = float(st["chi"])
        if np.isfinite(chi) and chi >= 0:
            if self.est_error > chi * (1 + TOLERANCE) + 1e-12 and self.violated_at is None:
                self.violated_at = t
                self.event(t, f"certificate violated: ||xhat_s - x|| = {self.est_error:.4g} > chi = {chi:.4g} "
                              f"(x{self.est_error / chi if chi else float('inf'):.3g}); the {self.bound} bound does "
                              "not hold for this run's network", "WARN")
            if self.telemetry.enabled and chi > 0 and self.est_error > 0:
                self.telemetry.scalar(f"{entities.CERTIFICATE}/log10_ratio", t, float(np.log10(self.est_error / chi)))
                self.telemetry.scalar(f"{entities.CERTIFICATE}/zero", t, 0.0)
        if int(st["cause"]) == EVENT:
            to = min(int(st["eta"]) + 1, self.sc.n_stages)
            check = switch_check(self.sc, t, to, CAUSES[EVENT], x)
            if not check["inside"]:
                self.unsafe.append(t)
                self.event(t, f"UNSAFE switch by event: x is {check['distance']:.4g} from ball {to}'s centre, "
                              f"radius {check['radius']:.4g} (margin {check['margin']:.4g}): Algorithm 1 moved on "
                              "on a false certificate", "WARN")

    def _score(self, body: dict) -> None:
        """A sensor's report of its estimate: its own error against the truth of that tick."""
        stats, role = body.get("stats", {}), body.get("role", "")
        t, packed = stats.get("xhat_t"), stats.get("xhat")
        if not self.telemetry.enabled or not role.startswith("sensor/") or not isinstance(packed, str) \
                or t not in self.truth:
            return
        try:
            xhat = np.array([float(v) for v in packed.split(",")])
        except ValueError:
            return
        x = self.truth[t]
        if xhat.shape == x.shape:
            self.sensor_errors[int(role[7:])] = float(np.linalg.norm(xhat - x))
            self._errors_new = True

    def _graph(self, t: int, dead: set[int] | None = None) -> None:
        """The graph's nodes at tick t: s(t) larger, each sensor coloured by its own error, the dead dark."""
        if dead is None:
            dead = {i for i in range(1, self.sc.n_sensors + 1) if i - 1 not in self.live_sensors}
        s, errors = self.current_s, dict(self.sensor_errors)
        self.telemetry.at(entities.NETWORK, t, lambda rr: graph_nodes(rr, self.sc, s, dead, self.hosts, errors))
        self._colours_at, self._errors_new = time.monotonic(), False

    def show_links(self, cut: set[frozenset[int]], t: int | None = None) -> None:
        """The graph's edges in Rerun from tick t (default: now) on: those of cut links left out."""
        self.cut = set(cut)
        edges = set(self.cut)
        self.telemetry.at(entities.NETWORK, max(self.last_tick, 0) if t is None else t,
                          lambda rr: graph_edges(rr, self.sc, edges))

    def pump(self, timeout: float, budget_s: float = 0.02, stop_at: int | None = None) -> int:
        """Handle what has arrived, for at most budget_s: a flood must not starve supervision; and no further
        than tick stop_at (a scripted fault's: it is applied there, not a few ticks on).  Returns how many
        samples came."""
        item = self.node.get(timeout)
        until = time.monotonic() + budget_s
        came = 0
        while item is not None:
            came += 1
            key, payload = item
            if key == WAKE:
                item = self.node.get(0)
                continue
            try:
                msg = self.codec.decode(key, payload)
            except codec.BadMessage as exc:
                self.dropped += 1
                if self.dropped % 100 == 1:
                    log.warning("recorder: dropped invalid message on %s: %s (%d so far)", key[-60:], exc,
                                self.dropped)
            else:
                self._on(msg)
            if time.monotonic() > until or (stop_at is not None and self.reached() >= stop_at):
                break
            item = self.node.get(0)
        return came

    def _on(self, msg: codec.Message) -> None:
        if msg.hello:
            self.handshake.heard(msg.body["role"])
        elif msg.kind == "health":
            self.health[msg.body["role"]] = msg.body
            self._score(msg.body)
        elif msg.kind == "tel":
            body = msg.body
            self.telemetry.forward(body["rows"], body["entity"], body["t"], body["vals"])
            return
        elif msg.kind == "x":
            self.x[msg.t] = msg.body["x"]
            self.truth[msg.t] = msg.body["x"]
            self.truth.pop(msg.t - TRUTH_KEPT, None)
            if msg.t > self.plant_tick:
                self.plant_tick, self.plant_moved_at = msg.t, time.monotonic()
            if self.realtime:
                self._t0 = min(self._t0, time.time() - msg.t * self.period_s)
        elif msg.kind == "status":
            if self.first_status_at is None:
                self.first_status_at = time.monotonic()
                self.telemetry.go.set()
                log_static_scene(self)   # the balls, references and layout from the first batch on (live views)
            self.status[msg.t] = msg.body
            self.complete = self.complete or msg.body["done"]
        for t in sorted(set(self.x) & set(self.status)):
            self._tick(t, self.x.pop(t), self.status.pop(t))

    def _tick(self, t: int, x: np.ndarray, st: dict) -> None:
        tel = self.telemetry
        self.est_error = float(np.linalg.norm(st["xhat_s"] - x))
        tracking = float(np.linalg.norm(x - st["r"]))
        self._certificate(t, x, st)
        if tel.enabled:
            self._plot(t, x, st, tracking)
        if st["s"] != self.current_s:
            self.current_s = st["s"]
            tel.text(entities.EVENTS, t, f"s(t) = sensor {st['s']}")
            self._graph(t)
        elif self._errors_new and time.monotonic() - self._colours_at >= COLOURS_EVERY_S:
            self._graph(t)
        tel.end_tick()
        self.last_tick = max(self.last_tick, t)
        self.last_status = st

    def drain(self, quiet_s: float = 0.3, limit_s: float = 5.0) -> None:
        """Handle what is still coming (the sensors' last relayed rows, sent as they stop) until it has been
        quiet for quiet_s."""
        until = time.monotonic() + limit_s
        while time.monotonic() < until and self.pump(quiet_s, budget_s=1.0):
            pass

    def close(self) -> None:
        try:
            self.events.close()
            self.telemetry.close()
        finally:
            self.node.close()


def log_static_scene(rec: Recorder, final: bool = False) -> None:
    """Task balls, references and the layout (final: only the layout, its time series spanning the run)."""
    from tasknet.bus.telemetry_scene import blueprint, scene

    if not final:
        for entity, factory in scene(rec.sc):
            rec.telemetry.static(entity, factory)
    last = rec.last_tick if final else None
    rec.telemetry.blueprint(lambda rr: blueprint(rr, rec.sc, last))


def _log10(value: float) -> float:
    return float(np.log10(value)) if value > 0 and np.isfinite(value) else float("nan")
