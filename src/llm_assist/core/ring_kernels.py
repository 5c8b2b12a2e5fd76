"""Compiled strict point-in-ring tests that equal GEOS's ``contains`` of a point in a polygon
without holes, or say they cannot decide.

GEOS locates a point with a ray-crossing count (``RayCrossingCounter::countSegment``: a vertex
hit or a point on a horizontal edge is on the boundary, the half-open edge rule, an orientation
of 0 on the boundary; an odd count is inside). Its comparisons are exact, so only the
orientation needs care: it is taken from GEOS's own floating-point filter
(``CGAlgorithmsDD::orientationIndexFilter``, Shewchuk's bound), whose answer is the exact sign.
Where the filter cannot decide (a point within ~1e-15 relative of an edge's line) GEOS goes on in
double-double arithmetic; here the point is left undecided for the caller to ask GEOS. A result
that is decided is thus the exact strict interior test, which is what GEOS computes.

Each ring comes with a strip table along y: a point reads only the edges whose closed y range
may hold its y (the strip rule is monotonic in y, so every such edge is listed in its strip);
no other edge can change GEOS's count.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["INSIDE", "OUTSIDE", "UNDECIDED", "locate_in_ring", "orientation_filter",
           "ring_strips"]

OUTSIDE, INSIDE, UNDECIDED = 0, 1, 2
"""Results of :func:`locate_in_ring` (outside includes the boundary: ``contains`` is strict)."""

_SAFE_EPSILON = 1e-15
"""GEOS's ``DP_SAFE_EPSILON`` of the orientation filter."""

_TINY = 1e-290
"""Products below this magnitude (but not 0) may have underflowed: left undecided."""


@njit
def _sign(x: float) -> int:
    return 1 if x > 0.0 else (-1 if x < 0.0 else 0)


@njit
def orientation_filter(pax: float, pay: float, pbx: float, pby: float, pcx: float,
                       pcy: float) -> int:
    """GEOS's ``orientationIndexFilter``: the orientation of ``c`` to ``a -> b`` (1 left, -1
    right, 0 collinear) where double arithmetic decides it, else 2."""
    detleft = (pax - pcx) * (pby - pcy)
    detright = (pay - pcy) * (pbx - pcx)
    if (detleft != 0.0 and abs(detleft) < _TINY) or (detright != 0.0 and abs(detright) < _TINY):
        return 2
    det = detleft - detright
    if detleft > 0.0:
        if detright <= 0.0:
            return _sign(det)
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return _sign(det)
        detsum = -detleft - detright
    else:
        return _sign(det)
    errbound = _SAFE_EPSILON * detsum
    if det >= errbound or -det >= errbound:
        return _sign(det)
    return 2


@njit
def _strip(y: float, y0: float, scale: float, n_strips: int) -> int:
    """The strip of ``y``: ``(y - y0) * scale`` truncated, clamped to the table (monotonic in
    ``y``, which is all the table needs)."""
    k = (y - y0) * scale
    if not k > 0.0:  # also NaN
        return 0
    return min(int(k), n_strips - 1) if k < n_strips else n_strips - 1


@njit
def ring_strips(ring: FloatArray) -> tuple[float, float, IntArray, FloatArray]:
    """The strip table of a closed ring ``(n, 2)``: ``(y0, scale, starts (K + 1,), edges (E,
    4))``, strip ``k``'s edges (``x1, y1, x2, y2``, in ring order) at ``starts[k]:starts[k +
    1]``; ``K`` is the number of edges, each listed in every strip its closed y range meets."""
    n_edges = ring.shape[0] - 1
    k_strips = max(n_edges, 1)
    y0, y1 = np.inf, -np.inf
    for i in range(ring.shape[0]):
        y0, y1 = min(y0, ring[i, 1]), max(y1, ring[i, 1])
    scale = k_strips / (y1 - y0) if n_edges > 0 and y1 > y0 else 0.0
    starts = np.zeros(k_strips + 1, np.intp)
    for i in range(n_edges):
        lo = _strip(min(ring[i, 1], ring[i + 1, 1]), y0, scale, k_strips)
        hi = _strip(max(ring[i, 1], ring[i + 1, 1]), y0, scale, k_strips)
        for k in range(lo, hi + 1):
            starts[k + 1] += 1
    for k in range(k_strips):
        starts[k + 1] += starts[k]
    fill = starts[:-1].copy()
    edges = np.empty((starts[k_strips], 4))
    for i in range(n_edges):
        lo = _strip(min(ring[i, 1], ring[i + 1, 1]), y0, scale, k_strips)
        hi = _strip(max(ring[i, 1], ring[i + 1, 1]), y0, scale, k_strips)
        for k in range(lo, hi + 1):
            edges[fill[k], 0], edges[fill[k], 1] = ring[i, 0], ring[i, 1]
            edges[fill[k], 2], edges[fill[k], 3] = ring[i + 1, 0], ring[i + 1, 1]
            fill[k] += 1
    return y0, scale, starts, edges


@njit
def locate_in_ring(px: float, py: float, y0: float, scale: float, starts: IntArray,
                   edges: FloatArray) -> int:
    """:data:`INSIDE` where ``(px, py)`` lies strictly inside the ring, :data:`OUTSIDE` where
    it lies outside or on it, :data:`UNDECIDED` where the orientation filter cannot tell (the
    strip table from :func:`ring_strips`)."""
    k = _strip(py, y0, scale, starts.shape[0] - 1)
    crossings = 0
    for q in range(starts[k], starts[k + 1]):
        x1, y1, x2, y2 = edges[q, 0], edges[q, 1], edges[q, 2], edges[q, 3]
        if x1 < px and x2 < px:  # strictly left of the point
            continue
        if px == x2 and py == y2:  # a vertex
            return OUTSIDE
        if y1 == py and y2 == py:  # horizontal: on it or not counted
            if min(x1, x2) <= px <= max(x1, x2):
                return OUTSIDE
            continue
        if (y1 > py and y2 <= py) or (y2 > py and y1 <= py):
            sign = orientation_filter(x1, y1, x2, y2, px, py)
            if sign == 2:
                return UNDECIDED
            if sign == 0:
                return OUTSIDE
            if y2 < y1:
                sign = -sign
            if sign > 0:
                crossings += 1
    return INSIDE if crossings % 2 == 1 else OUTSIDE
