"""``MapBuilder``: collects lanes, connectors and areas of a map made in code, then derives the
lane and roadblock edges and polygons.

Semantics follow nuPlan's map API (``world.map``): lanes belong to roadblocks, lanes meeting
along the road are always joined by lane connectors (never lane to lane), connectors belong to
roadblock connectors and carry a stop line when a traffic light controls them. A connector's
polygon is its baseline widened by +-1.75 m, as in nuPlan's scaled-width connector polygons.
Coordinates are stored to 0.1 mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.path import Path
from llm_assist.scenarios.builtin import shapes
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock

FloatArray = npt.NDArray[np.float64]

CONNECTOR_HALF_WIDTH_M = 1.75
"""Half width of a lane connector's polygon around its baseline (nuPlan's scaled width)."""


@dataclass
class _LaneSpec:
    id: str
    roadblock_id: str
    baseline: FloatArray
    left: FloatArray
    right: FloatArray
    speed_limit_mps: float | None
    index: int
    is_connector: bool = False
    from_lane: str = ""
    to_lane: str = ""
    stop_line_ids: tuple[str, ...] = ()
    turn_type: str = "UNKNOWN"


@dataclass
class _RoadblockSpec:
    id: str
    lane_ids: list[str]
    is_connector: bool = False
    intersection_id: str | None = None
    incoming: list[str] = field(default_factory=list)
    outgoing: list[str] = field(default_factory=list)


class MapBuilder:
    """Collects lanes, connectors and areas, then derives edges and polygons in ``build``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.lanes: dict[str, _LaneSpec] = {}
        self.roadblocks: dict[str, _RoadblockSpec] = {}
        self.areas: list[Area] = []
        self._area_ids: set[tuple[Layer, str]] = set()

    # ----------------------------------------------------------------------------------- lanes
    def add_roadblock(
        self,
        rb_id: str,
        baselines: Sequence[FloatArray],
        half_widths: Sequence[tuple[FloatArray | float, FloatArray | float]],
        speed_limit_mps: float | None,
    ) -> tuple[str, ...]:
        """Add a roadblock of parallel lanes, ordered left to right in the driving direction.

        Args:
            rb_id: Roadblock id; lane ids are ``f"{rb_id}_{i}"``.
            baselines: One centre line ``(K_i, 2)`` per lane, in the driving direction.
            half_widths: Per lane (left, right) half widths [m], scalars or per vertex.
            speed_limit_mps: Speed limit of every lane.

        Returns:
            The lane ids, left to right.
        """
        if rb_id in self.roadblocks:
            raise ValueError(f"duplicate roadblock {rb_id!r}")
        ids = []
        for i, (base, (hl, hr)) in enumerate(zip(baselines, half_widths, strict=True)):
            lane_id = f"{rb_id}_{i}"
            self.lanes[lane_id] = _LaneSpec(
                lane_id, rb_id, base, shapes.offset(base, hl), shapes.offset(base, -np.asarray(hr)),
                speed_limit_mps, i,
            )
            ids.append(lane_id)
        self.roadblocks[rb_id] = _RoadblockSpec(rb_id, ids)
        return tuple(ids)

    def add_connector(
        self,
        from_lane: str,
        to_lane: str,
        *,
        turn_type: str = "STRAIGHT",
        baseline: FloatArray | None = None,
        stop_line_ids: tuple[str, ...] = (),
        intersection_id: str | None = None,
        speed_limit_mps: float | None = -1.0,
    ) -> str:
        """Join the end of ``from_lane`` to the start of ``to_lane`` with a lane connector.

        The connector belongs to the roadblock connector between the two lanes' roadblocks
        (created on first use). Its default baseline is a Bézier between the two lane poses; its
        default speed limit (``-1``) is the lower of the two lanes' limits.
        """
        a, b = self.lanes[from_lane], self.lanes[to_lane]
        if baseline is None:
            p0, p1 = a.baseline[-1], b.baseline[0]
            h0 = _end_heading(a.baseline)
            h1 = _start_heading(b.baseline)
            if abs(np.sin(h1 - h0)) < 1e-6 and _lateral(p0, h0, p1) < 1e-6:
                baseline = shapes.line(p0, p1, 1.0)
            else:
                baseline = shapes.bezier_connector(p0, h0, p1, h1, 0.5)
        rbc_id = f"{a.roadblock_id}__{b.roadblock_id}"
        rbc = self.roadblocks.get(rbc_id)
        if rbc is None:
            rbc = self.roadblocks[rbc_id] = _RoadblockSpec(
                rbc_id, [], is_connector=True, intersection_id=intersection_id
            )
            self.roadblocks[a.roadblock_id].outgoing.append(rbc_id)
            self.roadblocks[b.roadblock_id].incoming.append(rbc_id)
            rbc.incoming.append(a.roadblock_id)
            rbc.outgoing.append(b.roadblock_id)
        conn_id = f"{rbc_id}_{len(rbc.lane_ids)}"
        if speed_limit_mps == -1.0:
            limits = [v for v in (a.speed_limit_mps, b.speed_limit_mps) if v is not None]
            speed_limit_mps = min(limits) if limits else None
        self.lanes[conn_id] = _LaneSpec(
            conn_id, rbc_id, baseline,
            shapes.offset(baseline, CONNECTOR_HALF_WIDTH_M),
            shapes.offset(baseline, -CONNECTOR_HALF_WIDTH_M),
            speed_limit_mps, len(rbc.lane_ids), is_connector=True, from_lane=from_lane,
            to_lane=to_lane, stop_line_ids=stop_line_ids, turn_type=turn_type,
        )
        rbc.lane_ids.append(conn_id)
        return conn_id

    # ----------------------------------------------------------------------------------- areas
    def add_area(self, layer: Layer, area_id: str, polygon: shapely.Polygon, kind: str = "") -> str:
        """Add a polygon to an area layer (made valid; the largest part of a multipolygon)."""
        if (layer, area_id) in self._area_ids:
            raise ValueError(f"duplicate {layer} {area_id!r}")
        self._area_ids.add((layer, area_id))
        poly = shapely.transform(_single_polygon(polygon), lambda c: np.round(c, _DECIMALS))
        self.areas.append(Area(area_id, layer, _single_polygon(poly), kind))
        return area_id

    def cut_areas(self, layer: Layer, polygon: shapely.Polygon) -> None:
        """Remove ``polygon`` from every area of a layer (parts left over keep the id with a
        ``_k`` suffix)."""
        kept: list[Area] = []
        for a in self.areas:
            if a.layer != layer or not a.polygon.intersects(polygon):
                kept.append(a)
                continue
            rest = a.polygon.difference(polygon)
            parts = [g for g in shapely.get_parts(rest) if isinstance(g, shapely.Polygon)
                     and g.area > 0.5]
            for k, g in enumerate(parts):
                kept.append(Area(a.id if len(parts) == 1 else f"{a.id}_{k}", layer,
                                 _single_polygon(g), a.kind))
        self.areas = kept

    # ----------------------------------------------------------------------------------- query
    def baseline(self, lane_id: str) -> FloatArray:
        """The baseline of a lane or connector added so far."""
        return self.lanes[lane_id].baseline

    def successors(self, lane_id: str) -> list[str]:
        """Connectors leaving a lane, or the lane a connector enters."""
        spec = self.lanes[lane_id]
        if spec.is_connector:
            return [spec.to_lane]
        return [k for k, v in self.lanes.items() if v.is_connector and v.from_lane == lane_id]

    # ----------------------------------------------------------------------------------- build
    def build(self) -> Map:
        """Freeze into a ``Map`` (edges from the connectors, roadblock polygons from lanes)."""
        incoming: dict[str, list[str]] = {k: [] for k in self.lanes}
        outgoing: dict[str, list[str]] = {k: [] for k in self.lanes}
        for k, v in self.lanes.items():
            if v.is_connector:
                outgoing[v.from_lane].append(k)
                incoming[v.to_lane].append(k)
                incoming[k].append(v.from_lane)
                outgoing[k].append(v.to_lane)
        lane_polys: dict[str, shapely.Polygon] = {}
        lanes = []
        for v in self.lanes.values():
            v.baseline, v.left, v.right = (
                _dedupe(np.round(a, _DECIMALS)) for a in (v.baseline, v.left, v.right)
            )
        for k, v in self.lanes.items():
            lane_polys[k] = _single_polygon(shapely.Polygon(shapes.ring(v.left, v.right)))
            lanes.append(
                Lane(
                    id=k, roadblock_id=v.roadblock_id, polygon=lane_polys[k],
                    baseline=Path(v.baseline), left_boundary=Path(v.left),
                    right_boundary=Path(v.right), speed_limit_mps=v.speed_limit_mps,
                    incoming=tuple(incoming[k]), outgoing=tuple(outgoing[k]), index=v.index,
                    is_connector=v.is_connector, stop_line_ids=v.stop_line_ids,
                    turn_type=v.turn_type,
                )
            )
        roadblocks = []
        for k, rb in self.roadblocks.items():
            if rb.is_connector:
                poly = _single_polygon(
                    shapely.union_all([lane_polys[i] for i in rb.lane_ids]).buffer(0.05)
                )
            else:
                left = self.lanes[rb.lane_ids[0]].left
                right = self.lanes[rb.lane_ids[-1]].right
                poly = _single_polygon(shapely.Polygon(shapes.ring(left, right)))
            roadblocks.append(
                Roadblock(
                    id=k, polygon=poly, lane_ids=tuple(rb.lane_ids), incoming=tuple(rb.incoming),
                    outgoing=tuple(rb.outgoing), is_connector=rb.is_connector,
                    intersection_id=rb.intersection_id,
                )
            )
        return Map.build(self.name, lanes, roadblocks, self.areas)


_DECIMALS = 4  # map coordinates are stored to 0.1 mm (short, exact JSON numbers)


def _dedupe(xy: FloatArray) -> FloatArray:
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])
    return xy[keep]


SIMPLIFY_M = 1e-3
"""Polygons drop vertices that are within 1 mm of the line through their neighbours (straight
edges keep only their corners; curves keep their shape); baselines and boundaries keep every
vertex."""


def _single_polygon(geom: shapely.Geometry) -> shapely.Polygon:
    geom = shapely.simplify(geom, SIMPLIFY_M, preserve_topology=False)
    if not shapely.is_valid(geom):
        geom = shapely.make_valid(geom)
    if isinstance(geom, shapely.Polygon):
        return shapely.Polygon(geom.exterior) if geom.interiors else geom
    parts = [g for g in getattr(geom, "geoms", []) if isinstance(g, shapely.Polygon)]
    if not parts:
        raise ValueError("degenerate polygon")
    best = max(parts, key=lambda p: p.area)
    return shapely.Polygon(best.exterior)


def _start_heading(xy: FloatArray) -> float:
    d = xy[1] - xy[0]
    return float(np.arctan2(d[1], d[0]))


def _end_heading(xy: FloatArray) -> float:
    d = xy[-1] - xy[-2]
    return float(np.arctan2(d[1], d[0]))


def _lateral(p0: FloatArray, h0: float, p1: FloatArray) -> float:
    d = p1 - p0
    return float(abs(-np.sin(h0) * d[0] + np.cos(h0) * d[1]))

