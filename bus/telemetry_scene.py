"""The static part of the Rerun recording (task balls, references, sensor graph) and its layout."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from tasknet.model.system import Scenario

BALL_COLOR = (60, 120, 220)
SCHEDULED_COLOR = (220, 60, 60)
NODE_COLOR = (180, 180, 180)
DEAD_COLOR = (40, 40, 40)
# emulated hosts (--hosts): one colour each (tab10 without its red, which marks s(t))
HOST_COLORS = [(31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194),
               (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def graph_nodes(rr: Any, sc: Scenario, current: int | None = None, dead: set[int] = frozenset(),
                hosts: list[str] | None = None) -> Any:
    """GraphNodes of the sensor network; `current` (1-based) is s(t), dead nodes are dark.

    hosts: each sensor's emulated host (in id order): the node takes its host's colour and name."""
    ids = [str(i + 1) for i in range(sc.n_sensors)]
    names = sorted(set(hosts), key=lambda h: (len(h), h)) if hosts else []
    colors = []
    for i in range(1, sc.n_sensors + 1):
        if i in dead:
            colors.append(DEAD_COLOR)
        elif i == current:
            colors.append(SCHEDULED_COLOR)
        elif hosts:
            colors.append(HOST_COLORS[names.index(hosts[i - 1]) % len(HOST_COLORS)])
        else:
            colors.append(NODE_COLOR)
    labels = [f"{i} {hosts[int(i) - 1]}" for i in ids] if hosts else ids
    return rr.GraphNodes(ids, labels=labels, colors=colors, positions=sc.positions * 100.0)


def graph_edges(rr: Any, sc: Scenario, cut: set[frozenset[int]] = frozenset()) -> Any:
    """GraphEdges of the links in use: a cut link (tasknet cut, 1-based ids) is left out while it is cut."""
    return rr.GraphEdges([(str(i + 1), str(j + 1)) for i, j in sc.edges if frozenset((i + 1, j + 1)) not in cut],
                         graph_type="undirected")


FAULT_MARKS = "plots/error/faults"


def scene(sc: Scenario) -> list[tuple[str, Callable[[Any], Any]]]:
    """Static entities.  The graph's nodes and edges are temporal (graph_nodes at each change of s(t)
    or of the live set, graph_edges at each cut or heal): static data would hide every later change."""
    centers = np.asarray(sc.ball_centers)[:, :2]
    radii = np.asarray(sc.ball_radii)
    refs = [np.asarray(ref.r)[:, :2] for ref in sc.references]
    return [
        ("world/balls", lambda rr: rr.Ellipses2D(centers=centers, half_sizes=np.column_stack([radii, radii]),
                                                 labels=[f"ball {k}" for k in range(len(radii))],
                                                 colors=[BALL_COLOR] * len(radii))),
        ("world/references", lambda rr: rr.LineStrips2D(refs, colors=[(120, 120, 120)] * len(refs))),
        # faults the launcher applied, marked on the error plot at the estimation error of that tick
        (FAULT_MARKS, lambda rr: rr.SeriesPoints(colors=[(230, 60, 60)], markers=[rr.components.MarkerShape.Cross],
                                                 names=["fault applied"], marker_sizes=[6.0])),
    ]


def plane_bounds(sc: Scenario, margin: float = 0.1) -> tuple[list[float], list[float]]:
    """The box holding every ball and reference (the controlled ball starts enormous: chi(0) ~ 1e6)."""
    pts = [np.asarray(sc.ball_centers)[:, :2] - sc.ball_radii[:, None], np.asarray(sc.ball_centers)[:, :2]
           + sc.ball_radii[:, None]] + [np.asarray(ref.r)[:, :2] for ref in sc.references]
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = (hi - lo) * margin
    return [float(lo[0] - pad[0]), float(hi[0] + pad[0])], [float(lo[1] - pad[1]), float(hi[1] + pad[1])]


def blueprint(rr: Any, sc: Scenario) -> Any:
    import rerun.blueprint as rrb

    x_range, y_range = plane_bounds(sc)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="state plane", origin="world",
                              visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range)),
            rrb.Vertical(
                rrb.TimeSeriesView(name="errors", origin="plots/error"),
                rrb.TimeSeriesView(name="event-triggered bound", origin="plots/bound"),
            ),
            rrb.Vertical(
                rrb.GraphView(name="sensor network", origin="network"),
                rrb.TextLogView(name="events", origin="events"),
            ),
            column_shares=[2, 2, 1],
        ),
        rrb.TimePanel(timeline="tick", play_state="following"),
        collapse_panels=True,
    )
