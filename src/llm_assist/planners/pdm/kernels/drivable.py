"""Point selection and raster lookup of the drivable-area containment
(``drivable.DrivableAreaMap.containment``, ``_PolygonRaster.contains``), compiled.

Both are exact integer / comparison work over up to millions of points (the 8505-proposal
sweep); the exact tests of points near a polygon's boundary stay with shapely.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["points_in_bounds", "raster_states"]


@njit
def points_in_bounds(x: FloatArray, y: FloatArray, cand: IntArray, minx: float, miny: float,
                     maxx: float, maxy: float) -> IntArray:
    """The entries of ``cand`` whose point lies in the closed bounds (order kept)."""
    out = np.empty(cand.shape[0], np.intp)
    n = 0
    for i in range(cand.shape[0]):
        c = cand[i]
        if x[c] >= minx and x[c] <= maxx and y[c] >= miny and y[c] <= maxy:
            out[n] = c
            n += 1
    return out[:n].copy()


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
