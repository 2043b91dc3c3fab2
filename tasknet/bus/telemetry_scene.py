"""The static part of the Rerun recording (task balls, references, sensor graph) and its layout."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from tasknet.bus import entities
from tasknet.model.system import Scenario

BALL_COLOR = (60, 120, 220)
SCHEDULED_COLOR = (220, 60, 60)
NODE_COLOR = (180, 180, 180)
DEAD_COLOR = (40, 40, 40)
# emulated hosts (--hosts): one colour each (tab10 without its red, which marks s(t))
HOST_COLORS = [(31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194),
               (127, 127, 127), (188, 189, 34), (23, 190, 207)]


ERROR_SCALE = (1e-4, 1e2)   # estimation errors coloured from green (at or below) to red (at or above), log scale
NODE_RADIUS, SCHEDULED_RADIUS = 6.0, 11.0


def error_color(err: float) -> tuple[int, int, int]:
    """green -> yellow -> red along log10 of the error between ERROR_SCALE's ends."""
    lo, hi = np.log10(ERROR_SCALE)
    x = float(np.clip((np.log10(max(err, 1e-300)) - lo) / (hi - lo), 0.0, 1.0)) if np.isfinite(err) else 1.0
    return (int(255 * min(1.0, 2 * x)), int(200 * min(1.0, 2 * (1 - x))), 40)


def graph_nodes(rr: Any, sc: Scenario, current: int | None = None, dead: set[int] = frozenset(),
                hosts: list[str] | None = None, errors: dict[int, float] | None = None) -> Any:
    """GraphNodes of the sensor network; `current` (1-based) is s(t), drawn larger; dead nodes are dark.

    errors: each sensor's own estimation error ||xhat_i - x||, which colours it (error_color); a sensor
    with none yet takes its host's colour (hosts: each sensor's emulated host, in id order, also in its
    label), else grey."""
    ids = [str(i + 1) for i in range(sc.n_sensors)]
    names = sorted(set(hosts), key=lambda h: (len(h), h)) if hosts else []
    errors = errors or {}
    colors = []
    for i in range(1, sc.n_sensors + 1):
        if i in dead:
            colors.append(DEAD_COLOR)
        elif i in errors:
            colors.append(error_color(errors[i]))
        elif hosts:
            colors.append(HOST_COLORS[names.index(hosts[i - 1]) % len(HOST_COLORS)])
        elif i == current:
            colors.append(SCHEDULED_COLOR)
        else:
            colors.append(NODE_COLOR)
    labels = [f"{i} {hosts[int(i) - 1]}" for i in ids] if hosts else ids
    labels = [f"{lab} s(t)" if k + 1 == current else lab for k, lab in enumerate(labels)]
    radii = [SCHEDULED_RADIUS if i == current else NODE_RADIUS for i in range(1, sc.n_sensors + 1)]
    return rr.GraphNodes(ids, labels=labels, colors=colors, radii=radii, positions=sc.positions * 100.0,
                         show_labels=False)


def graph_edges(rr: Any, sc: Scenario, cut: set[frozenset[int]] = frozenset()) -> Any:
    """GraphEdges of the links in use: a cut link (tasknet cut, 1-based ids) is left out while it is cut."""
    return rr.GraphEdges([(str(i + 1), str(j + 1)) for i, j in sc.edges if frozenset((i + 1, j + 1)) not in cut],
                         graph_type="undirected")


def scene(sc: Scenario) -> list[tuple[str, Callable[[Any], Any]]]:
    """Static entities.  The graph's nodes and edges are temporal (graph_nodes at each change of s(t)
    or of the live set, graph_edges at each cut or heal): static data would hide every later change."""
    centers = np.asarray(sc.ball_centers)[:, :2]
    radii = np.asarray(sc.ball_radii)
    refs = [np.asarray(ref.r)[:, :2] for ref in sc.references]
    def fault_marks(rr: Any) -> Any:   # faults the launcher applied, marked at the estimation error of their tick
        return rr.SeriesPoints(colors=[(230, 60, 60)], markers=[rr.components.MarkerShape.Cross],
                               names=["fault applied"], marker_sizes=[6.0])

    def line(color: tuple[int, int, int], label: str) -> Callable[[Any], Any]:
        return lambda rr: rr.SeriesLines(colors=[color], names=[label], widths=[1.5])

    return [
        (entities.BALLS, lambda rr: rr.Ellipses2D(centers=centers, half_sizes=np.column_stack([radii, radii]),
                                                 labels=[f"ball {k}" for k in range(len(radii))],
                                                 colors=[BALL_COLOR] * len(radii))),
        (entities.REFERENCES, lambda rr: rr.LineStrips2D(refs, colors=[(120, 120, 120)] * len(refs))),
        (entities.FAULT_MARKS, fault_marks),
        (f"{entities.LOG10}/faults", fault_marks),
        *((f"{entities.LOG10}/{name}", line(color, label)) for name, color, label in SERIES),
        *((f"{entities.CERTIFICATE}/{name}", line(color, label)) for name, color, label in CERTIFICATE_SERIES),
        *((entities.trail(name), (lambda rr, c=color: rr.LineStrips2D.from_fields(
            colors=[c], radii=rr.components.Radius.ui_points(2.0)))) for name, color in TRAILS),
    ]


# log10 series: (entity under entities.LOG10, colour, legend)
SERIES = (("estimation", (255, 160, 40), "estimation error of s(t)"), ("tracking", (90, 160, 255), "tracking error"),
          ("target_radius", (235, 235, 235), "target radius R"), ("f", (200, 90, 230), "f(t)"),
          ("g", (60, 200, 170), "g(t) = phi + ||r - c||"))
CERTIFICATE_SERIES = (("log10_ratio", (255, 90, 90), "log10 ||xhat_s - x|| / chi"),
                      ("zero", (235, 235, 235), "0: chi exactly met"))
TRAILS = (("x", (235, 235, 235)), ("xhat_s", (255, 160, 40)))   # the true state, and s(t)'s estimate of it


def plane_bounds(sc: Scenario, margin: float = 0.1) -> tuple[list[float], list[float]]:
    """The box holding every ball and reference (the controlled ball starts enormous: chi(0) ~ 1e6)."""
    pts = [np.asarray(sc.ball_centers)[:, :2] - sc.ball_radii[:, None], np.asarray(sc.ball_centers)[:, :2]
           + sc.ball_radii[:, None]] + [np.asarray(ref.r)[:, :2] for ref in sc.references]
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = (hi - lo) * margin
    return [float(lo[0] - pad[0]), float(hi[0] + pad[0])], [float(lo[1] - pad[1]), float(hi[1] + pad[1])]


def blueprint(rr: Any, sc: Scenario, last_tick: int | None = None) -> Any:
    """The layout: the state plane over the sensor graph | log10 errors, log10 bound and the event log.

    last_tick: the time series span ticks 0..last_tick (the run's end; default: the horizon)."""
    import rerun.blueprint as rrb

    x_range, y_range = plane_bounds(sc)
    end = sc.horizon - 1 if last_tick is None else max(int(last_tick), 1)
    span = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seq=0),
                                                  end=rrb.TimeRangeBoundary.absolute(seq=end)))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="state plane: x (white) and xhat_s (orange) trails, O(xhat_s, chi)",
                                  origin=entities.WORLD,
                                  visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range)),
                rrb.GraphView(name="sensor network: colour = own estimation error (green 1e-4 .. red 1e2), "
                                   "larger = s(t), dark = dead", origin=entities.NETWORK),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="log10 errors against log10 target radius", origin=entities.LOG10,
                                   contents=[f"$origin/{e}" for e in ("estimation", "tracking", "target_radius",
                                                                      "faults")], axis_x=span),
                rrb.TimeSeriesView(name="log10 event-triggered bound: f(t), g(t), target radius", origin=entities.LOG10,
                                   contents=[f"$origin/{e}" for e in ("f", "g", "target_radius")], axis_x=span),
                rrb.TimeSeriesView(name="certificate: log10 ||xhat_s - x|| / chi (above 0: chi was false)",
                                   origin=entities.CERTIFICATE, axis_x=span),
                rrb.TextLogView(name="events", origin=entities.EVENTS),
                row_shares=[2, 2, 1.5, 1.3],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="tick", play_state="following", state="collapsed"),   # (the plots get the room)
        collapse_panels=True,
    )
