"""Lane surface geometry: aligned centre / edge arrays, polygons, slicing and width limits."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from shapely import STRtree

from llm_assist.core.path import Path

FloatArray = npt.NDArray[np.float64]
EPS = 1e-6

@dataclass(frozen=True, slots=True, eq=False)
class Strip:
    """A lane surface described by aligned centre / left / right vertex arrays ``(N, 2)``.

    ``exact`` strips rebuild their polygon from the arrays when sliced; the others (source
    polygons) cut the polygon at the slice ends.
    """

    xy: FloatArray
    left: FloatArray
    right: FloatArray
    s: FloatArray
    polygon: shapely.Polygon
    exact: bool

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def slice(self, s0: float, s1: float) -> Strip:
        """The part between arc lengths ``s0 < s1``."""
        inner = (self.s > s0 + EPS) & (self.s < s1 - EPS)
        parts = []
        for arr in (self.xy, self.left, self.right):
            a = interp_rows(self.s, arr, s0)
            b = interp_rows(self.s, arr, s1)
            parts.append(np.vstack([a[None], arr[inner], b[None]]))
        xy, left, right = parts
        s = arc_length(xy)
        if self.exact:
            poly = strip_polygon(left, right)
        else:
            poly = cut_polygon(self.polygon, self, s0, s1)
        return Strip(xy, left, right, s, poly, self.exact)

    @staticmethod
    def concatenate(strips: Sequence[Strip]) -> Strip:
        xy = np.vstack([st.xy for st in strips])
        left = np.vstack([st.left for st in strips])
        right = np.vstack([st.right for st in strips])
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-6])
        xy, left, right = xy[keep], left[keep], right[keep]
        poly = single_polygon([st.polygon for st in strips])
        return Strip(xy, left, right, arc_length(xy), poly, all(st.exact for st in strips))


def arc_length(xy: FloatArray) -> FloatArray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def interp_rows(s: FloatArray, arr: FloatArray, q: float) -> FloatArray:
    return np.array([np.interp(q, s, arr[:, 0]), np.interp(q, s, arr[:, 1])])


def left_normals(xy: FloatArray) -> FloatArray:
    """Unit left normals ``(N, 2)`` from central-difference tangents."""
    t = np.gradient(xy, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def polygon_parts(geom: shapely.Geometry) -> list[shapely.Polygon]:
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, shapely.Polygon):
        return [geom]
    if isinstance(geom, shapely.MultiPolygon | shapely.GeometryCollection):
        return [p for g in geom.geoms for p in polygon_parts(g)]
    return []


def single_polygon(geoms: Iterable[shapely.Geometry]) -> shapely.Polygon:
    """Union of polygons as one valid Polygon (closing small gaps; largest part as last resort)."""
    parts = [p for g in geoms for p in polygon_parts(shapely.make_valid(g))]
    parts = [p for p in parts if p.area > 1e-9]
    if not parts:
        raise ValueError("no polygon area")
    union = shapely.union_all(parts)
    if isinstance(union, shapely.Polygon):
        return union
    for r in (0.25, 1.0):
        closed = union.buffer(r, join_style="mitre").buffer(-r, join_style="mitre")
        if isinstance(closed, shapely.Polygon) and closed.area >= 0.99 * union.area:
            return closed
    hull = union.convex_hull
    return hull if isinstance(hull, shapely.Polygon) else max(polygon_parts(union),
                                                               key=lambda p: p.area)


def strip_polygon(left: FloatArray, right: FloatArray) -> shapely.Polygon:
    """The polygon between two aligned edges; self-intersections (tight turns) are repaired by a
    union of per-segment quads."""
    ring = np.vstack([left, right[::-1]])
    poly = shapely.Polygon(ring)
    if poly.is_valid and poly.area > 0:
        return poly
    quads = shapely.polygons(
        np.stack([left[:-1], left[1:], right[1:], right[:-1]], axis=1)
    )
    return single_polygon(shapely.make_valid(quads))


def cut_polygon(poly: shapely.Polygon, strip: Strip, s0: float, s1: float) -> shapely.Polygon:
    """The part of a source polygon between the perpendiculars at ``s0`` and ``s1``."""
    reach = 4.0 * float(np.max(np.hypot(*(strip.left - strip.right).T))) + 10.0
    geom: shapely.Geometry = poly
    path = Path(strip.xy)
    if s0 > EPS:
        geom = geom.difference(_half_box(path, s0, reach, forward=False))
    if s1 < strip.length - EPS:
        geom = geom.difference(_half_box(path, s1, reach, forward=True))
    parts = polygon_parts(shapely.make_valid(geom))
    if not parts:  # degenerate: fall back to the offset edges
        return strip_polygon(*sliced_edges(strip, s0, s1))
    mid = shapely.Point(path.interpolate(0.5 * (s0 + s1))[:2])
    return min(parts, key=lambda p: (p.distance(mid), -p.area))


def sliced_edges(strip: Strip, s0: float, s1: float) -> tuple[FloatArray, FloatArray]:
    inner = (strip.s > s0 + EPS) & (strip.s < s1 - EPS)
    out = []
    for arr in (strip.left, strip.right):
        out.append(np.vstack([interp_rows(strip.s, arr, s0)[None], arr[inner],
                              interp_rows(strip.s, arr, s1)[None]]))
    return out[0], out[1]


def _half_box(path: Path, s: float, reach: float, *, forward: bool) -> shapely.Polygon:
    """A square of side ``reach`` with one edge on the path's normal at ``s``, ahead or behind."""
    x, y, _ = path.interpolate(s)
    seg = int(np.clip(np.searchsorted(path.s, s, side="right") - 1, 0, max(len(path.s) - 2, 0)))
    d = path.xy[min(seg + 1, len(path.xy) - 1)] - path.xy[seg]
    h = float(np.arctan2(d[1], d[0]))
    u = np.array([np.cos(h), np.sin(h)]) * (1.0 if forward else -1.0)
    n = np.array([-u[1], u[0]])
    p = np.array([x, y])
    return shapely.Polygon([p + reach * n, p + reach * n + reach * u,
                            p - reach * n + reach * u, p - reach * n])


def limit_half_widths(
    xys: Sequence[FloatArray], half: Sequence[FloatArray | None], *, max_half_m: float,
    min_half_m: float,
) -> list[FloatArray | None]:
    """Cap widened lanes' half widths at half the distance to the nearest roughly parallel centre
    line on each side, so that side-by-side lanes tile the road instead of overlapping.

    Rays of length ``2 * max_half_m`` go left and right from every vertex and are
    intersected (analytically, vectorised) with every other lane's centre-line segments; hits on
    segments crossing at more than 30 degrees (intersections) are ignored.
    """
    todo = [i for i, h in enumerate(half) if h is not None]
    if not todo or len(xys) < 2:
        return list(half)
    seg_a = np.vstack([x[:-1] for x in xys])
    seg_b = np.vstack([x[1:] for x in xys])
    seg_owner = np.concatenate([np.full(len(x) - 1, i) for i, x in enumerate(xys)])
    tree = STRtree(shapely.linestrings(np.stack([seg_a, seg_b], axis=1)))
    reach = 2.0 * max_half_m
    out = [None if h is None else h.copy() for h in half]
    owner = np.concatenate([np.full(len(xys[i]), i) for i in todo])
    vidx = np.concatenate([np.arange(len(xys[i])) for i in todo])
    pts = np.vstack([xys[i] for i in todo])
    normals = np.vstack([left_normals(xys[i]) for i in todo])
    tangent = np.column_stack([normals[:, 1], -normals[:, 0]])
    cos30 = np.cos(np.deg2rad(30))
    for side, sign in ((0, 1.0), (1, -1.0)):
        d = sign * reach * normals
        boxes = shapely.box(np.minimum(pts[:, 0], pts[:, 0] + d[:, 0]),
                            np.minimum(pts[:, 1], pts[:, 1] + d[:, 1]),
                            np.maximum(pts[:, 0], pts[:, 0] + d[:, 0]),
                            np.maximum(pts[:, 1], pts[:, 1] + d[:, 1]))
        r, k = tree.query(boxes)
        keep = seg_owner[k] != owner[r]
        r, k = r[keep], k[keep]
        if len(r) == 0:
            continue
        e = seg_b[k] - seg_a[k]
        seg_len = np.hypot(e[:, 0], e[:, 1])
        ok = seg_len > 1e-9
        r, k, e, seg_len = r[ok], k[ok], e[ok], seg_len[ok]
        parallel = np.abs((e[:, 0] * tangent[r, 0] + e[:, 1] * tangent[r, 1]) / seg_len) > cos30
        r, k, e = r[parallel], k[parallel], e[parallel]
        # Solve pts + t * d = seg_a + u * e for (t, u).
        dr = d[r]
        den = dr[:, 0] * e[:, 1] - dr[:, 1] * e[:, 0]
        w = seg_a[k] - pts[r]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
            u = (w[:, 0] * dr[:, 1] - w[:, 1] * dr[:, 0]) / den
        hit = np.isfinite(t) & (t > 0.01 / reach) & (t <= 1) & (u >= 0) & (u <= 1)
        nearest = np.full(len(pts), np.inf)
        np.minimum.at(nearest, r[hit], t[hit] * reach)
        cap = np.maximum(0.5 * nearest, 0.5 * min_half_m)
        for i in todo:
            sel = owner == i
            arr = out[i]
            assert arr is not None
            arr[vidx[sel], side] = np.minimum(arr[vidx[sel], side], cap[sel])
    return out


def align_edge(xy: FloatArray, edge: FloatArray) -> FloatArray:
    """Points of ``edge`` aligned with the centre-line vertices (nearest point on the edge)."""
    if len(edge) == len(xy):
        return edge
    line = shapely.LineString(edge) if len(edge) > 1 else shapely.LineString([edge[0], edge[0]])
    pts = shapely.points(xy)
    proj = shapely.line_interpolate_point(line, shapely.line_locate_point(line, pts))
    return shapely.get_coordinates(proj)


def clean_centerline(xy: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.intp]] | None:
    """Finite, de-duplicated ``(N, 2)`` vertices and the indices of the kept input rows."""
    try:
        arr = np.asarray(xy, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[1] < 2 or len(arr) < 2:
        return None
    idx = np.flatnonzero(np.all(np.isfinite(arr[:, :2]), axis=1))
    pts = arr[idx, :2]
    if len(pts) < 2:
        return None
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-3])
    pts, idx = pts[keep], idx[keep]
    if len(pts) < 2 or arc_length(pts)[-1] < 0.05:
        return None
    return pts, idx




def turn_type(baseline: Path) -> str:
    """nuPlan turn type of a connector from its heading change: STRAIGHT within 30 degrees,
    LEFT / RIGHT beyond, UTURN beyond 150 degrees."""
    dh = float(baseline.heading[-1] - baseline.heading[0])
    if abs(dh) > np.deg2rad(150):
        return "UTURN"
    if dh > np.deg2rad(30):
        return "LEFT"
    if dh < -np.deg2rad(30):
        return "RIGHT"
    return "STRAIGHT"
