"""Containment of ego box points in the drivable-area polygons
(``drivable.DrivableAreaMap.box_point_matches``), compiled.

Box ``b``'s points are its four corners then its centre, point index ``5 b + slot``. A point
is a candidate of polygon ``a`` when its x bucket lies in the polygon's bucket window and the
point in the polygon's closed bounds (the numpy path's selection,
``DrivableAreaMap.containment``). A candidate of a polygon with a cell raster is decided by its
cell where the cell lies wholly inside or outside (``_PolygonRaster``); every other candidate is
left to the exact test (shapely), as on the numpy path.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
UInt8Array = npt.NDArray[np.uint8]
Int32Array = npt.NDArray[np.int32]

__all__ = ["box_point_counts", "box_point_states", "box_points_extent", "exact_inverse"]

N_BUCKETS = 4096
"""x buckets of the candidate selection (``DrivableAreaMap.containment``)."""

UNKNOWN = 2
"""State of a candidate the exact test decides (0 outside, 1 inside)."""


@njit
def box_points_extent(corners: FloatArray, centers: FloatArray
                      ) -> tuple[float, float, float, float]:
    """``(min x, max x, min y, max y)`` of all box points, NaN if any coordinate is NaN (as
    numpy's ``min`` / ``max``)."""
    lo_x, hi_x, lo_y, hi_y = np.inf, -np.inf, np.inf, -np.inf
    nan_x, nan_y = False, False
    for b in range(centers.shape[0]):
        for slot in range(5):
            if slot < 4:
                x, y = corners[b, slot, 0], corners[b, slot, 1]
            else:
                x, y = centers[b, 0], centers[b, 1]
            nan_x |= np.isnan(x)
            nan_y |= np.isnan(y)
            lo_x, hi_x = min(lo_x, x), max(hi_x, x)
            lo_y, hi_y = min(lo_y, y), max(hi_y, y)
    if nan_x:
        lo_x = hi_x = np.nan
    if nan_y:
        lo_y = hi_y = np.nan
    return lo_x, hi_x, lo_y, hi_y


@njit
def _bucket_table(k_lo: IntArray, k_hi: IntArray) -> tuple[IntArray, IntArray]:
    """Polygons of each bucket, in polygon order, as a CSR table ``(starts, polygons)``."""
    n_a = k_lo.shape[0]
    starts = np.zeros(N_BUCKETS + 1, np.intp)
    for a in range(n_a):
        for k in range(k_lo[a], k_hi[a] + 1):
            starts[k + 1] += 1
    for k in range(N_BUCKETS):
        starts[k + 1] += starts[k]
    fill = starts[:-1].copy()
    polys = np.empty(starts[N_BUCKETS], np.intp)
    for a in range(n_a):
        for k in range(k_lo[a], k_hi[a] + 1):
            polys[fill[k]] = a
            fill[k] += 1
    return starts, polys


@njit
def _in_bounds(x: float, y: float, bounds: FloatArray, a: int) -> bool:
    return x >= bounds[a, 0] and x <= bounds[a, 2] and y >= bounds[a, 1] and y <= bounds[a, 3]


@njit
def _quotient(d: float, size: float, inverse: float) -> float:
    """``d / size``; a product with ``inverse`` where that is exact (``size`` a power of two,
    ``inverse`` its reciprocal: both round the same real number), else 0 for a division."""
    return d * inverse if inverse != 0.0 else d / size


@njit
def _bucket(x: float, lo_x: float, width: float, inverse: float) -> int:
    return min(int(_quotient(x - lo_x, width, inverse)), N_BUCKETS - 1)


def exact_inverse(size: float) -> float:
    """``1 / size`` where ``size`` is a power of two (the product then equals the division),
    else 0 (:func:`_quotient` divides)."""
    return 1.0 / size if size > 0.0 and math.frexp(size)[0] == 0.5 else 0.0


@njit
def box_point_counts(corners: FloatArray, centers: FloatArray, lo_x: float, width: float,
                     width_inverse: float, k_lo: IntArray, k_hi: IntArray, bounds: FloatArray
                     ) -> IntArray:
    """Candidates of each polygon ``(A,)``.

    A box whose points' bounds lie in a polygon's closed bounds and bucket window gives it five
    candidates, one whose points' bounds miss them none (the bucket is monotonic in x); the
    other boxes are counted point by point.

    Args:
        corners, centers: ``(B, 4, 2)`` and ``(B, 2)`` box corners and centres.
        lo_x, width: The buckets: ``int((x - lo_x) / width)``, at most 4095;
            ``width_inverse`` from :func:`exact_inverse`.
        k_lo, k_hi: ``(A,)`` each polygon's bucket window.
        bounds: ``(A, 4)`` polygon bounds (minx, miny, maxx, maxy).
    """
    n_a = bounds.shape[0]
    counts = np.zeros(n_a, np.intp)
    for b in range(centers.shape[0]):
        lox, hix = centers[b, 0], centers[b, 0]
        loy, hiy = centers[b, 1], centers[b, 1]
        for c in range(4):
            lox, hix = min(lox, corners[b, c, 0]), max(hix, corners[b, c, 0])
            loy, hiy = min(loy, corners[b, c, 1]), max(hiy, corners[b, c, 1])
        k0 = _bucket(lox, lo_x, width, width_inverse)
        k1 = _bucket(hix, lo_x, width, width_inverse)
        for a in range(n_a):
            if (hix < bounds[a, 0] or lox > bounds[a, 2] or hiy < bounds[a, 1]
                    or loy > bounds[a, 3] or k1 < k_lo[a] or k0 > k_hi[a]):
                continue
            if (lox >= bounds[a, 0] and hix <= bounds[a, 2] and loy >= bounds[a, 1]
                    and hiy <= bounds[a, 3] and k0 >= k_lo[a] and k1 <= k_hi[a]):
                counts[a] += 5
                continue
            for slot in range(5):
                if slot < 4:
                    x, y = corners[b, slot, 0], corners[b, slot, 1]
                else:
                    x, y = centers[b, 0], centers[b, 1]
                k = _bucket(x, lo_x, width, width_inverse)
                if k_lo[a] <= k <= k_hi[a] and _in_bounds(x, y, bounds, a):
                    counts[a] += 1
    return counts


@njit
def box_point_states(
    corners: FloatArray, centers: FloatArray, lo_x: float, width: float, width_inverse: float,
    k_lo: IntArray, k_hi: IntArray, bounds: FloatArray, counts: IntArray, raster_at: IntArray,
    raster_frame: FloatArray, raster_size: IntArray, raster_states: UInt8Array,
) -> tuple[Int32Array, Int32Array, UInt8Array, IntArray, IntArray, IntArray, FloatArray,
           FloatArray]:
    """The candidate polygons of every box point with their states, and the candidates left to
    the exact test, per polygon.

    Args:
        corners ... bounds: As :func:`box_point_counts`; ``counts`` its result.
        raster_at: ``(A,)`` offset of polygon ``a``'s cell states in ``raster_states``, -1
            without a raster.
        raster_frame: ``(A, 4)`` raster origin x, y, cell size and :func:`exact_inverse` of
            it; ``raster_size (A, 2)`` its cells along x and y (``_PolygonRaster``).
        raster_states: The rasters' cell states (0 outside, 1 inside, 2 boundary), cell
            ``ix * ny + iy``.

    Returns:
        ``(point_offsets (5 B + 1,), polygon, state, exact_at (A,), exact_count (A,),
        exact_match, exact_x, exact_y)``: point ``i``'s candidate polygons are
        ``polygon[point_offsets[i]:point_offsets[i + 1]]`` (ascending), ``state`` 0 outside,
        1 inside, 2 unknown; polygon ``a``'s unknown candidates (ascending points) are
        ``exact_match[exact_at[a]:exact_at[a] + exact_count[a]]``, at ``exact_x, exact_y``.
    """
    n_a = bounds.shape[0]
    m = 5 * centers.shape[0]
    starts, polys = _bucket_table(k_lo, k_hi)
    exact_at = np.zeros(n_a, np.intp)
    for a in range(1, n_a):
        exact_at[a] = exact_at[a - 1] + counts[a - 1]
    total = exact_at[n_a - 1] + counts[n_a - 1] if n_a else 0
    point_off = np.empty(m + 1, np.int32)
    poly = np.empty(total, np.int32)
    state = np.empty(total, np.uint8)
    exact_count = np.zeros(n_a, np.intp)
    exact_match = np.empty(total, np.intp)  # slots of counts[a]; only the unknowns written
    exact_x = np.empty(total)
    exact_y = np.empty(total)
    q_out = 0
    for b in range(centers.shape[0]):
        for slot in range(5):
            point_off[5 * b + slot] = q_out
            if slot < 4:
                x, y = corners[b, slot, 0], corners[b, slot, 1]
            else:
                x, y = centers[b, 0], centers[b, 1]
            k = _bucket(x, lo_x, width, width_inverse)
            for q in range(starts[k], starts[k + 1]):
                a = polys[q]
                if not _in_bounds(x, y, bounds, a):
                    continue
                st = UNKNOWN
                at = raster_at[a]
                if at >= 0:
                    cell, inv = raster_frame[a, 2], raster_frame[a, 3]
                    fx = np.floor(_quotient(x - raster_frame[a, 0], cell, inv))
                    fy = np.floor(_quotient(y - raster_frame[a, 1], cell, inv))
                    nx, ny = raster_size[a, 0], raster_size[a, 1]
                    st = 0
                    if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
                        st = raster_states[at + int(fx) * ny + int(fy)]
                poly[q_out] = a
                state[q_out] = st
                if st == UNKNOWN:
                    e = exact_at[a] + exact_count[a]
                    exact_match[e] = q_out
                    exact_x[e], exact_y[e] = x, y
                    exact_count[a] += 1
                q_out += 1
    point_off[m] = q_out
    return point_off, poly, state, exact_at, exact_count, exact_match, exact_x, exact_y
