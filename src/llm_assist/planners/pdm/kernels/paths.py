"""Nearest-point queries on a path's segment grid (``paths._SegmentGrid.project``), compiled.

Same candidates (the segments registered in the point's cell), the same closest-point formula
and the same tie rule (the lowest segment index), then the brute-force fallback for points
farther than the grid's reach; one loop per point instead of the numpy version's gathers.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["project_points"]


@njit
def project_points(
    pts: FloatArray, ax: FloatArray, ay: FloatArray, dx: FloatArray, dy: FloatArray,
    len2: FloatArray, seg_len: FloatArray, start: FloatArray, origin: FloatArray, cell: float,
    shape: IntArray, cell_start: IntArray, cell_segs: IntArray, reach: float,
) -> tuple[FloatArray, FloatArray]:
    """Arc length and distance ``(n,)`` of the closest path point to each point ``(n, 2)``.

    Args:
        pts: Query points.
        ax, ay, dx, dy: ``(S,)`` segment starts and direction vectors.
        len2: ``(S,)`` squared segment lengths (floored at 1e-300).
        seg_len, start: ``(S,)`` segment lengths and the progress at their starts.
        origin, cell, shape: Grid origin, cell size [m] and cell counts ``(2,)``.
        cell_start, cell_segs: CSR table of each cell's segments (sorted by index).
        reach: Distance up to which a cell holds every segment near its points.
    """
    n = pts.shape[0]
    n_seg = ax.shape[0]
    s_out = np.zeros(n)
    d_out = np.full(n, math.inf)
    for i in range(n):
        x, y = pts[i, 0], pts[i, 1]
        cx = int(np.floor((x - origin[0]) / cell))
        cy = int(np.floor((y - origin[1]) / cell))
        best_d, best_s = math.inf, 0.0
        if 0 <= cx < shape[0] and 0 <= cy < shape[1]:
            cid = cx * shape[1] + cy
            for pos in range(cell_start[cid], cell_start[cid + 1]):
                g = cell_segs[pos]
                px, py = x - ax[g], y - ay[g]
                frac = min(max((px * dx[g] + py * dy[g]) / len2[g], 0.0), 1.0)
                ex, ey = px - frac * dx[g], py - frac * dy[g]
                d = np.sqrt(ex * ex + ey * ey)
                if d < best_d:
                    best_d, best_s = d, start[g] + frac * seg_len[g]
        if not best_d <= reach:  # rare: points far from the path
            best_d, best_s = math.inf, 0.0
            for g in range(n_seg):
                px, py = x - ax[g], y - ay[g]
                frac = min(max((px * dx[g] + py * dy[g]) / len2[g], 0.0), 1.0)
                ex, ey = px - frac * dx[g], py - frac * dy[g]
                d = np.sqrt(ex * ex + ey * ey)
                if d < best_d:
                    best_d, best_s = d, start[g] + frac * seg_len[g]
        d_out[i], s_out[i] = best_d, best_s
    return s_out, d_out
