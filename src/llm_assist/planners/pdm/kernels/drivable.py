"""Point selection and raster lookup of the drivable-area containment
(``drivable.DrivableAreaMap.containment``, ``_PolygonRaster.contains``), compiled.

Both are exact integer / comparison work over up to millions of points (the 8505-proposal
sweep); the exact tests of points inside a polygon's bounds (or near its boundary, with a
raster) stay with shapely.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["bounds_candidates", "raster_states"]


@njit
def bounds_candidates(pts: FloatArray, lo_x: float, width: float, k_lo: IntArray,
                      k_hi: IntArray, bounds: FloatArray) -> tuple[IntArray, IntArray]:
    """The points of each polygon's closed bounds, ascending, as a CSR table.

    A point belongs to polygon ``a`` when its x bucket (``int((x - lo_x) / width)``, at most
    4095) lies in ``[k_lo[a], k_hi[a]]`` and the point in ``bounds[a]`` (minx, miny, maxx,
    maxy): the numpy path's bucket window and bounds test.

    Returns:
        ``(offsets (A + 1,), points)``: polygon ``a``'s points are
        ``points[offsets[a]:offsets[a + 1]]``.
    """
    m = pts.shape[0]
    n_a = bounds.shape[0]
    # Polygons of each bucket, in polygon order.
    per_bucket = np.zeros(4097, np.intp)
    for a in range(n_a):
        for k in range(k_lo[a], k_hi[a] + 1):
            per_bucket[k + 1] += 1
    for k in range(4096):
        per_bucket[k + 1] += per_bucket[k]
    fill = per_bucket[:-1].copy()
    polys = np.empty(per_bucket[4096], np.intp)
    for a in range(n_a):
        for k in range(k_lo[a], k_hi[a] + 1):
            polys[fill[k]] = a
            fill[k] += 1
    bucket = np.empty(m, np.intp)
    counts = np.zeros(n_a + 1, np.intp)
    for i in range(m):
        x, y = pts[i, 0], pts[i, 1]
        k = min(int((x - lo_x) / width), 4095)
        bucket[i] = k
        for q in range(per_bucket[k], per_bucket[k + 1]):
            a = polys[q]
            if x >= bounds[a, 0] and x <= bounds[a, 2] and y >= bounds[a, 1] and (
                    y <= bounds[a, 3]):
                counts[a + 1] += 1
    for a in range(n_a):
        counts[a + 1] += counts[a]
    out = np.empty(counts[n_a], np.intp)
    pos = counts[:-1].copy()
    for i in range(m):
        x, y = pts[i, 0], pts[i, 1]
        k = bucket[i]
        for q in range(per_bucket[k], per_bucket[k + 1]):
            a = polys[q]
            if x >= bounds[a, 0] and x <= bounds[a, 2] and y >= bounds[a, 1] and (
                    y <= bounds[a, 3]):
                out[pos[a]] = i
                pos[a] += 1
    return counts, out


@njit
def raster_states(x: FloatArray, y: FloatArray, ox: float, oy: float, cell: float, nx: int,
                  ny: int, state: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """Raster state of each point's cell: 0 outside, 1 inside, 2 near the boundary."""
    n = x.shape[0]
    out = np.zeros(n, np.uint8)
    for i in range(n):
        fx = np.floor((x[i] - ox) / cell)
        fy = np.floor((y[i] - oy) / cell)
        if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
            out[i] = state[int(fx) * ny + int(fy)]
    return out
