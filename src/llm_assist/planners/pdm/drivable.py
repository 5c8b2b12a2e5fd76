"""The drivable-area map PDM-Closed scores against (reference ``observation/pdm_observation_utils.py: get_drivable_area_map``), with vectorised containment.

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

from llm_assist.core.ring_kernels import ring_strips
from llm_assist.planners.pdm.kernels import drivable as kernels
from llm_assist.world.map import Layer, Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]
Int32Array = npt.NDArray[np.int32]

__all__ = ["DrivableAreaMap", "build_drivable_area_map"]

RASTER_MIN_POINTS = 20_000
"""From this many points per polygon, containment goes through the polygon's cell raster."""

EXACT_IN_KERNEL = True
""":meth:`DrivableAreaMap.box_point_masks` decides the points near polygon edges in a kernel
with GEOS's point-in-ring arithmetic (``core.ring_kernels``), shapely only for what it cannot
decide; False asks shapely for all of them (the tests compare the two bit for bit)."""

_RingTable = tuple[float, float, IntArray, FloatArray]
"""A polygon's exterior-ring strip table (``ring_strips``)."""


class _PolygonRaster:
    """A cell grid over one polygon: cells fully inside, fully outside, or on the boundary.

    A cell that no boundary segment touches lies entirely on one side, so its centre decides
    every point in it; only points in boundary cells are tested exactly. Boundary cells are
    marked conservatively (the bounds of boundary pieces no longer than a cell, grown by one
    cell), so the result equals the exact strict-interior test.
    """

    def __init__(self, polygon: shapely.Polygon, cell_m: float = 0.25,
                 max_cells: int = 4_000_000) -> None:
        minx, miny, maxx, maxy = polygon.bounds
        cell = cell_m
        while ((maxx - minx) / cell + 2) * ((maxy - miny) / cell + 2) > max_cells:
            cell *= 2.0
        self.cell = cell
        self.ox, self.oy = minx - cell, miny - cell
        self.nx = int(np.ceil((maxx - self.ox) / cell)) + 2
        self.ny = int(np.ceil((maxy - self.oy) / cell)) + 2
        cx = self.ox + (np.arange(self.nx) + 0.5) * cell
        cy = self.oy + (np.arange(self.ny) + 0.5) * cell
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        state = shapely.contains_xy(polygon, gx.ravel(), gy.ravel()).astype(np.uint8)
        rings = [polygon.exterior, *polygon.interiors]
        a_list, b_list = [], []
        for ring in rings:
            xy = np.asarray(ring.coords, np.float64)
            a_list.append(xy[:-1])
            b_list.append(xy[1:])
        a, b = np.concatenate(a_list), np.concatenate(b_list)
        pieces = np.maximum(np.ceil(np.hypot(*(b - a).T) / cell).astype(np.intp), 1)
        seg = np.repeat(np.arange(len(a)), pieces)
        k = np.arange(int(pieces.sum())) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        f0 = (k / pieces[seg])[:, None]
        f1 = ((k + 1) / pieces[seg])[:, None]
        p0 = a[seg] + f0 * (b[seg] - a[seg])
        p1 = a[seg] + f1 * (b[seg] - a[seg])
        lo = np.floor((np.minimum(p0, p1) - [self.ox, self.oy]) / cell).astype(np.intp) - 1
        hi = np.floor((np.maximum(p0, p1) - [self.ox, self.oy]) / cell).astype(np.intp) + 1
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [self.nx - 1, self.ny - 1])
        wx, wy = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
        cnt = wx * wy
        piece = np.repeat(np.arange(len(lo)), cnt)
        j = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        ix = lo[piece, 0] + j // wy[piece]
        iy = lo[piece, 1] + j % wy[piece]
        state[ix * self.ny + iy] = 2
        self.state = state

    def contains(self, x: FloatArray, y: FloatArray, prepared: shapely.Polygon) -> BoolArray:
        """Strict containment of points (exact)."""
        ix = np.floor((x - self.ox) / self.cell).astype(np.intp)
        iy = np.floor((y - self.oy) / self.cell).astype(np.intp)
        ok = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        st = np.zeros(len(x), np.uint8)
        st[ok] = self.state[ix[ok] * self.ny + iy[ok]]
        out = st == 1
        edge = np.flatnonzero(st == 2)
        if len(edge):
            out[edge] = shapely.contains_xy(prepared, x[edge], y[edge])
        return out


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

    def _raster(self, p: int) -> _PolygonRaster:
        rasters: dict[int, _PolygonRaster] = self.__dict__.setdefault("_rasters", {})
        if p not in rasters:
            rasters[p] = _PolygonRaster(self._prepared[p])
        return rasters[p]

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

    def containment(self, points: FloatArray) -> list[tuple[int, npt.NDArray[np.intp]]]:
        """For each polygon holding any point strictly inside: ``(polygon index, point indices)``.

        Args:
            points: ``(M, 2)`` query points.

        Returns:
            One entry per polygon with hits, in polygon order; point indices ascending.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out: list[tuple[int, npt.NDArray[np.intp]]] = []
        if not self.ids or len(pts) == 0:
            return out
        x, y = pts[:, 0], pts[:, 1]
        lo_x = float(x.min())
        active, width, k_lo, k_hi = self._buckets(lo_x, float(x.max()), float(y.min()),
                                                  float(y.max()))
        if len(active) == 0:
            return out
        per_poly = self._bounds_candidates(x, y, active, lo_x, width, k_lo, k_hi)
        prepared = self._prepared
        for p, cand in zip(active.tolist(), per_poly, strict=True):
            if len(cand) == 0:
                continue
            if len(cand) >= RASTER_MIN_POINTS:
                inside = self._raster(p).contains(x[cand], y[cand], prepared[p])
            else:
                inside = shapely.contains_xy(prepared[p], x[cand], y[cand])
            hit = cand[inside]
            if len(hit):
                out.append((p, hit))
        return out

    def _buckets(self, lo_x: float, hi_x: float, lo_y: float, hi_y: float
                 ) -> tuple[IntArray, float, IntArray, IntArray]:
        """The polygons whose bounds meet the points' extent, and the x buckets their bounds
        span: ``(active, bucket width, first bucket, last bucket)``. Points are bucketed along
        x (4096 buckets, at least 1 m wide) so that a polygon only looks at the points in its
        buckets; :meth:`containment` and :meth:`box_point_masks` share the rule."""
        b = self.bounds
        active = np.flatnonzero((b[:, 0] <= hi_x) & (b[:, 2] >= lo_x)
                                & (b[:, 1] <= hi_y) & (b[:, 3] >= lo_y))
        width = max((hi_x - lo_x) / 4096.0, 1.0)
        k_lo = np.clip((b[active, 0] - lo_x) // width, 0, 4095).astype(np.intp)
        k_hi = np.clip((b[active, 2] - lo_x) // width, 0, 4095).astype(np.intp)
        return active, width, k_lo, k_hi

    def box_point_masks(self, centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray,
                        half_length: float, half_width: float, weights: IntArray | None = None
                        ) -> tuple[Int32Array, Int32Array, npt.NDArray[np.uint8]]:
        """:meth:`containment` of the points of oriented boxes, compiled.

        Box ``b``'s points are its corners FL, RL, RR, FR (``box_corners_from_rear_axle``'s
        arithmetic) and its centre, slots 0-4.

        Args:
            centers: ``(B, 2)`` box centres; ``cos_h, sin_h`` ``(B,)`` their heading.
            half_length, half_width: Box half extents.
            weights: ``(B,)`` how many boxes each box stands for (default 1): the candidate
                counts that choose the rasters count each box that often, so a batch of
                distinct boxes takes the rasters of the batch it was taken from.

        Returns:
            ``(offsets (B + 1,), polygon, mask)``: box ``b``'s entries
            ``offsets[b]:offsets[b + 1]`` are the polygons (indices) whose closed bounds hold
            any of its points, each with the points strictly inside it (bit ``slot`` of
            ``mask``).
        """
        n_b = centers.shape[0]
        none = (np.zeros(n_b + 1, np.int32), np.zeros(0, np.int32), np.zeros(0, np.uint8))
        if not self.ids or n_b == 0:
            return none
        hl, hw = float(half_length), float(half_width)
        lo_x, hi_x, lo_y, hi_y = kernels.box_points_extent(centers, cos_h, sin_h, hl, hw)
        active, width, k_lo, k_hi = self._buckets(lo_x, hi_x, lo_y, hi_y)
        if len(active) == 0:
            return none
        inverse = kernels.exact_inverse(width)
        bounds = np.ascontiguousarray(self.bounds[active])
        w = np.ones(n_b, np.intp) if weights is None else np.ascontiguousarray(weights, np.intp)
        counts = kernels.box_point_counts(centers, cos_h, sin_h, hl, hw, lo_x, width, inverse,
                                          k_lo, k_hi, bounds, w)
        # Polygons with many candidates go through their cell raster (as in :meth:`containment`).
        rastered = np.flatnonzero(counts >= RASTER_MIN_POINTS)
        at, frame, size, states = self._raster_table(tuple(active[rastered].tolist()))
        raster_at = np.full(len(active), -1, np.intp)
        raster_frame = np.zeros((len(active), 4))
        raster_size = np.zeros((len(active), 2), np.intp)
        raster_at[rastered], raster_frame[rastered], raster_size[rastered] = at, frame, size
        offsets, poly, mask, exact_at, exact_count, exact_entry, exact_bit, ex, ey = (
            kernels.box_point_masks(centers, cos_h, sin_h, hl, hw, lo_x, width, inverse, k_lo,
                                    k_hi, bounds, counts, raster_at, raster_frame, raster_size,
                                    states))
        prepared = self._prepared
        if EXACT_IN_KERNEL and len(ex):
            open_count, opened = kernels.decide_exact(
                mask, exact_at, exact_count, exact_entry, exact_bit, ex, ey,
                *self._ring_table(tuple(active.tolist())))
            pos = 0
            for a in np.flatnonzero(open_count).tolist():
                n_open = int(open_count[a])
                q = opened[pos:pos + n_open]
                pos += n_open
                inside = shapely.contains_xy(prepared[active[a]], ex[q], ey[q])
                kernels.apply_exact(mask, exact_entry[q], exact_bit[q], inside)
        else:
            for a in np.flatnonzero(exact_count).tolist():
                lo, hi = exact_at[a], exact_at[a] + exact_count[a]
                inside = shapely.contains_xy(prepared[active[a]], ex[lo:hi], ey[lo:hi])
                kernels.apply_exact(mask, exact_entry[lo:hi], exact_bit[lo:hi], inside)
        return offsets, active[poly].astype(np.int32), mask

    def _ring(self, p: int) -> _RingTable | None:
        """Polygon ``p``'s strip table of its exterior ring (``ring_strips``); None for a
        polygon with holes (or not a polygon), whose points stay with shapely."""
        rings: dict[int, _RingTable | None] = self.__dict__.setdefault("_rings", {})
        if p not in rings:
            poly = self.polygons[p]
            table: _RingTable | None = None
            if (shapely.get_type_id(poly) == shapely.GeometryType.POLYGON
                    and shapely.get_num_interior_rings(poly) == 0):
                ring = np.ascontiguousarray(shapely.get_coordinates(poly.exterior), np.float64)
                if len(ring) >= 2:
                    table = ring_strips(ring)
            rings[p] = table
        return rings[p]

    def _ring_table(self, active: tuple[int, ...]
                    ) -> tuple[IntArray, IntArray, FloatArray, IntArray, IntArray, FloatArray]:
        """The strip tables of polygons ``active`` packed for ``kernels.decide_exact``: strip
        start offsets (-1 without a table), strip counts, ``(y0, scale)``, edge offsets, then
        the strip starts and edges (kept per set)."""
        packed: dict[tuple[int, ...], tuple[IntArray, IntArray, FloatArray, IntArray, IntArray,
                                            FloatArray]]
        packed = self.__dict__.setdefault("_ring_tables", {})
        if active not in packed:
            n_a = len(active)
            starts_at = np.full(n_a, -1, np.intp)
            n_strips = np.zeros(n_a, np.intp)
            frame = np.zeros((n_a, 2))
            edges_at = np.zeros(n_a, np.intp)
            starts, edges = [np.zeros(0, np.intp)], [np.zeros((0, 4))]
            n_starts = n_edges = 0
            for a, p in enumerate(active):
                table = self._ring(p)
                if table is None:
                    continue
                y0, scale, st, ed = table
                starts_at[a], n_strips[a], edges_at[a] = n_starts, len(st) - 1, n_edges
                frame[a] = y0, scale
                starts.append(st)
                edges.append(ed)
                n_starts, n_edges = n_starts + len(st), n_edges + len(ed)
            packed[active] = (starts_at, n_strips, frame, edges_at, np.concatenate(starts),
                              np.ascontiguousarray(np.concatenate(edges)))
        return packed[active]

    def _raster_table(self, rastered: tuple[int, ...]
                      ) -> tuple[IntArray, FloatArray, IntArray, npt.NDArray[np.uint8]]:
        """The rasters of polygons ``rastered`` packed for the kernel: offsets of their cell
        states, ``(origin x, origin y, cell, exact inverse)``, ``(nx, ny)`` and the states (kept
        per set)."""
        tables: dict[tuple[int, ...], tuple[IntArray, FloatArray, IntArray,
                                            npt.NDArray[np.uint8]]]
        tables = self.__dict__.setdefault("_raster_tables", {})
        if rastered not in tables:
            rasters = [self._raster(p) for p in rastered]
            sizes = [len(r.state) for r in rasters]
            at = (np.cumsum([0, *sizes])[:-1]).astype(np.intp)
            frame = np.array([[r.ox, r.oy, r.cell, kernels.exact_inverse(r.cell)] for r in rasters],
                             np.float64).reshape(-1, 4)
            size = np.array([[r.nx, r.ny] for r in rasters], np.intp).reshape(-1, 2)
            states = (np.concatenate([r.state for r in rasters]) if rasters
                      else np.zeros(0, np.uint8))
            tables[rastered] = (at, frame, size, states)
        return tables[rastered]

    def _bounds_candidates(self, x: FloatArray, y: FloatArray, active: IntArray, lo_x: float,
                           width: float, k_lo: IntArray, k_hi: IntArray) -> list[IntArray]:
        """Per active polygon, the points in its bucket window and closed bounds, ascending."""
        # A linear-time stable radix sort on small integers.
        bucket = np.minimum(((x - lo_x) / width).astype(np.intp), 4095).astype(np.uint16)
        order = np.argsort(bucket, kind="stable")
        starts = np.searchsorted(bucket[order], np.arange(4097), side="left")
        b = self.bounds
        out = []
        for p, k0, k1 in zip(active.tolist(), k_lo.tolist(), k_hi.tolist(), strict=True):
            cand = order[starts[k0]:starts[k1 + 1]]
            xc, yc = x[cand], y[cand]
            sel = (xc >= b[p, 0]) & (xc <= b[p, 2]) & (yc >= b[p, 1]) & (yc <= b[p, 3])
            out.append(np.sort(cand[sel]))
        return out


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
