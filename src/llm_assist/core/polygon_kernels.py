"""Compiled polygon predicates on closed rings ``(n, 2)`` (first vertex repeated at the end), with
GEOS's arithmetic so that results equal shapely's: distances follow ``DistanceOp`` (containment
of a first vertex, then the smallest segment-to-segment distance, ``Distance::pointToSegment``).
Used by PDM's lead search and the reactive IDM agents."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]

__all__ = ["polygon_distance", "polygon_intersects"]


@njit
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """GEOS ``Distance::pointToSegment``."""
    if ax == bx and ay == by:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2
    if r <= 0.0:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    if r >= 1.0:
        return math.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
    s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2
    return abs(s) * math.sqrt(len2)


@njit
def _segment_segment(ax: float, ay: float, bx: float, by: float,
                     cx: float, cy: float, dx: float, dy: float) -> float:
    """GEOS ``Distance::segmentToSegment`` (0 when the segments cross)."""
    if ax == bx and ay == by:
        return _point_segment(ax, ay, cx, cy, dx, dy)
    if cx == dx and cy == dy:
        return _point_segment(dx, dy, ax, ay, bx, by)
    crossing = False
    if not (max(ax, bx) < min(cx, dx) or max(cx, dx) < min(ax, bx)
            or max(ay, by) < min(cy, dy) or max(cy, dy) < min(ay, by)):
        denom = (bx - ax) * (dy - cy) - (by - ay) * (dx - cx)
        if denom != 0.0:
            r = ((ay - cy) * (dx - cx) - (ax - cx) * (dy - cy)) / denom
            s = ((ay - cy) * (bx - ax) - (ax - cx) * (by - ay)) / denom
            crossing = 0.0 <= r <= 1.0 and 0.0 <= s <= 1.0
    if crossing:
        return 0.0
    return min(_point_segment(ax, ay, cx, cy, dx, dy), _point_segment(bx, by, cx, cy, dx, dy),
               _point_segment(cx, cy, ax, ay, bx, by), _point_segment(dx, dy, ax, ay, bx, by))


@njit
def _inside_or_on(px: float, py: float, ring: FloatArray) -> bool:
    """Whether a point lies in or on a closed ring ``(n, 2)`` (crossing number)."""
    inside = False
    n = ring.shape[0]
    for i in range(n - 1):
        x1, y1, x2, y2 = ring[i, 0], ring[i, 1], ring[i + 1, 0], ring[i + 1, 1]
        if _point_segment(px, py, x1, y1, x2, y2) == 0.0:
            return True
        if (y1 > py) != (y2 > py):
            xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
            if px < xc:
                inside = not inside
    return inside


_PRUNE_MARGIN_M = 1e-9
"""Segment pairs are skipped only when their boxes are this much farther apart than the best
distance so far: far above rounding, so pruning never changes a result."""


@njit
def _box_gap2(ax0: float, ay0: float, ax1: float, ay1: float,
              bx0: float, by0: float, bx1: float, by1: float) -> float:
    """Squared distance of two axis-aligned boxes (0 where they overlap)."""
    gx = max(0.0, max(bx0 - ax1, ax0 - bx1))
    gy = max(0.0, max(by0 - ay1, ay0 - by1))
    return gx * gx + gy * gy


@njit
def _far(gap2: float, best: float) -> bool:
    """Whether a squared box gap exceeds ``best`` by more than the pruning margin."""
    return best < math.inf and gap2 > (best + _PRUNE_MARGIN_M) * (best + _PRUNE_MARGIN_M)


_CHUNK = 8
"""Consecutive segments bounded together: pairs of chunks are pruned before pairs of segments."""


@njit
def _chunk_boxes(a: FloatArray) -> FloatArray:
    """Boxes ``(k, 4)`` of runs of ``_CHUNK`` consecutive segments of a ring."""
    n = a.shape[0] - 1
    k = (n + _CHUNK - 1) // _CHUNK
    out = np.empty((k, 4))
    for c in range(k):
        lo, hi = c * _CHUNK, min((c + 1) * _CHUNK, n) + 1
        out[c, 0], out[c, 1] = a[lo:hi, 0].min(), a[lo:hi, 1].min()
        out[c, 2], out[c, 3] = a[lo:hi, 0].max(), a[lo:hi, 1].max()
    return out


@njit
def _chunk_pairs_min(a: FloatArray, b: FloatArray, i0: int, j0: int, best: float,
                     zero_only: bool) -> float:
    """``best`` lowered by the segment pairs of the chunks starting at segments ``i0`` of ``a``
    and ``j0`` of ``b`` (pairs whose boxes lie too far are skipped; stops at 0)."""
    touch = _PRUNE_MARGIN_M * _PRUNE_MARGIN_M
    for i in range(i0, min(i0 + _CHUNK, a.shape[0] - 1)):
        ax0, ax1 = min(a[i, 0], a[i + 1, 0]), max(a[i, 0], a[i + 1, 0])
        ay0, ay1 = min(a[i, 1], a[i + 1, 1]), max(a[i, 1], a[i + 1, 1])
        for j in range(j0, min(j0 + _CHUNK, b.shape[0] - 1)):
            g = _box_gap2(ax0, ay0, ax1, ay1, min(b[j, 0], b[j + 1, 0]),
                          min(b[j, 1], b[j + 1, 1]), max(b[j, 0], b[j + 1, 0]),
                          max(b[j, 1], b[j + 1, 1]))
            if _far(g, best) or (zero_only and g > touch):
                continue
            d = _segment_segment(a[i, 0], a[i, 1], a[i + 1, 0], a[i + 1, 1],
                                 b[j, 0], b[j, 1], b[j + 1, 0], b[j + 1, 1])
            if d < best:
                best = d
                if d == 0.0:
                    return 0.0
    return best


@njit
def _ring_box_gap2(a: FloatArray, b: FloatArray) -> float:
    """Squared distance of the bounding boxes of two rings (0 where they overlap)."""
    return _box_gap2(a[:, 0].min(), a[:, 1].min(), a[:, 0].max(), a[:, 1].max(),
                     b[:, 0].min(), b[:, 1].min(), b[:, 0].max(), b[:, 1].max())


@njit
def _segments_min(a: FloatArray, b: FloatArray, zero_only: bool) -> float:
    """Smallest ``Distance::segmentToSegment`` over the segment pairs of two rings. Pairs of chunks
    and of segments are visited nearest box first and skipped once their boxes lie farther than
    the best so far (``zero_only``: farther than touching); the first 0 returns."""
    touch = _PRUNE_MARGIN_M * _PRUNE_MARGIN_M
    if a.shape[0] - 1 <= _CHUNK and b.shape[0] - 1 <= _CHUNK:
        # One chunk each (boxes, footprints' rectangles): the same visit without the chunk
        # tables and their sort.
        if zero_only and _ring_box_gap2(a, b) > touch:
            return math.inf
        return _chunk_pairs_min(a, b, 0, 0, math.inf, zero_only)
    ca, cb = _chunk_boxes(a), _chunk_boxes(b)
    na, nb = ca.shape[0], cb.shape[0]
    gaps = np.empty(na * nb)
    for i in range(na):
        for j in range(nb):
            gaps[i * nb + j] = _box_gap2(ca[i, 0], ca[i, 1], ca[i, 2], ca[i, 3],
                                         cb[j, 0], cb[j, 1], cb[j, 2], cb[j, 3])
    order = np.argsort(gaps, kind="mergesort")
    best = math.inf
    for q in order:
        g = gaps[q]
        if _far(g, best) or (zero_only and g > touch):
            break
        best = _chunk_pairs_min(a, b, (q // nb) * _CHUNK, (q % nb) * _CHUNK, best, zero_only)
        if best == 0.0:
            return 0.0
    return best


@njit
def polygon_distance(a: FloatArray, b: FloatArray) -> float:
    """Distance of two polygons given as closed rings ``(n, 2)``, ``(m, 2)`` (0 if they meet)."""
    if _inside_or_on(a[0, 0], a[0, 1], b) or _inside_or_on(b[0, 0], b[0, 1], a):
        return 0.0
    return _segments_min(a, b, False)


@njit
def polygon_intersects(a: FloatArray, b: FloatArray) -> bool:
    """Whether two polygons (closed rings) meet, i.e. :func:`polygon_distance` is 0."""
    if (a[:, 0].max() < b[:, 0].min() or b[:, 0].max() < a[:, 0].min()
            or a[:, 1].max() < b[:, 1].min() or b[:, 1].max() < a[:, 1].min()):
        return False
    if _inside_or_on(a[0, 0], a[0, 1], b) or _inside_or_on(b[0, 0], b[0, 1], a):
        return True
    return _segments_min(a, b, True) == 0.0
