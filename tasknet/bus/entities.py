"""Rerun entity paths: one place for every path a process logs to, as bus/keys.py is for Zenoh keys.

The blueprint (bus/telemetry_scene.py) lays its views over these roots: the state plane under WORLD, the
sensor graph at NETWORK, the series under PLOTS, the event log at EVENTS.
"""

from __future__ import annotations

WORLD = "world"                              # the state plane
BALLS = f"{WORLD}/balls"
REFERENCES = f"{WORLD}/references"
X = f"{WORLD}/x"                             # the plant's true state
XHAT_S = f"{WORLD}/xhat_s"                   # the estimate the center uses
R = f"{WORLD}/r"                             # the reference
CONTROLLED_BALL = f"{WORLD}/controlled_ball"  # O(xhat_s(t), chi(t)), Definition 3.1
NETWORK = "network"                          # the sensor graph (nodes coloured by their own error, edges in use)
EVENTS = "events"                            # the text log: switches, failovers, faults

PLOTS = "plots"
BOUND = f"{PLOTS}/bound"                     # f, g, chi, phi, target_radius
ERROR = f"{PLOTS}/error"
ESTIMATION = f"{ERROR}/estimation"
TRACKING = f"{ERROR}/tracking"
FAULT_MARKS = f"{ERROR}/faults"              # faults applied, marked at the estimation error of their tick
LIVE_SENSORS = f"{PLOTS}/network/live_sensors"
LOG10 = f"{PLOTS}/log10"                     # errors and bounds as log10 series (they fall over five decades)
CERTIFICATE = f"{PLOTS}/certificate"         # log10(||xhat_s - x|| / chi) and its zero line: above it, chi was false


def sensor(i: int) -> str:
    """Sensor i's own estimate (1-based)."""
    return f"{WORLD}/sensors/{i}"


def trail(name: str) -> str:
    """The last ticks of x or xhat_s as a line."""
    return f"{WORLD}/trail/{name}"


def bound(name: str) -> str:
    return f"{BOUND}/{name}"
