"""The drivable area of imported maps as the source defines it, and its check against the expert.

nuPlan's drivable area is its road segments, intersections, generic drivable areas and car parks:
surfaces drawn by the map makers, not the union of lane polygons. Lane polygons alone leave gaps
at joints (two lanes' end edges that do not quite meet) and cut inner corners, where the logged
expert drives and log replay would then fail ``drivable_area_compliance``. So, on top of what
the lane graph derives from the lanes:

* **Source boundaries.** Where a source draws the drivable area's outline as closed rings, the
  area they enclose (even-odd rule: a ring inside a ring is a hole) is added. ScenarioNet's
  nuScenes converter writes the outline of nuScenes' road segments and lanes as
  ``ROAD_LINE_SOLID_SINGLE_WHITE`` rings; ``ROAD_EDGE_BOUNDARY`` rings count in every dataset.
  Only parts that overlap the lanes are kept (a lone ring of a clipped outline encloses a hole).
* **Source polygons.** Drivable polygons of the source (ScenarioNet ``DRIVEWAY``) are generic
  drivable areas already (see ``scenarionet._areas``).
* **Kerbs.** Open road edges (Waymo's ``ROAD_EDGE_BOUNDARY`` / ``ROAD_EDGE_MEDIAN``) bound the
  road surface: the strip between the outline so far and a kerb up to ``max_edge_gap_m`` away
  (shoulders, parking strips, kerb returns at corners) is filled (``kerb_fill``).
* **Closing.** What a morphological closing of the drivable union (dilate, then erode, by
  ``closing_radius_m``) adds: gaps narrower than twice the radius and inner corners, nothing
  beyond.

``expert_corner_fraction`` reports the fraction of the logged expert's box corners inside the
drivable area (the importers record it in ``Scenario.metadata``). The additions are road
segments: road surface, unlike generic drivable areas, which nuPlan uses for pick-up / drop-off
zones and which the scenario-type tags read that way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.scenarios.importers.lanegeometry import polygon_parts
from llm_assist.world.map import DRIVABLE_LAYERS, Area, Layer, Map
from llm_assist.world.scenario import Scenario

FloatArray = npt.NDArray[np.float64]

BOUNDARY_TYPES: dict[str, tuple[str, ...]] = {
    "nuscenes": ("ROAD_LINE_SOLID_SINGLE_WHITE", "ROAD_EDGE_BOUNDARY"),
    "*": ("ROAD_EDGE_BOUNDARY",),
}
"""Polyline feature types whose closed rings outline the drivable area, by dataset (``*``: any)."""


@dataclass(frozen=True, slots=True)
class DrivableConfig:
    """How the drivable area is completed.

    Attributes:
        boundary_types: See ``BOUNDARY_TYPES``.
        ring_tolerance_m: A polyline is a closed ring when its ends are this close.
        min_overlap_m2: A boundary part must overlap the lanes by this much to be kept.
        closing_radius_m: Radius of the closing (0 disables it).
        min_part_m2: Smaller added pieces are dropped.
        edge_types: Polyline feature types that are kerbs (open road edges).
        max_edge_gap_m: Road surface between the lanes and a kerb up to this far is filled
            (0 disables it).
        edge_step_m: Spacing of the rays cast from the drivable outline to the kerbs.
    """

    boundary_types: Mapping[str, tuple[str, ...]] = field(
        default_factory=lambda: dict(BOUNDARY_TYPES))
    ring_tolerance_m: float = 0.5
    min_overlap_m2: float = 1.0
    closing_radius_m: float = 0.75
    min_part_m2: float = 0.01
    edge_types: tuple[str, ...] = ("ROAD_EDGE_BOUNDARY", "ROAD_EDGE_MEDIAN")
    max_edge_gap_m: float = 2.5
    edge_step_m: float = 1.0

    def __post_init__(self) -> None:
        if self.ring_tolerance_m < 0 or self.closing_radius_m < 0:
            raise ValueError("DrivableConfig: tolerances must be >= 0")

    def types_for(self, dataset: str) -> tuple[str, ...]:
        """Boundary feature types of a dataset."""
        return self.boundary_types.get(dataset.lower(), self.boundary_types.get("*", ()))


DEFAULT_DRIVABLE = DrivableConfig()


def boundary_area(rings: Sequence[FloatArray], lanes: Sequence[shapely.Polygon],
                  config: DrivableConfig = DEFAULT_DRIVABLE) -> list[shapely.Polygon]:
    """Polygons enclosed by the closed ``rings`` ``(N_i, 2)`` (even-odd), overlapping ``lanes``."""
    area: shapely.Geometry | None = None
    for ring in rings:
        if len(ring) < 4 or np.hypot(*(ring[0] - ring[-1])) > config.ring_tolerance_m:
            continue
        for poly in polygon_parts(shapely.make_valid(shapely.Polygon(ring))):
            area = poly if area is None else shapely.symmetric_difference(area, poly)
    if area is None or not lanes:
        return []
    tree = shapely.STRtree(np.asarray(lanes, dtype=object))
    out = []
    for part in polygon_parts(area):
        hits = tree.query(part, predicate="intersects")
        overlap = shapely.area(shapely.intersection(part, tree.geometries[hits])).sum()
        if overlap >= config.min_overlap_m2:
            out.append(part)
    return out


def closing_gaps(drivable: shapely.Geometry, radius_m: float, min_part_m2: float = 0.01
                 ) -> list[shapely.Polygon]:
    """What a closing (dilate, erode by ``radius_m``) adds to ``drivable``: gaps and corners."""
    if radius_m <= 0 or drivable.is_empty:
        return []
    closed = shapely.buffer(shapely.buffer(drivable, radius_m, quad_segs=4), -radius_m,
                            quad_segs=4)
    added = shapely.difference(closed, drivable)
    return [p for p in polygon_parts(added) if p.area >= min_part_m2]


def kerb_fill(drivable: shapely.Geometry, edges: Sequence[FloatArray],
              config: DrivableConfig = DEFAULT_DRIVABLE) -> list[shapely.Polygon]:
    """Road surface between the drivable outline and the kerbs ``edges`` ``(N_i, 2)``.

    Rays are cast outward from the outline every ``edge_step_m``; where two neighbouring rays
    both hit a kerb within ``max_edge_gap_m`` (at similar distances: the same kerb), the
    quadrilateral between the outline and the kerb is road surface. Nothing is added where no
    kerb is near (open road sides, driveway mouths).
    """
    lines = [shapely.LineString(e) for e in edges if len(e) >= 2]
    if not lines or config.max_edge_gap_m <= 0 or drivable.is_empty:
        return []
    tree = shapely.STRtree(np.asarray(lines, dtype=object))
    quads: list[FloatArray] = []
    for poly in polygon_parts(drivable):
        poly = shapely.geometry.polygon.orient(poly, 1.0)  # material on the left of every ring
        for ring in (poly.exterior, *poly.interiors):
            pts = _resampled(shapely.get_coordinates(ring), config.edge_step_m)
            tangent = np.gradient(pts, axis=0)
            norm = np.hypot(tangent[:, 0], tangent[:, 1])
            ok = norm > 1e-9
            right = np.zeros_like(pts)
            right[ok] = np.column_stack([tangent[ok, 1], -tangent[ok, 0]]) / norm[ok, None]
            start = pts + 0.05 * right  # just outside the outline
            rays = shapely.linestrings(np.stack([start, pts + config.max_edge_gap_m * right], 1))
            hit = np.full(len(pts), np.inf)
            ray_i, edge_i = tree.query(rays, predicate="intersects")
            if len(ray_i):
                d = shapely.distance(shapely.points(start[ray_i]), shapely.intersection(
                    rays[ray_i], tree.geometries[edge_i]))
                np.minimum.at(hit, ray_i, d + 0.05)
            finite = np.isfinite(hit)
            both = finite[:-1] & finite[1:] & ok[:-1] & ok[1:]
            both[both] = np.abs(hit[:-1][both] - hit[1:][both]) < 1.0  # the same kerb
            k = np.flatnonzero(both)
            far = pts + np.where(finite, hit, 0.0)[:, None] * right
            quads.append(np.stack([pts[k], far[k], far[k + 1], pts[k + 1]], axis=1))
    quad_arr = np.concatenate(quads) if quads else np.zeros((0, 4, 2))
    if not len(quad_arr):
        return []
    added = shapely.union_all(shapely.make_valid(shapely.polygons(quad_arr)))
    return [p for p in polygon_parts(added) if p.area >= config.min_part_m2]


def _resampled(xy: FloatArray, step_m: float) -> FloatArray:
    """Points every ``step_m`` along the polyline ``xy`` ``(N, 2)`` (both ends kept)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    at = np.linspace(0.0, s[-1], max(2, int(s[-1] / step_m)) + 1)
    return np.column_stack([np.interp(at, s, xy[:, 0]), np.interp(at, s, xy[:, 1])])


def drivable_union(m: Map) -> shapely.Geometry:
    """Union of every drivable polygon of a map."""
    polys = [a.polygon for layer in DRIVABLE_LAYERS for a in m.areas.get(layer, {}).values()]
    return shapely.union_all(polys) if polys else shapely.Polygon()


def complete_drivable_area(m: Map, rings: Sequence[FloatArray],
                           config: DrivableConfig = DEFAULT_DRIVABLE,
                           edges: Sequence[FloatArray] = ()) -> Map:
    """``m`` with the source boundaries' area and the closing's additions as road segments
    (``road-outline-<k>``, ``road-gap-<k>``: road surface, not pick-up / drop-off areas)."""
    road = drivable_union(m)
    outline = boundary_area(rings, [lane.polygon for lane in m.lanes.values()], config)
    extra = [Area(f"road-outline-{k}", Layer.ROAD_SEGMENT, p) for k, p in enumerate(outline)]
    if outline:
        road = shapely.union_all([road, *outline])
    kerbs = kerb_fill(road, edges, config)
    extra += [Area(f"road-kerb-{k}", Layer.ROAD_SEGMENT, p) for k, p in enumerate(kerbs)]
    if kerbs:
        road = shapely.union_all([road, *kerbs])
    gaps = closing_gaps(road, config.closing_radius_m, config.min_part_m2)
    extra += [Area(f"road-gap-{k}", Layer.ROAD_SEGMENT, p)
              for k, p in enumerate(gaps)]
    if not extra:
        return m
    areas = [a for layer_areas in m.areas.values() for a in layer_areas.values()]
    return Map.build(m.name, m.lanes.values(), m.roadblocks.values(), [*areas, *extra])


def expert_corner_fraction(s: Scenario, start: int = 0, stop: int | None = None) -> float:
    """Fraction of the logged expert's box corners (samples ``start:stop``) strictly inside the
    drivable area."""
    centre = s.vehicle.rear_axle_to_center(s.ego_states[start:stop, :3])
    corners = box_corners(centre, s.vehicle.length_m, s.vehicle.width_m).reshape(-1, 2)
    if len(corners) == 0:
        return 1.0
    return float(np.mean(s.map.points_in_layer(Layer.DRIVABLE_AREA, corners)))
