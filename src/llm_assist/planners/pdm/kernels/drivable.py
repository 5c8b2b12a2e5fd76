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

__all__ = ["box_point_candidates", "box_points_extent", "exact_inverse", "match_states"]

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
def box_point_candidates(
    corners: FloatArray, centers: FloatArray, lo_x: float, width: float, width_inverse: float,
    k_lo: IntArray, k_hi: IntArray, bounds: FloatArray,
) -> tuple[Int32Array, Int32Array, IntArray]:
    """The candidate polygons of every box point.

    Args:
        corners, centers: ``(B, 4, 2)`` and ``(B, 2)`` box corners and centres.
        lo_x, width: The buckets: ``int((x - lo_x) / width)``, at most 4095;
            ``width_inverse`` from :func:`exact_inverse`.
        k_lo, k_hi: ``(A,)`` each polygon's bucket window.
        bounds: ``(A, 4)`` polygon bounds (minx, miny, maxx, maxy).

    Returns:
        ``(point_offsets (5 B + 1,), polygon, counts (A,))``: point ``i``'s candidate polygons
        are ``polygon[point_offsets[i]:point_offsets[i + 1]]``, ascending; ``counts`` the
        candidates of each polygon.
    """
    n_a = bounds.shape[0]
    m = 5 * centers.shape[0]
    starts, polys = _bucket_table(k_lo, k_hi)
    per_point = 0
    for k in range(N_BUCKETS):
        per_point = max(per_point, starts[k + 1] - starts[k])
    counts = np.zeros(n_a, np.intp)
    point_off = np.empty(m + 1, np.int32)
    poly = np.empty(m + 5 * per_point, np.int32)
    b, q_out = 0, 0
    while True:  # the fill stops where a box might not fit; grow and go on
        b, q_out = _fill_candidates(corners, centers, lo_x, width, width_inverse, bounds,
                                    starts, polys, per_point, b, q_out, point_off, poly, counts)
        if b == centers.shape[0]:
            break
        grown = np.empty(2 * poly.shape[0], np.int32)
        grown[:q_out] = poly[:q_out]
        poly = grown
    point_off[m] = q_out
    return point_off, poly[:q_out], counts


@njit
def _fill_candidates(corners: FloatArray, centers: FloatArray, lo_x: float, width: float,
                     width_inverse: float, bounds: FloatArray, starts: IntArray, polys: IntArray,
                     per_point: int, b0: int, q_out: int, point_off: Int32Array,
                     poly: Int32Array, counts: IntArray) -> tuple[int, int]:
    """:func:`box_point_candidates` from box ``b0`` on, while ``poly`` has room for a box;
    returns the next box and the matches so far."""
    cap = poly.shape[0]
    for b in range(b0, centers.shape[0]):
        if q_out + 5 * per_point > cap:
            return b, q_out
        for slot in range(5):
            point_off[5 * b + slot] = q_out
            if slot < 4:
                x, y = corners[b, slot, 0], corners[b, slot, 1]
            else:
                x, y = centers[b, 0], centers[b, 1]
            k = _bucket(x, lo_x, width, width_inverse)
            for q in range(starts[k], starts[k + 1]):
                a = polys[q]
                if _in_bounds(x, y, bounds, a):
                    poly[q_out] = a
                    counts[a] += 1
                    q_out += 1
    return centers.shape[0], q_out


@njit
def match_states(
    corners: FloatArray, centers: FloatArray, point_off: Int32Array, poly: Int32Array,
    n_polygons: int, raster_at: IntArray, raster_frame: FloatArray, raster_size: IntArray,
    raster_states: UInt8Array,
) -> tuple[UInt8Array, IntArray, IntArray, FloatArray, FloatArray]:
    """The state of every match of :func:`box_point_candidates`, and the matches left to the
    exact test, per polygon.

    Args:
        corners, centers: As :func:`box_point_candidates`; ``point_off``, ``poly`` its result.
        n_polygons: Polygons A.
        raster_at: ``(A,)`` offset of polygon ``a``'s cell states in ``raster_states``, -1
            without a raster.
        raster_frame: ``(A, 4)`` raster origin x, y, cell size and :func:`exact_inverse` of
            it; ``raster_size (A, 2)`` its cells along x and y (``_PolygonRaster``).
        raster_states: The rasters' cell states (0 outside, 1 inside, 2 boundary), cell
            ``ix * ny + iy``.

    Returns:
        ``(state, exact_offsets (A + 1,), exact_match, exact_x, exact_y)``: ``state`` 0
        outside, 1 inside, 2 unknown; the unknown matches of polygon ``a`` are
        ``exact_match[exact_offsets[a]:exact_offsets[a + 1]]`` (ascending) at ``exact_x,
        exact_y``.
    """
    state = np.empty(poly.shape[0], np.uint8)
    exact_off = np.zeros(n_polygons + 1, np.intp)
    for b in range(centers.shape[0]):
        for slot in range(5):
            i = 5 * b + slot
            if slot < 4:
                x, y = corners[b, slot, 0], corners[b, slot, 1]
            else:
                x, y = centers[b, 0], centers[b, 1]
            for q in range(point_off[i], point_off[i + 1]):
                a = poly[q]
                at = raster_at[a]
                st = UNKNOWN
                if at >= 0:
                    cell, inv = raster_frame[a, 2], raster_frame[a, 3]
                    fx = np.floor(_quotient(x - raster_frame[a, 0], cell, inv))
                    fy = np.floor(_quotient(y - raster_frame[a, 1], cell, inv))
                    nx, ny = raster_size[a, 0], raster_size[a, 1]
                    st = 0
                    if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
                        st = raster_states[at + int(fx) * ny + int(fy)]
                state[q] = st
                if st == UNKNOWN:
                    exact_off[a + 1] += 1
    for a in range(n_polygons):
        exact_off[a + 1] += exact_off[a]
    fill = exact_off[:-1].copy()
    exact_match = np.empty(exact_off[n_polygons], np.intp)
    exact_x = np.empty(exact_off[n_polygons])
    exact_y = np.empty(exact_off[n_polygons])
    for b in range(centers.shape[0]):
        for slot in range(5):
            i = 5 * b + slot
            for q in range(point_off[i], point_off[i + 1]):
                if state[q] != UNKNOWN:
                    continue
                e = fill[poly[q]]
                exact_match[e] = q
                if slot < 4:
                    exact_x[e], exact_y[e] = corners[b, slot, 0], corners[b, slot, 1]
                else:
                    exact_x[e], exact_y[e] = centers[b, 0], centers[b, 1]
                fill[poly[q]] += 1
    return state, exact_off, exact_match, exact_x, exact_y
