"""Semantic map mirroring nuPlan's vector layers, with vectorised shapely 2 spatial queries.

Semantics follow nuPlan's map API (see ``docs/formats.md``):

* point-in-polygon tests use the strict interior (a point on a shared edge is in neither lane);
* DRIVABLE_AREA is every polygon of road segments, intersections, generic drivable areas and
  car parks, kept separately (not unioned); distance to it is the distance to the nearest one;
* proximal queries return objects whose geometry intersects an axis-aligned square patch;
  lane connectors are matched by their baseline, like nuPlan stores them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely
from shapely import STRtree

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.path import Path

FloatArray = npt.NDArray[np.float64]


class Layer(StrEnum):
    """Semantic map layers (nuPlan's ``SemanticMapLayer`` names)."""

    LANE = "lane"
    LANE_CONNECTOR = "lane_connector"
    ROADBLOCK = "roadblock"
    ROADBLOCK_CONNECTOR = "roadblock_connector"
    INTERSECTION = "intersection"
    CROSSWALK = "crosswalk"
    STOP_LINE = "stop_line"
    WALKWAY = "walkway"
    CARPARK_AREA = "carpark_area"
    GENERIC_DRIVABLE_AREA = "generic_drivable_area"
    ROAD_SEGMENT = "road_segment"
    DRIVABLE_AREA = "drivable_area"  # virtual: the four drivable polygon layers together


DRIVABLE_LAYERS = (
    Layer.ROAD_SEGMENT,
    Layer.INTERSECTION,
    Layer.GENERIC_DRIVABLE_AREA,
    Layer.CARPARK_AREA,
)
AREA_LAYERS = (
    Layer.INTERSECTION,
    Layer.CROSSWALK,
    Layer.STOP_LINE,
    Layer.WALKWAY,
    Layer.CARPARK_AREA,
    Layer.GENERIC_DRIVABLE_AREA,
    Layer.ROAD_SEGMENT,
)
TURN_TYPES = ("STRAIGHT", "LEFT", "RIGHT", "UTURN", "UNKNOWN")
STOP_LINE_TYPES = ("PED_CROSSING", "STOP_SIGN", "TRAFFIC_LIGHT", "TURN_STOP", "YIELD", "UNKNOWN")


@dataclass(frozen=True, slots=True, eq=False)
class Lane:
    """A lane or a lane connector (``is_connector``); the two share one record as in nuPlan.

    Attributes:
        id: Unique across lanes and lane connectors.
        roadblock_id: Parent roadblock (or roadblock connector, for connectors).
        polygon: Lane surface; used for every point-in-lane test.
        baseline: Centre line in the driving direction.
        left_boundary: Left edge, relative to the driving direction.
        right_boundary: Right edge, relative to the driving direction.
        speed_limit_mps: Speed limit, or None where none is known.
        incoming: Ids of predecessor lanes / connectors.
        outgoing: Ids of successor lanes / connectors.
        index: Position in the roadblock, 0 = leftmost in the driving direction (lanes only).
        is_connector: True for lane connectors (lanes through intersections and joins).
        stop_line_ids: Stop lines of the traffic light controlling this connector (signalised
            iff non-empty; nuPlan's ``traffic_light_stop_line_fids``).
        turn_type: One of ``TURN_TYPES``.
    """

    id: str
    roadblock_id: str
    polygon: shapely.Polygon
    baseline: Path
    left_boundary: Path
    right_boundary: Path
    speed_limit_mps: float | None
    incoming: tuple[str, ...] = ()
    outgoing: tuple[str, ...] = ()
    index: int = 0
    is_connector: bool = False
    stop_line_ids: tuple[str, ...] = ()
    turn_type: str = "UNKNOWN"

    @property
    def has_traffic_light(self) -> bool:
        """True if a traffic light controls this connector."""
        return bool(self.stop_line_ids)


@dataclass(frozen=True, slots=True, eq=False)
class Roadblock:
    """A roadblock (nuPlan lane group) or roadblock connector (``is_connector``).

    Attributes:
        id: Unique across roadblocks and roadblock connectors.
        polygon: Surface of the group.
        lane_ids: Interior lanes (or lane connectors), ordered left to right where known.
        incoming: Predecessor roadblock / roadblock-connector ids.
        outgoing: Successor roadblock / roadblock-connector ids.
        is_connector: True for roadblock connectors.
        intersection_id: Intersection a roadblock connector lies in, if any.
    """

    id: str
    polygon: shapely.Polygon
    lane_ids: tuple[str, ...]
    incoming: tuple[str, ...] = ()
    outgoing: tuple[str, ...] = ()
    is_connector: bool = False
    intersection_id: str | None = None


@dataclass(frozen=True, slots=True, eq=False)
class Area:
    """A polygon object of an area layer (intersection, crosswalk, stop line, car park, ...).

    Attributes:
        id: Unique within its layer.
        layer: The layer it belongs to.
        polygon: Its surface.
        kind: Sub-type where the layer has one (stop lines: one of ``STOP_LINE_TYPES``).
    """

    id: str
    layer: Layer
    polygon: shapely.Polygon
    kind: str = ""


@dataclass(frozen=True, slots=True)
class _Index:
    """STRtree over one layer: ids[i] belongs to geometries[i]."""

    ids: tuple[str, ...]
    geometries: npt.NDArray[np.object_]
    tree: STRtree


@dataclass(frozen=True, eq=False)
class Map:
    """A semantic map: lanes, roadblocks and area layers, with spatial queries.

    Build it from records; it validates references (edges, parents) on construction.
    """

    name: str
    lanes: Mapping[str, Lane]
    roadblocks: Mapping[str, Roadblock]
    areas: Mapping[Layer, Mapping[str, Area]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problems = list(self.validate())
        if problems:
            raise ValueError(f"map {self.name!r}: " + "; ".join(problems[:10]))

    @classmethod
    def build(
        cls,
        name: str,
        lanes: Iterable[Lane],
        roadblocks: Iterable[Roadblock],
        areas: Iterable[Area] = (),
    ) -> Map:
        """Build a map from iterables of records (ids must be unique per kind)."""
        lane_d: dict[str, Lane] = {}
        for lane in lanes:
            if lane.id in lane_d:
                raise ValueError(f"duplicate lane id {lane.id!r}")
            lane_d[lane.id] = lane
        rb_d: dict[str, Roadblock] = {}
        for rb in roadblocks:
            if rb.id in rb_d:
                raise ValueError(f"duplicate roadblock id {rb.id!r}")
            rb_d[rb.id] = rb
        area_d: dict[Layer, dict[str, Area]] = {layer: {} for layer in AREA_LAYERS}
        for area in areas:
            if area.layer not in area_d:
                raise ValueError(f"layer {area.layer} is not an area layer")
            if area.id in area_d[area.layer]:
                raise ValueError(f"duplicate {area.layer} id {area.id!r}")
            area_d[area.layer][area.id] = area
        return cls(name, lane_d, rb_d, area_d)

    def validate(self) -> Iterable[str]:
        """Yield every broken reference (missing edge targets, parents, stop lines)."""
        stop_lines = self.areas.get(Layer.STOP_LINE, {})
        for lane in self.lanes.values():
            for other in (*lane.incoming, *lane.outgoing):
                if other not in self.lanes:
                    yield f"lane {lane.id!r} references unknown lane {other!r}"
            if lane.roadblock_id not in self.roadblocks:
                yield f"lane {lane.id!r} references unknown roadblock {lane.roadblock_id!r}"
            for sl in lane.stop_line_ids:
                if sl not in stop_lines:
                    yield f"lane connector {lane.id!r} references unknown stop line {sl!r}"
        intersections = self.areas.get(Layer.INTERSECTION, {})
        for rb in self.roadblocks.values():
            for other in (*rb.incoming, *rb.outgoing):
                if other not in self.roadblocks:
                    yield f"roadblock {rb.id!r} references unknown roadblock {other!r}"
            for lane_id in rb.lane_ids:
                if lane_id not in self.lanes:
                    yield f"roadblock {rb.id!r} references unknown lane {lane_id!r}"
            if rb.intersection_id is not None and rb.intersection_id not in intersections:
                yield f"roadblock {rb.id!r} references unknown intersection {rb.intersection_id!r}"

    # ----------------------------------------------------------------------------------- access
    def layer_objects(self, layer: Layer) -> dict[str, Lane | Roadblock | Area]:
        """All objects of a layer by id (DRIVABLE_AREA: the four drivable layers together)."""
        if layer == Layer.LANE:
            return {k: v for k, v in self.lanes.items() if not v.is_connector}
        if layer == Layer.LANE_CONNECTOR:
            return {k: v for k, v in self.lanes.items() if v.is_connector}
        if layer == Layer.ROADBLOCK:
            return {k: v for k, v in self.roadblocks.items() if not v.is_connector}
        if layer == Layer.ROADBLOCK_CONNECTOR:
            return {k: v for k, v in self.roadblocks.items() if v.is_connector}
        if layer == Layer.DRIVABLE_AREA:
            out: dict[str, Lane | Roadblock | Area] = {}
            for sub in DRIVABLE_LAYERS:
                out.update(self.areas.get(sub, {}))
            return out
        return dict(self.areas.get(layer, {}))

    def lane(self, lane_id: str) -> Lane:
        """A lane or lane connector by id (KeyError with the id if unknown)."""
        try:
            return self.lanes[lane_id]
        except KeyError:
            raise KeyError(f"unknown lane {lane_id!r} in map {self.name!r}") from None

    def roadblock(self, roadblock_id: str) -> Roadblock:
        """A roadblock or roadblock connector by id."""
        try:
            return self.roadblocks[roadblock_id]
        except KeyError:
            raise KeyError(f"unknown roadblock {roadblock_id!r} in map {self.name!r}") from None

    @cached_property
    def traffic_light_connectors(self) -> tuple[str, ...]:
        """Ids of lane connectors controlled by a traffic light."""
        return tuple(k for k, v in self.lanes.items() if v.is_connector and v.has_traffic_light)

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """(minx, miny, maxx, maxy) over every polygon of the map."""
        geoms = [v.polygon for v in self.lanes.values()] + [
            a.polygon for layer in self.areas.values() for a in layer.values()
        ]
        if not geoms:
            return (0.0, 0.0, 0.0, 0.0)
        b = shapely.total_bounds(np.array(geoms, dtype=object))
        return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))

    # ---------------------------------------------------------------------------------- indices
    def _index(self, layer: Layer, *, by_baseline: bool = False) -> _Index:
        key = (layer, by_baseline)
        cache: dict[tuple[Layer, bool], _Index] = self.__dict__.setdefault("_indices", {})
        if key not in cache:
            objs = self.layer_objects(layer)
            ids = tuple(objs)
            if by_baseline:
                geoms = [objs[i].baseline.linestring for i in ids]  # type: ignore[union-attr]
            else:
                geoms = [objs[i].polygon for i in ids]
            arr = np.array(geoms, dtype=object) if geoms else np.empty(0, dtype=object)
            cache[key] = _Index(ids, arr, STRtree(arr))
        return cache[key]

    # ---------------------------------------------------------------------------------- queries
    def objects_in_patch(self, layer: Layer, x: float, y: float, half_size_m: float) -> list[str]:
        """Ids of a layer's objects intersecting the square ``[x +- r] x [y +- r]``.

        Lane connectors are matched by baseline (nuPlan stores them as lines); everything else
        by polygon. Results keep the layer's insertion order.
        """
        idx = self._index(layer, by_baseline=layer == Layer.LANE_CONNECTOR)
        box = shapely.box(x - half_size_m, y - half_size_m, x + half_size_m, y + half_size_m)
        hits = np.sort(idx.tree.query(box, predicate="intersects"))
        return [idx.ids[i] for i in hits]

    def objects_in_radius(self, layer: Layer, x: float, y: float, radius_m: float) -> list[str]:
        """Ids of a layer's objects within ``radius_m`` of a point (by polygon)."""
        idx = self._index(layer)
        hits = np.sort(idx.tree.query(shapely.Point(x, y), predicate="dwithin", distance=radius_m))
        return [idx.ids[i] for i in hits]

    def objects_at_points(self, layer: Layer, points: npt.ArrayLike) -> list[list[str]]:
        """For each point ``(M, 2)``, the ids of the layer's polygons strictly containing it."""
        idx = self._index(layer)
        pts = shapely.points(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        out: list[list[str]] = [[] for _ in range(len(pts))]
        if len(idx.ids) == 0:
            return out
        pi, gi = idx.tree.query(pts, predicate="within")
        order = np.lexsort((gi, pi))
        for p, g in zip(pi[order], gi[order], strict=True):
            out[p].append(idx.ids[g])
        return out

    def objects_at_point(self, layer: Layer, x: float, y: float) -> list[str]:
        """Ids of the layer's polygons strictly containing one point."""
        return self.objects_at_points(layer, [[x, y]])[0]

    def points_in_layer(self, layer: Layer, points: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Boolean ``(M,)``: is each point strictly inside some polygon of the layer."""
        idx = self._index(layer)
        pts = shapely.points(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        inside = np.zeros(len(pts), dtype=bool)
        if len(idx.ids):
            pi, _ = idx.tree.query(pts, predicate="within")
            inside[pi] = True
        return inside

    def nearest(self, layer: Layer, x: float, y: float) -> tuple[str, float]:
        """Id of the layer object nearest to a point and its distance [m] (0 inside)."""
        idx = self._index(layer)
        if len(idx.ids) == 0:
            raise LookupError(f"layer {layer} of map {self.name!r} is empty")
        pos, dist = idx.tree.query_nearest(shapely.Point(x, y), return_distance=True)
        # Scalar input gives tree indices (k,); ties resolve to the first-inserted object.
        return idx.ids[int(np.min(pos))], float(dist[0])

    def distance_to_layer(self, layer: Layer, points: npt.ArrayLike) -> FloatArray:
        """Distance ``(M,)`` [m] from each point to the nearest polygon of a layer (0 inside)."""
        idx = self._index(layer)
        flat = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(idx.ids) == 0:
            return np.full(len(flat), np.inf)
        pts = shapely.points(flat)
        (pi, _), dist = idx.tree.query_nearest(pts, return_distance=True, all_matches=False)
        out = np.full(len(flat), np.inf)
        np.minimum.at(out, pi, dist)
        return out

    def distance_to_drivable_area(self, points: npt.ArrayLike) -> FloatArray:
        """Distance ``(M,)`` [m] of each point to the drivable area (0 inside)."""
        return self.distance_to_layer(Layer.DRIVABLE_AREA, points)

    def nearest_lane(self, x: float, y: float, heading: float | None = None) -> str:
        """The lane (or connector) nearest to a point; with a heading, ties among lanes that
        contain the point are broken by the smallest heading error of the nearest baseline pose.
        """
        containing = self.objects_at_point(Layer.LANE, x, y) + self.objects_at_point(
            Layer.LANE_CONNECTOR, x, y
        )
        if not containing:
            best = [self.nearest(layer, x, y) for layer in (Layer.LANE, Layer.LANE_CONNECTOR)
                    if self.layer_objects(layer)]
            return min(best, key=lambda t: t[1])[0]
        if heading is None or len(containing) == 1:
            return containing[0]
        errors = []
        for lane_id in containing:
            base = self.lanes[lane_id].baseline
            h = base.interpolate(base.project(np.array([x, y])))[2]
            errors.append(abs(wrap_angle(h - heading)))
        return containing[int(np.argmin(errors))]

    def nearest_roadblock(self, x: float, y: float) -> str:
        """Nearest roadblock or roadblock connector to a point."""
        cands = [self.nearest(layer, x, y) for layer in (Layer.ROADBLOCK, Layer.ROADBLOCK_CONNECTOR)
                 if self.layer_objects(layer)]
        return min(cands, key=lambda t: t[1])[0]
