"""The reactive IDM agents' box bounds, compiled: the broad phase of an update
(``AgentShapes.near_entries``) and the bounding boxes of the new footprints
(``AgentShapes.footprint_bounds``), with the numpy path's formulas and the path store's vertex
search (``searchsorted`` on the global key), so that both give the same boxes bit for bit.

Path store arrays: ``key``, ``base`` (the global search key and each row's base), ``x``, ``y``,
``h`` (vertex coordinates and unwrapped headings), ``off``/``nv`` (each row's first vertex and
vertex count).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.sim.agents.idm_kernel import count_sorted

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["broad_phase", "footprint_boxes", "oriented_boxes"]


@njit
def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@njit
def _bounds(key: FloatArray, base: FloatArray, x: FloatArray, y: FloatArray, h: FloatArray,
            off: IntArray, nv: IntArray, k: int, lo: float, hi: float, out: FloatArray) -> None:
    """``PathStore.bounds`` of one piece with headings: xmin, ymin, xmax, ymax, hmin, hmax."""
    n = nv[k]
    # ``PathStore.count``: a row's keys are its arc lengths shifted by the row's base.
    first = max(count_sorted(key, off[k], n, lo + base[k], True) - 1, 0)
    last = min(count_sorted(key, off[k], n, hi + base[k], False), n - 1)
    a, b = off[k] + first, off[k] + max(last, first) + 1
    out[0], out[1], out[2], out[3] = x[a], y[a], x[a], y[a]
    out[4], out[5] = h[a], h[a]
    for i in range(a + 1, b):
        out[0], out[1] = min(out[0], x[i]), min(out[1], y[i])
        out[2], out[3] = max(out[2], x[i]), max(out[3], y[i])
        out[4], out[5] = min(out[4], h[i]), max(out[5], h[i])


@njit
def _peak(lo: float, hi: float) -> bool:
    """Whether ``[lo, hi]`` holds a multiple of pi (``max_abs_cos_sin``'s test)."""
    return np.floor(hi / math.pi) > np.floor(lo / math.pi) - (1.0 if lo % math.pi == 0 else 0.0)


@njit
def broad_phase(act: IntArray, progress: FloatArray, velocity: FloatArray, start: FloatArray,
                end: FloatArray, bounded: FloatArray, length: FloatArray, width: FloatArray,
                old_bbox: FloatArray, fixed: FloatArray, key: FloatArray, base: FloatArray,
                x: FloatArray, y: FloatArray, h: FloatArray, off: IntArray, nv: IntArray,
                suffix: FloatArray, tspan: float, accel_max: float, headway: float, slack: float
                ) -> tuple[BoolArray, FloatArray]:
    """``AgentShapes.near_entries``: ``near (n, n + f)`` (may the entry, agents of ``act`` then
    the fixed boxes ``(f, 4)``, touch the agent's corridor) and ``cover (n, 4)``. ``suffix``:
    ``PathStore.suffix``, the corridors' boxes (a piece to the path's end) without a scan."""
    n, f = act.shape[0], fixed.shape[0]
    corridor = np.empty((n, 4))
    cover = np.empty((n, 4))
    piece = np.empty(6)
    for r in range(n):
        k = act[r]
        lk, wk, vk, p = length[k], width[k], velocity[k], progress[k]
        half_w = wk / 2.0 * slack + 1e-6
        s_lo, s_hi = start[k], end[k]
        v_max = vk + accel_max * tspan
        # The corridor: from the bounded progress to the end (``_bounds`` of ``[bounded, inf]``:
        # its first vertex, then the suffix extremes).
        a = off[k] + max(count_sorted(key, off[k], nv[k], bounded[k] + base[k], True) - 1, 0)
        corridor[r, 0], corridor[r, 1] = suffix[0, a] - half_w, suffix[1, a] - half_w
        corridor[r, 2], corridor[r, 3] = suffix[2, a] + half_w, suffix[3, a] + half_w
        # The longest footprint after this update.
        _bounds(key, base, x, y, h, off, nv, k, _clip(p - lk / 2.0, s_lo, s_hi),
                _clip(p + vk * tspan + lk / 2.0 + headway * v_max, s_lo, s_hi), piece)
        nx0, ny0, nx1, ny1 = (piece[0] - half_w, piece[1] - half_w, piece[2] + half_w,
                              piece[3] + half_w)
        # The stretch the box centre can move along, and the box around it.
        _bounds(key, base, x, y, h, off, nv, k, bounded[k], _clip(p + vk * tspan, s_lo, s_hi),
                piece)
        h_lo, h_hi = piece[4], piece[5]
        wide = h_hi - h_lo >= math.pi
        cmax = (1.0 if wide or _peak(h_lo, h_hi)
                else max(abs(math.cos(h_lo)), abs(math.cos(h_hi))))
        smax = (1.0 if wide or _peak(h_lo - math.pi / 2, h_hi - math.pi / 2)
                else max(abs(math.sin(h_lo)), abs(math.sin(h_hi))))
        ex = lk / 2.0 * cmax + wk / 2.0 * smax + 1e-6
        ey = lk / 2.0 * smax + wk / 2.0 * cmax + 1e-6
        ob = old_bbox[k]
        cover[r, 0] = min(ob[0], nx0, piece[0] - ex)
        cover[r, 1] = min(ob[1], ny0, piece[1] - ey)
        cover[r, 2] = max(ob[2], nx1, piece[2] + ex)
        cover[r, 3] = max(ob[3], ny1, piece[3] + ey)
    near = np.zeros((n, n + f), dtype=np.bool_)
    for r in range(n):
        c0, c1, c2, c3 = corridor[r, 0], corridor[r, 1], corridor[r, 2], corridor[r, 3]
        for col in range(n):
            near[r, col] = (col != r and cover[col, 2] >= c0 and cover[col, 0] <= c2
                            and cover[col, 3] >= c1 and cover[col, 1] <= c3)
        for i in range(f):
            near[r, n + i] = (fixed[i, 2] >= c0 and fixed[i, 0] <= c2 and fixed[i, 3] >= c1
                              and fixed[i, 1] <= c3)
    return near, cover


@njit
def footprint_boxes(agents: IntArray, fp_start: FloatArray, fp_end: FloatArray,
                    pose: FloatArray, length: FloatArray, width: FloatArray, key: FloatArray,
                    base: FloatArray, x: FloatArray, y: FloatArray, h: FloatArray, off: IntArray,
                    nv: IntArray, slack: float, bbox: FloatArray) -> None:
    """``AgentShapes.footprint_bounds``: the boxes of the footprints of ``agents`` (the path
    piece with bracketing vertices, buffered, and the box) into ``bbox``."""
    piece = np.empty(6)
    for k in agents:
        half_w = width[k] / 2.0 * slack + 1e-6
        _bounds(key, base, x, y, h, off, nv, k, fp_start[k], fp_end[k], piece)
        c, s = abs(math.cos(pose[k, 2])), abs(math.sin(pose[k, 2]))
        ex = length[k] / 2.0 * c + width[k] / 2.0 * s
        ey = length[k] / 2.0 * s + width[k] / 2.0 * c
        bbox[k, 0] = min(piece[0] - half_w, pose[k, 0] - ex)
        bbox[k, 1] = min(piece[1] - half_w, pose[k, 1] - ey)
        bbox[k, 2] = max(piece[2] + half_w, pose[k, 0] + ex)
        bbox[k, 3] = max(piece[3] + half_w, pose[k, 1] + ey)


@njit
def oriented_boxes(pose: FloatArray, length: FloatArray, width: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
    """``geometry.box_corners`` ``(n, 4, 2)`` and ``idm_store.box_bounds`` ``(n, 4)`` of
    oriented boxes with centre poses ``(n, 3)``, with their formulas."""
    n = pose.shape[0]
    corners = np.empty((n, 4, 2))
    bbox = np.empty((n, 4))
    for i in range(n):
        x, y, h = pose[i, 0], pose[i, 1], pose[i, 2]
        c, s = math.cos(h), math.sin(h)
        lon_x, lon_y = c * (length[i] / 2.0), s * (length[i] / 2.0)
        lat_x, lat_y = -s * (width[i] / 2.0), c * (width[i] / 2.0)
        corners[i, 0, 0], corners[i, 0, 1] = x + lon_x + lat_x, y + lon_y + lat_y
        corners[i, 1, 0], corners[i, 1, 1] = x - lon_x + lat_x, y - lon_y + lat_y
        corners[i, 2, 0], corners[i, 2, 1] = x - lon_x - lat_x, y - lon_y - lat_y
        corners[i, 3, 0], corners[i, 3, 1] = x + lon_x - lat_x, y + lon_y - lat_y
        ex = length[i] / 2.0 * abs(c) + width[i] / 2.0 * abs(s)
        ey = length[i] / 2.0 * abs(s) + width[i] / 2.0 * abs(c)
        bbox[i, 0], bbox[i, 1], bbox[i, 2], bbox[i, 3] = x - ex, y - ey, x + ex, y + ey
    return corners, bbox
