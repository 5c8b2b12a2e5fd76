"""The reactive IDM agents' update, compiled: one sequential pass over the agents in creation
order (what nuPlan does), so no waves are needed.

Per agent: the lead search over its broad-phase candidates, smallest box-distance bound first
(as the numpy path's rounds; the search stops at the first bound above the best distance, and the
first of equally near entries in occupancy order wins), the IDM step, the new pose and the new
footprint. Every polygon is a closed ring and every predicate is
:mod:`llm_assist.core.polygon_kernels` (GEOS's arithmetic); straight footprint pieces and boxes
are built here with the numpy path's formulas. A footprint whose path piece bends needs a GEOS
buffer: the pass marks it and, when a later agent needs it, returns that agent's row so that the
caller buffers the marked pieces and resumes there.

Ring tables: ``xy (m, 2)`` holds rings back to back, ``off``/``cnt`` give each ring's first row
and its number of vertices (``cnt == 0``: an empty part).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.core.polygon_kernels import polygon_distance, polygon_intersects

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["NEW_CURVED", "NEW_CURVED_BUILT", "NEW_NONE", "NEW_RECT", "corridor_rings",
           "count_sorted", "update_pass"]

NEW_NONE, NEW_RECT, NEW_CURVED, NEW_CURVED_BUILT = 0, 1, 2, 3
"""States of an agent's new footprint piece: not made yet, a rectangle, a bend waiting for its
GEOS buffer, a bend buffered (its ring in the curved table)."""

PATH_COLUMNS = ("s", "x", "y", "heading_unwrapped")
"""Rows of the ``(4, total)`` path table (the path store's flat arrays)."""


@njit
def _principal(a: float) -> float:
    """``np.mod(a + pi, 2 pi) - pi`` (numpy's floored modulo)."""
    m = (a + np.pi) % (2.0 * np.pi)  # numba's float modulo is Python's: floored, as numpy's
    return m - np.pi


@njit
def count_sorted(s: FloatArray, lo: int, n: int, p: float, strict: bool) -> int:
    """Vertices of a path with ``s <= p`` (``strict``: ``s < p``) (bisect right / left)."""
    a, b = lo, lo + n
    while a < b:
        mid = (a + b) // 2
        if (s[mid] < p) if strict else (s[mid] <= p):
            a = mid + 1
        else:
            b = mid
    return a - lo


@njit
def _state(path: FloatArray, lo: int, n: int, p: float) -> tuple[float, float, float]:
    """``AgentPath.state``: the pose at an arc length inside the path."""
    s, x, y, h = path[0], path[1], path[2], path[3]
    if p >= s[lo + n - 1] or p <= s[lo]:
        i = lo + n - 1 if p >= s[lo + n - 1] else lo
        return x[i], y[i], _principal(h[i])
    i = lo + count_sorted(s, lo, n, p, False) - 1
    s0 = s[i]
    if p == s0:
        return x[i], y[i], _principal(h[i])
    dp, ds = p - s0, s[i + 1] - s0
    return ((x[i + 1] - x[i]) / ds * dp + x[i], (y[i + 1] - y[i]) / ds * dp + y[i],
            _principal((h[i + 1] - h[i]) / ds * dp + h[i]))


@njit
def _piece(path: FloatArray, run: IntArray, lo: int, n: int, start: float, end: float,
           radius: float, out: FloatArray) -> bool:
    """``AgentPath.trim_piece``: write the closed rectangle ``(5, 2)`` of a straight piece into
    ``out`` and return True, or return False where the piece bends."""
    x, y = path[1], path[2]
    front = count_sorted(path[0], lo, n, start, False)
    tail = count_sorted(path[0], lo, n, end, True) - 1
    if front >= n:
        ax, ay, bx, by = x[lo + n - 2], y[lo + n - 2], x[lo + n - 1], y[lo + n - 1]
        first = last = n - 2
    elif tail < 0:
        ax, ay, bx, by = x[lo], y[lo], x[lo + 1], y[lo + 1]
        first = last = 0
    else:
        ax, ay, _ = _state(path, lo, n, start)
        bx, by, _ = _state(path, lo, n, end)
        first = max(front - 1, 0)
        last = min(max(tail, front - 1), n - 2)
    if run[lo + first] != run[lo + last]:
        return False
    return _rectangle(ax, ay, bx, by, radius, out)


@njit
def _rectangle(ax: float, ay: float, bx: float, by: float, radius: float, out: FloatArray
               ) -> bool:
    """Closed ring ``(5, 2)`` of the flat-capped buffer of the segment ``a -> b`` into ``out``
    (``idm_store.rectangles``' formulas); False for a zero-length segment."""
    dx, dy = bx - ax, by - ay
    length = math.hypot(dx, dy)
    if length <= 0.0:
        return False
    nx, ny = -dy / length * radius, dx / length * radius
    out[0, 0], out[0, 1] = ax + nx, ay + ny
    out[1, 0], out[1, 1] = ax - nx, ay - ny
    out[2, 0], out[2, 1] = bx - nx, by - ny
    out[3, 0], out[3, 1] = bx + nx, by + ny
    out[4, 0], out[4, 1] = out[0, 0], out[0, 1]
    return True


@njit
def corridor_rings(path: FloatArray, run: IntArray, path_off: IntArray, path_n: IntArray,
                   agents: IntArray, bounded: FloatArray, radius: FloatArray, out: FloatArray
                   ) -> BoolArray:
    """``AgentShapes.corridors`` where the path ahead is straight: the closed rectangle rings
    ``(m, 5, 2)`` into ``out``; returns the straight mask (the others need GEOS buffers)."""
    m = agents.shape[0]
    straight = np.zeros(m, dtype=np.bool_)
    x, y = path[1], path[2]
    for i in range(m):
        k = agents[i]
        lo, n = path_off[k], path_n[k]
        front = count_sorted(path[0], lo, n, bounded[i], False)
        if front >= n:
            ax, ay, first = x[lo + n - 2], y[lo + n - 2], n - 2
        else:
            ax, ay, _ = _state(path, lo, n, bounded[i])
            first = front - 1
        if run[lo + first] == run[lo + n - 2]:
            straight[i] = _rectangle(ax, ay, x[lo + n - 1], y[lo + n - 1], radius[i], out[i])
    return straight


@njit
def _box(x: float, y: float, h: float, half_l: float, w: float, out: FloatArray) -> None:
    """Closed ring ``(5, 2)`` of an oriented box (corners FL, RL, RR, FR as ``box_corners``)."""
    c, sn = math.cos(h), math.sin(h)
    lx, ly, wx, wy = half_l * c, half_l * sn, -sn * w, c * w
    out[0, 0], out[0, 1] = x + lx + wx, y + ly + wy
    out[1, 0], out[1, 1] = x - lx + wx, y - ly + wy
    out[2, 0], out[2, 1] = x - lx - wx, y - ly - wy
    out[3, 0], out[3, 1] = x + lx - wx, y + ly - wy
    out[4, 0], out[4, 1] = out[0, 0], out[0, 1]


@njit
def _gap(a: FloatArray, b: FloatArray) -> float:
    """Distance of two axis-aligned boxes (xmin, ymin, xmax, ymax), 0 where they overlap."""
    gx = max(0.0, max(b[0] - a[2], a[0] - b[2]))
    gy = max(0.0, max(b[1] - a[3], a[1] - b[3]))
    return math.hypot(gx, gy)


_PAIR_MARGIN_M = 1e-9
"""Part pairs are skipped only when their boxes lie this much farther apart than the distance
to beat: far above rounding, so skipping never changes a result."""


@njit
def _ring_box(ring: FloatArray, out: FloatArray) -> None:
    """Bounding box (xmin, ymin, xmax, ymax) of a ring's vertices into ``out``."""
    out[0], out[1], out[2], out[3] = ring[0, 0], ring[0, 1], ring[0, 0], ring[0, 1]
    for i in range(1, ring.shape[0]):
        out[0], out[1] = min(out[0], ring[i, 0]), min(out[1], ring[i, 1])
        out[2], out[3] = max(out[2], ring[i, 0]), max(out[3], ring[i, 1])


@njit
def _pair(a: FloatArray, b: FloatArray, box_a: FloatArray, box_b: FloatArray, d: float,
          bound: float) -> float:
    """``min(d, polygon_distance(a, b))``, without the distance where the rings' boxes lie
    farther than ``min(d, bound)`` (then it could lower neither ``d`` nor reach ``bound``)."""
    if _gap(box_a, box_b) > min(d, bound) + _PAIR_MARGIN_M:
        return d
    return min(d, polygon_distance(a, b))


@njit
def _parts_distance(o0: FloatArray, o1: FloatArray, p0: FloatArray, p1: FloatArray,
                    boxes: FloatArray, bound: float) -> float:
    """Smallest distance between the non-empty parts of two entries (``np.nanmin`` of GEOS's)
    where it is at most ``bound``; else a value above ``bound`` (inf where every pair of parts
    lies too far). ``boxes (4, 4)``: the boxes of ``o0``, ``o1``, ``p0``, ``p1``."""
    d = _pair(o0, p0, boxes[0], boxes[2], math.inf, bound)
    if p1.shape[0]:
        d = _pair(o0, p1, boxes[0], boxes[3], d, bound)
    if o1.shape[0]:
        d = _pair(o1, p0, boxes[1], boxes[2], d, bound)
        if p1.shape[0]:
            d = _pair(o1, p1, boxes[1], boxes[3], d, bound)
    return d


@njit
def update_pass(first_row: int, act: IntArray, near: BoolArray, cover: FloatArray,
                own_bbox: FloatArray, old_ring: IntArray, rings: FloatArray, ring_off: IntArray,
                ring_cnt: IntArray, corridor: IntArray, fixed_ring: IntArray,
                fixed_bbox: FloatArray, fixed_moving: BoolArray, fixed_speed: FloatArray,
                fixed_heading: FloatArray, stop_row: IntArray, stop_ring: IntArray,
                stop_bbox: FloatArray, path: FloatArray, run: IntArray, path_off: IntArray,
                path_n: IntArray, length: FloatArray, width: FloatArray, target: FloatArray,
                old_velocity: FloatArray, old_heading: FloatArray, params: FloatArray,
                progress: FloatArray, velocity: FloatArray, pose: FloatArray,
                fp_start: FloatArray, fp_end: FloatArray, new_kind: IntArray, new_quads: FloatArray,
                curved: FloatArray, curved_off: IntArray, curved_cnt: IntArray,
                lead_key: IntArray, lead_out: FloatArray) -> int:
    """Update the agents ``act[first_row:]`` in order; returns the row that needs a bend buffered
    first (its lead search restarts there), or ``len(act)`` when all are done.

    Args:
        act: ``(n,)`` active agents (creation order); ``near (n, n + f)`` the broad phase
            (agents, then the ``f`` fixed entries: the ego, the open-loop objects); ``cover
            (n, 4)`` boxes covering each agent's entry before and after the update.
        own_bbox: ``(agents, 4)`` entry boxes before the update; ``old_ring (n, 2)`` ring ids of
            each active agent's entry before the update (part 0, part 1; -1 empty).
        rings, ring_off, ring_cnt: The ring table of old entries, corridors (``corridor (n,)``,
            -1 for agents without candidates), fixed entries and red stop lines (``stop_row``
            sorted, their ring ids and boxes).
        path, run, path_off, path_n: The path store (``PATH_COLUMNS`` rows, straight-run id per
            vertex, each agent's first vertex and vertex count).
        params: ``(6,)`` s0, a_max, b_max, headway T, exponent, tspan.
        progress, velocity, pose: Agent state, updated in place; ``fp_start``/``fp_end`` the
            new footprints' path intervals.
        new_kind, new_quads: ``(n,)`` footprint states (``NEW_*``), ``(n, 2, 5, 2)`` the new
            footprint rings (piece, box); ``curved*`` the buffered bends (ring table by row).
        lead_key, lead_out: ``(n,)`` the lead's occupancy key (-1: free road) and ``(n, 3)``
            lead distance, lead speed and rear length handed to the IDM.
    """
    s0, a_max, b_max, headway, exponent, tspan = (params[0], params[1], params[2], params[3],
                                                  params[4], params[5])
    n = act.shape[0]
    n_cols = near.shape[1]
    empty = rings[:0]
    root_ab = math.sqrt(a_max * b_max)
    stop_i = 0
    while stop_i < stop_row.shape[0] and stop_row[stop_i] < first_row:
        stop_i += 1
    n_stops = stop_row.shape[0]
    cand = np.empty(n_cols + n_stops, dtype=np.int64)  # this agent's candidates, by bound
    cand_gap = np.empty(n_cols + n_stops)
    boxes = np.empty((4, 4))  # of the own entry's parts, then the candidate's
    for r in range(first_row, n):
        k = act[r]
        best_d = math.inf
        best_key = -1
        moving = False
        lead_v = 0.0
        lead_h = 0.0
        stops_end = stop_i
        while stops_end < n_stops and stop_row[stops_end] == r:
            stops_end += 1
        if corridor[r] >= 0:
            corr = rings[ring_off[corridor[r]]:ring_off[corridor[r]] + ring_cnt[corridor[r]]]
            i0, i1 = old_ring[r, 0], old_ring[r, 1]
            o0 = rings[ring_off[i0]:ring_off[i0] + ring_cnt[i0]]
            o1 = rings[ring_off[i1]:ring_off[i1] + ring_cnt[i1]] if i1 >= 0 else empty
            ob = own_bbox[k]
            _ring_box(o0, boxes[0])
            if o1.shape[0]:
                _ring_box(o1, boxes[1])
            # The candidates in order of their box-distance bound (occupancy order among equal
            # bounds, insertion sort: a handful each), as the numpy path's rounds.
            m = 0
            for col in range(n_cols + stops_end - stop_i):
                if col < n_cols and not near[r, col]:
                    continue
                if col < n:
                    g = _gap(ob, cover[col] if col < r else own_bbox[act[col]])
                elif col < n_cols:
                    g = _gap(ob, fixed_bbox[col - n])
                else:
                    g = _gap(ob, stop_bbox[stop_i + col - n_cols])
                i = m
                while i > 0 and cand_gap[i - 1] > g:
                    cand[i], cand_gap[i] = cand[i - 1], cand_gap[i - 1]
                    i -= 1
                cand[i], cand_gap[i] = col, g
                m += 1
            for c in range(m):
                if cand_gap[c] > best_d:  # neither this one nor the rest can win or tie
                    break
                col = cand[c]
                if col < n:
                    j = act[col]
                    if col < r:  # updated earlier in this pass: its new footprint
                        if new_kind[col] == NEW_CURVED:
                            return r
                        if new_kind[col] == NEW_RECT:
                            p0 = new_quads[col, 0]
                        else:
                            p0 = curved[curved_off[col]:curved_off[col] + curved_cnt[col]]
                        p1 = new_quads[col, 1]
                        c_v, c_h = velocity[j], pose[j, 2]
                    else:
                        q0, q1 = old_ring[col, 0], old_ring[col, 1]
                        p0 = rings[ring_off[q0]:ring_off[q0] + ring_cnt[q0]]
                        p1 = rings[ring_off[q1]:ring_off[q1] + ring_cnt[q1]] if q1 >= 0 else empty
                        c_v, c_h = old_velocity[j], old_heading[j]
                    c_m = True
                elif col < n_cols:
                    f = col - n
                    q0 = fixed_ring[f]
                    p0, p1 = rings[ring_off[q0]:ring_off[q0] + ring_cnt[q0]], empty
                    c_v, c_h, c_m = fixed_speed[f], fixed_heading[f], fixed_moving[f]
                else:
                    q0 = stop_ring[stop_i + col - n_cols]
                    p0, p1 = rings[ring_off[q0]:ring_off[q0] + ring_cnt[q0]], empty
                    c_v, c_h, c_m = 0.0, 0.0, False
                if not (polygon_intersects(p0, corr)
                        or (p1.shape[0] > 0 and polygon_intersects(p1, corr))):
                    continue
                _ring_box(p0, boxes[2])
                if p1.shape[0]:
                    _ring_box(p1, boxes[3])
                d = _parts_distance(o0, o1, p0, p1, boxes, best_d)
                if d < best_d or (d == best_d and col < best_key):
                    best_d, best_key, lead_v, lead_h, moving = d, col, c_v, c_h, c_m
        stop_i = stops_end
        # IDM step from position 0 (nuPlan's solve_forward_euler_idm_policy).
        v = velocity[k]
        if best_key >= 0:
            distance, rear = best_d, 0.0
            v_lead = lead_v * math.cos(_principal(lead_h - old_heading[k])) if moving else 0.0
        else:
            distance = path[0, path_off[k] + path_n[k] - 1] - progress[k]
            rear, v_lead = length[k] / 2.0, 0.0
        s_star = s0 + v * headway + (v * (v - v_lead)) / (2.0 * root_ab)
        s_alpha = max(distance - rear, s0)
        ratio = v / target[k]
        free = ratio * ratio if exponent == 2.0 else (ratio if exponent == 1.0 else ratio ** exponent)
        gap_ratio = s_star / s_alpha
        v_dot = a_max * (1.0 - free - gap_ratio * gap_ratio)
        progress[k] += tspan * v
        velocity[k] = max(v + tspan * min(max(v_dot, -b_max), a_max), 0.0)
        lead_key[r] = best_key
        lead_out[r, 0], lead_out[r, 1], lead_out[r, 2] = distance, v_lead, rear
        # New pose and footprint (box and path piece from the rear to a headway of travel).
        lo, nv = path_off[k], path_n[k]
        p_start, p_end = path[0, lo], path[0, lo + nv - 1]
        p, vn = progress[k], velocity[k]
        clamped = p_start if p < p_start else min(p, p_end)
        x, y, h = _state(path, lo, nv, clamped)
        pose[k, 0], pose[k, 1], pose[k, 2] = x, y, h
        half_l = length[k] / 2.0
        fp_start[k] = min(max(p - half_l, p_start), p_end)
        fp_end[k] = min(max(p + half_l + vn * headway, p_start), p_end)
        w = width[k] / 2.0
        _box(x, y, h, half_l, w, new_quads[r, 1])
        if _piece(path, run, lo, nv, fp_start[k], fp_end[k], w, new_quads[r, 0]):
            new_kind[r] = NEW_RECT
        else:
            new_kind[r] = NEW_CURVED
    return n
