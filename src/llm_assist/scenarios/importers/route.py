"""Mission routes from the logged ego trajectory (nuPlan's ``get_roadblock_ids_from_trajectory``).

Walk the rear-axle points: stay in the last roadblock while it contains the point; otherwise look
among that roadblock's outgoing edges, and failing that the whole map (roadblocks first, then
roadblock connectors); adopt and append a candidate only when it is unique. Containment is strict
(shapely ``within``), as in the reference.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.world.map import Layer, Map


def route_from_trajectory(map_: Map, points: npt.ArrayLike) -> tuple[str, ...]:
    """Ordered roadblock / roadblock-connector ids driven by ``points`` ``(T, 2)`` (rear axle)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return ()
    in_rb = map_.objects_at_points(Layer.ROADBLOCK, pts)
    in_rbc = map_.objects_at_points(Layer.ROADBLOCK_CONNECTOR, pts)
    ids: list[str] = []
    last: str | None = None
    for k in range(len(pts)):
        here = set(in_rb[k]) | set(in_rbc[k])
        if last is not None and last in here:
            continue
        candidates: list[str] = []
        if last is not None:
            candidates = [o for o in map_.roadblocks[last].outgoing if o in here]
        if not candidates:
            candidates = in_rb[k] or in_rbc[k]
        if len(candidates) == 1:
            last = candidates[0]
            if not ids or ids[-1] != last:
                ids.append(last)
    return tuple(ids)


def route_or_nearest(map_: Map, points: npt.ArrayLike) -> tuple[str, ...]:
    """``route_from_trajectory``, or the roadblock nearest to the first point when the ego never
    was inside a unique roadblock (car parks, maps that end before the log)."""
    route = route_from_trajectory(map_, points)
    if route:
        return route
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0 or not map_.roadblocks:
        return ()
    return (map_.nearest_roadblock(float(pts[0, 0]), float(pts[0, 1])),)
