"""The drivable-area map PDM-Closed scores against (spec §6.2), with vectorised containment.

Around the ego centre, every roadblock and roadblock connector that intersects the square patch
of half-size ``map_radius`` contributes *all of its lane (connector) polygons*, keyed by lane id;
car parks contribute their own polygon. It is the lane layer, not the road surface (quirk 13).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.world.map import Layer, Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["DrivableAreaMap", "build_drivable_area_map"]


@dataclass(frozen=True, eq=False)
class DrivableAreaMap:
    """Lane / lane-connector / car-park polygons near the ego.

    Attributes:
        ids: Polygon ids ``(P,)`` (lane ids, then car-park ids), in query order.
        polygons: Shapely polygons ``(P,)`` (prepared on first use).
        bounds: ``(P, 4)`` minx, miny, maxx, maxy.
    """

    ids: tuple[str, ...]
    polygons: npt.NDArray[np.object_]
    bounds: FloatArray

    def __len__(self) -> int:
        return len(self.ids)

    @cached_property
    def _prepared(self) -> npt.NDArray[np.object_]:
        shapely.prepare(self.polygons)
        return self.polygons

    def on_route_mask(self, route_lane_ids: frozenset[str] | set[str]) -> BoolArray:
        """``(P,)``: polygons whose id is an on-route lane (car parks never are)."""
        return np.fromiter((i in route_lane_ids for i in self.ids), bool, len(self.ids))

    def ids_intersecting_point(self, x: float, y: float) -> list[str]:
        """Ids of polygons that intersect a point (boundary included), in map order."""
        if not self.ids:
            return []
        b = self.bounds
        cand = np.flatnonzero((b[:, 0] <= x) & (x <= b[:, 2]) & (b[:, 1] <= y) & (y <= b[:, 3]))
        if len(cand) == 0:
            return []
        hit = shapely.intersects_xy(self._prepared[cand], x, y)
        return [self.ids[i] for i in cand[hit]]

    def containment(self, points: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        """Pairs ``(point_index, polygon_index)`` with the point strictly inside the polygon.

        Args:
            points: ``(M, 2)`` query points.

        Returns:
            Two index arrays of equal length, sorted by polygon then point.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.ids or len(pts) == 0:
            empty = np.zeros(0, np.intp)
            return empty, empty
        x, y = pts[:, 0], pts[:, 1]
        # A bounding box prefilter per polygon keeps the exact (prepared) tests few.
        lo_x, hi_x = x.min(), x.max()
        lo_y, hi_y = y.min(), y.max()
        b = self.bounds
        active = np.flatnonzero((b[:, 0] <= hi_x) & (b[:, 2] >= lo_x)
                                & (b[:, 1] <= hi_y) & (b[:, 3] >= lo_y))
        order = np.argsort(x, kind="stable")
        xs = x[order]
        point_idx: list[npt.NDArray[np.intp]] = []
        poly_idx: list[npt.NDArray[np.intp]] = []
        prepared = self._prepared
        for p in active:
            i0 = int(np.searchsorted(xs, b[p, 0], side="left"))
            i1 = int(np.searchsorted(xs, b[p, 2], side="right"))
            if i1 <= i0:
                continue
            cand = order[i0:i1]
            yc = y[cand]
            cand = cand[(yc >= b[p, 1]) & (yc <= b[p, 3])]
            if len(cand) == 0:
                continue
            inside = shapely.contains_xy(prepared[p], x[cand], y[cand])
            hit = cand[inside]
            if len(hit):
                point_idx.append(hit)
                poly_idx.append(np.full(len(hit), p, np.intp))
        if not point_idx:
            empty = np.zeros(0, np.intp)
            return empty, empty
        return np.concatenate(point_idx), np.concatenate(poly_idx)


def build_drivable_area_map(
    scene_map: Map,
    x: float,
    y: float,
    radius_m: float,
    cache: dict[tuple[str, ...], DrivableAreaMap] | None = None,
) -> DrivableAreaMap:
    """The drivable-area map for a patch centred at ``(x, y)`` (the ego centre).

    Args:
        scene_map: The map.
        x: Patch centre x [m].
        y: Patch centre y [m].
        radius_m: Patch half-size [m].
        cache: Optional store of maps by their member ids (consecutive steps usually hit the
            same roadblocks, so the polygon arrays and their preparation are reused).
    """
    rbs = [rb for layer in (Layer.ROADBLOCK, Layer.ROADBLOCK_CONNECTOR)
           for rb in scene_map.objects_in_patch(layer, x, y, radius_m)]
    carparks = scene_map.areas.get(Layer.CARPARK_AREA, {})
    # An empty layer is skipped so that its spatial index is never built.
    cps = scene_map.objects_in_patch(Layer.CARPARK_AREA, x, y, radius_m) if carparks else []
    key = (*rbs, "|", *cps)
    if cache is not None and key in cache:
        return cache[key]
    ids: list[str] = []
    polys: list[shapely.Polygon] = []
    for rb_id in rbs:
        for lane_id in scene_map.roadblocks[rb_id].lane_ids:
            ids.append(lane_id)
            polys.append(scene_map.lanes[lane_id].polygon)
    for cp_id in cps:
        ids.append(cp_id)
        polys.append(carparks[cp_id].polygon)
    arr = np.empty(len(polys), dtype=object)
    arr[:] = polys
    bounds = shapely.bounds(arr) if len(arr) else np.zeros((0, 4))
    out = DrivableAreaMap(tuple(ids), arr, np.asarray(bounds, dtype=np.float64))
    if cache is not None:
        cache[key] = out
    return out
