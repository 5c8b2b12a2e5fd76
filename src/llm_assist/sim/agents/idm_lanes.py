"""Map side of the reactive IDM agents: per-map lane data and where a vehicle starts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.sim.agents.idm_path import polyline_curvature
from llm_assist.world.map import Lane, Layer, Map

FloatArray = npt.NDArray[np.float64]

HEADING_LOOKAHEAD_M = 0.5
"""Distance along a baseline used for the heading of a snapped pose (nuPlan's map objects)."""


# --------------------------------------------------------------------------------- lanes
class LaneCache:
    """Per-map data of lanes the agents need (discrete paths, start curvature, stop lines)."""

    def __init__(self, scn_map: Map) -> None:
        self.map = scn_map
        self._discrete: dict[str, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._curvature: dict[str, float] = {}
        self._stop_lines: dict[str, list[tuple[str, Any]]] = {}
        segs = [np.max(np.hypot(*np.diff(lane.baseline.xy, axis=0).T))
                for lane in scn_map.lanes.values() if len(lane.baseline) > 1]
        self.max_segment_m = float(max(segs)) if segs else 0.0

    def discrete_path(self, lane: Lane) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Baseline vertices and their headings (each pointing to the next vertex)."""
        out = self._discrete.get(lane.id)
        if out is None:
            xy = lane.baseline.xy
            d = np.diff(xy, axis=0)
            h = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
            h = np.append(h, h[-1] if len(h) else 0.0)
            out = (xy[:, 0].copy(), xy[:, 1].copy(), h)
            self._discrete[lane.id] = out
        return out

    def start_curvature(self, lane: Lane) -> float:
        """|curvature| of a baseline at its start (3-point circle, 2 m spacing)."""
        k = self._curvature.get(lane.id)
        if k is None:
            k = abs(polyline_curvature(lane.baseline.xy, 0.0))
            self._curvature[lane.id] = k
        return k

    def stop_lines(self, lane: Lane) -> list[tuple[str, Any]]:
        """Stop lines ``(id, polygon)`` of a signalised connector: those of its traffic light that
        intersect its baseline, else the one nearest to the baseline start."""
        out = self._stop_lines.get(lane.id)
        if out is None:
            areas = self.map.areas.get(Layer.STOP_LINE, {})
            cands = [(sid, areas[sid].polygon) for sid in lane.stop_line_ids if sid in areas]
            line = lane.baseline.linestring
            out = [c for c in cands if c[1].intersects(line)]
            if not out and cands:
                start = shapely.Point(lane.baseline.xy[0])
                out = [min(cands, key=lambda c: c[1].distance(start))]
            self._stop_lines[lane.id] = out
        return out


def starting_segment(cache: LaneCache, x: float, y: float, heading: float
                     ) -> tuple[Lane, float] | None:
    """The lane (or connector, inside an intersection) under a vehicle, by closest raw
    heading difference, and the progress of the vehicle centre along it."""
    m = cache.map
    ids = m.objects_at_point(Layer.LANE, x, y)
    if not ids:
        if not m.points_in_layer(Layer.INTERSECTION, [[x, y]])[0]:
            return None
        ids = m.objects_at_point(Layer.LANE_CONNECTOR, x, y)
        if not ids:
            return None
    lanes = [m.lanes[i] for i in ids]
    diffs = [abs(nearest_pose(lane, x, y)[2] - heading) for lane in lanes]
    best = lanes[int(np.argmin(diffs))]
    prog = float(shapely.line_locate_point(best.baseline.linestring, shapely.Point(x, y)))
    return best, prog


def nearest_pose(lane: Lane, x: float, y: float) -> tuple[float, float, float]:
    """Nearest baseline point with the heading towards the point 0.5 m further (or from the
    point 0.5 m before, at the end)."""
    line = lane.baseline.linestring
    arc = float(shapely.line_locate_point(line, shapely.Point(x, y)))
    p1 = shapely.line_interpolate_point(line, arc)
    p2 = shapely.line_interpolate_point(line, arc + HEADING_LOOKAHEAD_M)
    x1, y1 = shapely.get_x(p1), shapely.get_y(p1)
    x2, y2 = shapely.get_x(p2), shapely.get_y(p2)
    if x1 == x2 and y1 == y2:
        p0 = shapely.line_interpolate_point(line, arc - HEADING_LOOKAHEAD_M)
        return float(x1), float(y1), math.atan2(y1 - shapely.get_y(p0), x1 - shapely.get_x(p0))
    return float(x1), float(y1), math.atan2(y2 - y1, x2 - x1)

