"""The static part of the Rerun recording (task balls, references, sensor graph) and its layout."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from model.system import Scenario

BALL_COLOR = (60, 120, 220)
SCHEDULED_COLOR = (220, 60, 60)
NODE_COLOR = (180, 180, 180)


def graph_nodes(rr: Any, sc: Scenario, current: int | None = None, dead: set[int] = frozenset()) -> Any:
    """GraphNodes of the sensor network; `current` (1-based) is s(t), dead nodes are dark."""
    ids = [str(i + 1) for i in range(sc.n_sensors)]
    colors = []
    for i in range(1, sc.n_sensors + 1):
        if i in dead:
            colors.append((40, 40, 40))
        elif i == current:
            colors.append(SCHEDULED_COLOR)
        else:
            colors.append(NODE_COLOR)
    return rr.GraphNodes(ids, labels=ids, colors=colors, positions=sc.positions * 100.0)


def scene(sc: Scenario) -> list[tuple[str, Callable[[Any], Any]]]:
    centers = np.asarray(sc.ball_centers)[:, :2]
    radii = np.asarray(sc.ball_radii)
    refs = [np.asarray(ref.r)[:, :2] for ref in sc.references]
    edges = [(str(i + 1), str(j + 1)) for i, j in sc.edges]
    return [
        ("world/balls", lambda rr: rr.Ellipses2D(centers=centers, half_sizes=np.column_stack([radii, radii]),
                                                 labels=[f"ball {k}" for k in range(len(radii))],
                                                 colors=[BALL_COLOR] * len(radii))),
        ("world/references", lambda rr: rr.LineStrips2D(refs, colors=[(120, 120, 120)] * len(refs))),
        ("network", lambda rr: graph_nodes(rr, sc, int(sc.schedule[0]) + 1)),
        ("network", lambda rr: rr.GraphEdges(edges, graph_type="undirected")),
    ]


def blueprint(rr: Any, sc: Scenario) -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="state plane", origin="world"),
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
        collapse_panels=True,
    )
