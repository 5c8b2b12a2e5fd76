"""Containment of the points of oriented boxes (ego poses) in the drivable-area polygons
(``drivable.DrivableAreaMap.box_point_masks``), compiled.

Box ``b``'s points are its four corners (FL, RL, RR, FR, with the arithmetic of
``kernels.scorer.rear_axle_boxes``) then its centre, slot 0-4. A point is a candidate of
polygon ``a`` when its x bucket lies in the polygon's bucket window and the point in the
polygon's closed bounds (the numpy path's selection, ``DrivableAreaMap.containment``). A
candidate of a polygon with a cell raster is decided by its cell where the cell lies wholly
inside or outside (``_PolygonRaster``); every other candidate is left to the exact test
(shapely on the numpy path; here :func:`decide_exact` with GEOS's point-in-ring arithmetic,
shapely only for the points it cannot decide). Corners are computed where they are read, not
stored (1.4 M of them in the 8505-proposal sweep).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.core.ring_kernels import INSIDE, UNDECIDED, locate_in_ring

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
UInt8Array = npt.NDArray[np.uint8]
Int32Array = npt.NDArray[np.int32]

__all__ = ["apply_exact", "box_point_counts", "box_point_masks", "box_points_extent",
           "decide_exact", "exact_inverse"]

N_BUCKETS = 4096
"""x buckets of the candidate selection (``DrivableAreaMap.containment``)."""


@njit
def _box_points(centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, half_l: float,
                half_w: float, b: int, xs: FloatArray, ys: FloatArray) -> None:
    """Box ``b``'s five points into ``xs, ys`` ``(5,)`` (``rear_axle_boxes``' corner formula)."""
    cx, cy = centers[b, 0], centers[b, 1]
    c, s = cos_h[b], sin_h[b]
    lon_x, lon_y = c * half_l, s * half_l
    lat_x, lat_y = -s * half_w, c * half_w
    xs[0], ys[0] = cx + lon_x + lat_x, cy + lon_y + lat_y
    xs[1], ys[1] = cx - lon_x + lat_x, cy - lon_y + lat_y
    xs[2], ys[2] = cx - lon_x - lat_x, cy - lon_y - lat_y
    xs[3], ys[3] = cx + lon_x - lat_x, cy + lon_y - lat_y
    xs[4], ys[4] = cx, cy


@njit
def box_points_extent(centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray,
                      half_l: float, half_w: float) -> tuple[float, float, float, float]:
    """``(min x, max x, min y, max y)`` of all box points, NaN if any coordinate is NaN (as
    numpy's ``min`` / ``max``).

    Args:
        centers: ``(B, 2)`` box centres; ``cos_h, sin_h`` ``(B,)`` their heading.
        half_l, half_w: Half length and width.
    """
    lo_x, hi_x, lo_y, hi_y = np.inf, -np.inf, np.inf, -np.inf
    nan_x, nan_y = False, False
    xs, ys = np.empty(5), np.empty(5)
    for b in range(centers.shape[0]):
        _box_points(centers, cos_h, sin_h, half_l, half_w, b, xs, ys)
        for slot in range(5):
            x, y = xs[slot], ys[slot]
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
def box_point_counts(centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, half_l: float,
                     half_w: float, lo_x: float, width: float, width_inverse: float,
                     k_lo: IntArray, k_hi: IntArray, bounds: FloatArray, weights: IntArray
                     ) -> IntArray:
    """Candidates of each polygon ``(A,)``, box ``b``'s points counted ``weights[b]`` times.

    A box whose points' bounds lie in a polygon's closed bounds and bucket window gives it five
    candidates, one whose points' bounds miss them none (the bucket is monotonic in x); the
    other boxes are counted point by point.

    Args:
        centers, cos_h, sin_h, half_l, half_w: The boxes (:func:`box_points_extent`).
        lo_x, width: The buckets: ``int((x - lo_x) / width)``, at most 4095;
            ``width_inverse`` from :func:`exact_inverse`.
        k_lo, k_hi: ``(A,)`` each polygon's bucket window.
        bounds: ``(A, 4)`` polygon bounds (minx, miny, maxx, maxy).
        weights: ``(B,)`` the boxes each box stands for (``>= 1``).
    """
    n_a = bounds.shape[0]
    counts = np.zeros(n_a, np.intp)
    xs, ys = np.empty(5), np.empty(5)
    for b in range(centers.shape[0]):
        _box_points(centers, cos_h, sin_h, half_l, half_w, b, xs, ys)
        lox, hix, loy, hiy = xs[4], xs[4], ys[4], ys[4]
        for c in range(4):
            lox, hix = min(lox, xs[c]), max(hix, xs[c])
            loy, hiy = min(loy, ys[c]), max(hiy, ys[c])
        k0 = _bucket(lox, lo_x, width, width_inverse)
        k1 = _bucket(hix, lo_x, width, width_inverse)
        for a in range(n_a):
            if (hix < bounds[a, 0] or lox > bounds[a, 2] or hiy < bounds[a, 1]
                    or loy > bounds[a, 3] or k1 < k_lo[a] or k0 > k_hi[a]):
                continue
            if (lox >= bounds[a, 0] and hix <= bounds[a, 2] and loy >= bounds[a, 1]
                    and hiy <= bounds[a, 3] and k0 >= k_lo[a] and k1 <= k_hi[a]):
                counts[a] += 5 * weights[b]
                continue
            for slot in range(5):
                k = _bucket(xs[slot], lo_x, width, width_inverse)
                if k_lo[a] <= k <= k_hi[a] and _in_bounds(xs[slot], ys[slot], bounds, a):
                    counts[a] += weights[b]
    return counts


@njit
def box_point_masks(
    centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, half_l: float, half_w: float,
    lo_x: float, width: float, width_inverse: float, k_lo: IntArray, k_hi: IntArray,
    bounds: FloatArray, counts: IntArray, raster_at: IntArray, raster_frame: FloatArray,
    raster_size: IntArray, raster_states: UInt8Array,
) -> tuple[Int32Array, Int32Array, UInt8Array, IntArray, IntArray, IntArray, UInt8Array,
           FloatArray, FloatArray]:
    """Per box, its candidate polygons with the points known inside, and the candidates left to
    the exact test, per polygon.

    Args:
        centers ... bounds: As :func:`box_point_counts`; ``counts`` its result (at least the
            candidates of each polygon).
        raster_at: ``(A,)`` offset of polygon ``a``'s cell states in ``raster_states``, -1
            without a raster.
        raster_frame: ``(A, 4)`` raster origin x, y, cell size and :func:`exact_inverse` of
            it; ``raster_size (A, 2)`` its cells along x and y (``_PolygonRaster``).
        raster_states: The rasters' cell states (0 outside, 1 inside, 2 boundary), cell
            ``ix * ny + iy``.

    Returns:
        ``(box_offsets (B + 1,), polygon, mask, exact_at (A,), exact_count (A,), exact_entry,
        exact_bit, exact_x, exact_y)``: box ``b``'s entries ``box_offsets[b]:box_offsets[b +
        1]`` name a candidate polygon and the points (bit ``slot``) known strictly inside it;
        polygon ``a``'s unknown candidates (in point order) are
        ``exact_at[a]:exact_at[a] + exact_count[a]`` of ``exact_entry`` (their entry),
        ``exact_bit`` (their bit) and ``exact_x, exact_y``.
    """
    n_a = bounds.shape[0]
    n_b = centers.shape[0]
    starts, polys = _bucket_table(k_lo, k_hi)
    exact_at = np.zeros(n_a, np.intp)
    for a in range(1, n_a):
        exact_at[a] = exact_at[a - 1] + counts[a - 1]
    total = exact_at[n_a - 1] + counts[n_a - 1] if n_a else 0
    box_off = np.empty(n_b + 1, np.int32)
    poly = np.empty(total, np.int32)  # at most one entry per candidate
    mask = np.zeros(total, np.uint8)
    exact_count = np.zeros(n_a, np.intp)
    exact_entry = np.empty(total, np.intp)  # slots of counts[a]; only the unknowns written
    exact_bit = np.empty(total, np.uint8)
    exact_x = np.empty(total)
    exact_y = np.empty(total)
    entry_of = np.full(n_a, -1, np.intp)  # this box's entry of each polygon
    xs, ys = np.empty(5), np.empty(5)
    n_entries = 0
    for b in range(n_b):
        box_off[b] = n_entries
        first = n_entries
        _box_points(centers, cos_h, sin_h, half_l, half_w, b, xs, ys)
        for slot in range(5):
            x, y = xs[slot], ys[slot]
            k = _bucket(x, lo_x, width, width_inverse)
            for q in range(starts[k], starts[k + 1]):
                a = polys[q]
                if not _in_bounds(x, y, bounds, a):
                    continue
                e = entry_of[a]
                if e < 0:
                    e = n_entries
                    entry_of[a] = e
                    poly[e] = a
                    n_entries += 1
                at = raster_at[a]
                st = 2
                if at >= 0:
                    cell, inv = raster_frame[a, 2], raster_frame[a, 3]
                    fx = np.floor(_quotient(x - raster_frame[a, 0], cell, inv))
                    fy = np.floor(_quotient(y - raster_frame[a, 1], cell, inv))
                    nx, ny = raster_size[a, 0], raster_size[a, 1]
                    st = 0
                    if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
                        st = raster_states[at + int(fx) * ny + int(fy)]
                if st == 1:
                    mask[e] |= np.uint8(1 << slot)
                elif st == 2:
                    w = exact_at[a] + exact_count[a]
                    exact_entry[w], exact_bit[w] = e, np.uint8(1 << slot)
                    exact_x[w], exact_y[w] = x, y
                    exact_count[a] += 1
        for e in range(first, n_entries):
            entry_of[poly[e]] = -1
    box_off[n_b] = n_entries
    return (box_off, poly[:n_entries], mask[:n_entries], exact_at, exact_count, exact_entry,
            exact_bit, exact_x, exact_y)


@njit
def apply_exact(mask: UInt8Array, exact_entry: IntArray, exact_bit: UInt8Array,
                inside: npt.NDArray[np.bool_]) -> None:
    """Set the bits of the exact candidates found inside (``mask`` in place)."""
    for q in range(inside.shape[0]):
        if inside[q]:
            mask[exact_entry[q]] |= exact_bit[q]


@njit
def decide_exact(mask: UInt8Array, exact_at: IntArray, exact_count: IntArray,
                 exact_entry: IntArray, exact_bit: UInt8Array, exact_x: FloatArray,
                 exact_y: FloatArray, starts_at: IntArray, n_strips: IntArray,
                 strip_frame: FloatArray, edges_at: IntArray, starts: IntArray,
                 edges: FloatArray) -> tuple[IntArray, IntArray]:
    """The exact candidates of :func:`box_point_masks` decided with GEOS's point-in-ring
    arithmetic (``core.ring_kernels``): bits of the points inside set in ``mask``.

    Args:
        mask ... exact_y: :func:`box_point_masks`' results.
        starts_at: ``(A,)`` where polygon ``a``'s strip starts begin in ``starts`` (its
            ``n_strips[a] + 1`` of them), -1 for a polygon without a table (holes: its
            candidates stay open); ``strip_frame (A, 2)`` the strips' ``y0`` and scale;
            ``edges_at (A,)`` where its strip edges begin in ``edges`` (``ring_strips``).

    Returns:
        ``(open_count (A,), open)``: the candidates left to GEOS, ascending (those of polygon
        ``a`` are ``open_count[a]`` consecutive ones).
    """
    n_a = exact_at.shape[0]
    open_count = np.zeros(n_a, np.intp)
    opened = np.empty(exact_x.shape[0], np.intp)
    n_open = 0
    for a in range(n_a):
        lo, hi = exact_at[a], exact_at[a] + exact_count[a]
        if lo == hi:
            continue
        s0 = starts_at[a]
        if s0 < 0:
            for q in range(lo, hi):
                opened[n_open] = q
                n_open += 1
            open_count[a] = hi - lo
            continue
        strip_starts = starts[s0:s0 + n_strips[a] + 1]
        strip_edges = edges[edges_at[a]:edges_at[a] + strip_starts[n_strips[a]]]
        y0, scale = strip_frame[a, 0], strip_frame[a, 1]
        for q in range(lo, hi):
            where = locate_in_ring(exact_x[q], exact_y[q], y0, scale, strip_starts, strip_edges)
            if where == INSIDE:
                mask[exact_entry[q]] |= exact_bit[q]
            elif where == UNDECIDED:
                opened[n_open] = q
                n_open += 1
                open_count[a] += 1
    return open_count, opened[:n_open]
