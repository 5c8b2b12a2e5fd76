"""Lead candidates of a path's corridor (``corridor_leads.CorridorLeads._compute``), compiled.

One pass over the (lead-search step, box) pairs does the numpy path's work: the swept-bounds
prefilter, the projection of the box centre on the path (``kernels.paths.project_points``) and
the sure-in / sure-out classification. Boxes in between are returned with their corners; the
caller tests them against the corridor polygon with shapely, as the numpy path does.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.planners.pdm.kernels.paths import project_points

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["corridor_hits"]


@njit
def corridor_hits(
    boxes: IntArray, corners: FloatArray, centers: FloatArray, dxy: FloatArray,
    radii: FloatArray, t_s: FloatArray, bounds: FloatArray, half_w: float, s_lo: float,
    s_hi: float, ax: FloatArray, ay: FloatArray, dx: FloatArray, dy: FloatArray,
    len2: FloatArray, seg_len: FloatArray, start: FloatArray, origin: FloatArray, cell: float,
    shape: IntArray, cell_start: IntArray, cell_segs: IntArray, reach: float,
) -> tuple[IntArray, IntArray, FloatArray, BoolArray, FloatArray]:
    """Candidate (step, box) pairs of one path, in step-major, box order.

    Args:
        boxes: ``(B,)`` boxes that may be leads (ascending).
        corners, centers, dxy, radii: The forecast's ``(K, 4, 2)``, ``(K, 2)``, ``(K, 2)``,
            ``(K,)`` box corners and centres at t = 0, velocities and bounding radii.
        t_s: ``(T,)`` forecast time of each lead-search step [s].
        bounds: ``(4,)`` the corridor polygon's minx, miny, maxx, maxy.
        half_w: The corridor's buffer (half the ego width).
        s_lo, s_hi: Progress range of the corridor line's vertices.
        ax ... reach: The path's segment grid (see ``project_points``).

    Returns:
        ``(row, box, progress, unsure, unsure_corners)``: the step row and box index of every
        pair surely in the corridor or to be tested, its centre's progress on the path, whether
        it is to be tested, and the corners ``(U, 4, 2)`` of those to test.
    """
    n_t = t_s.shape[0]
    t_max = t_s.max() if n_t else 0.0
    # Prefilter by the bounding box swept over the horizon.
    kept = np.empty(boxes.shape[0], np.intp)
    n_b = 0
    for j in range(boxes.shape[0]):
        k = boxes[j]
        lo_x, lo_y = corners[k, 0, 0], corners[k, 0, 1]
        hi_x, hi_y = lo_x, lo_y
        for c in range(1, 4):
            lo_x, hi_x = min(lo_x, corners[k, c, 0]), max(hi_x, corners[k, c, 0])
            lo_y, hi_y = min(lo_y, corners[k, c, 1]), max(hi_y, corners[k, c, 1])
        sx, sy = dxy[k, 0] * t_max, dxy[k, 1] * t_max
        lo_x += min(sx, 0.0)
        lo_y += min(sy, 0.0)
        hi_x += max(sx, 0.0)
        hi_y += max(sy, 0.0)
        if lo_x <= bounds[2] and hi_x >= bounds[0] and lo_y <= bounds[3] and hi_y >= bounds[1]:
            kept[n_b] = k
            n_b += 1
    pts = np.empty((n_t * n_b, 2))
    for r in range(n_t):
        for j in range(n_b):
            k = kept[j]
            pts[r * n_b + j, 0] = centers[k, 0] + t_s[r] * dxy[k, 0]
            pts[r * n_b + j, 1] = centers[k, 1] + t_s[r] * dxy[k, 1]
    prog, dist = project_points(pts, ax, ay, dx, dy, len2, seg_len, start, origin, cell, shape,
                                cell_start, cell_segs, reach)
    # The corridor polygon contains every point within cos(pi/64) * half width of its line
    # (GEOS approximates round joins by 16 chords a quadrant) and lies within sqrt(2) * half
    # width of it (square caps).
    in_w = 0.998 * half_w
    out_w = math.sqrt(2.0) * half_w
    rows = np.empty(n_t * n_b, np.intp)
    ids = np.empty(n_t * n_b, np.intp)
    progress = np.empty(n_t * n_b)
    unsure = np.zeros(n_t * n_b, np.bool_)
    n = 0
    n_u = 0
    for r in range(n_t):
        for j in range(n_b):
            i = r * n_b + j
            k = kept[j]
            sure_in = dist[i] < in_w and prog[i] > s_lo and prog[i] < s_hi
            if not sure_in and dist[i] > out_w + radii[k] + 1e-6:
                continue
            rows[n], ids[n], progress[n] = r, k, prog[i]
            if not sure_in:
                unsure[n] = True
                n_u += 1
            n += 1
    box_corners = np.empty((n_u, 4, 2))
    u = 0
    for i in range(n):
        if unsure[i]:
            k = ids[i]
            for c in range(4):
                box_corners[u, c, 0] = corners[k, c, 0] + t_s[rows[i]] * dxy[k, 0]
                box_corners[u, c, 1] = corners[k, c, 1] + t_s[rows[i]] * dxy[k, 1]
            u += 1
    return rows[:n].copy(), ids[:n].copy(), progress[:n].copy(), unsure[:n].copy(), box_corners
