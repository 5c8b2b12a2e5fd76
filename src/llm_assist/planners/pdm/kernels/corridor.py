"""Lead candidates of a path's corridor (``corridor_leads.CorridorLeads._compute``), compiled.

One pass over the (lead-search step, box) pairs does the numpy path's work: the swept-bounds
prefilter, the projection of the box centre on the path (``kernels.paths.project_points``) and
the sure-in / sure-out classification. The pairs that classification leaves open are then
decided, where they can be, by the box's distance to the corridor's line and to its square
caps (:func:`_decide`); only the rest is returned with its corners, for the caller to test
against the corridor polygon with shapely, as the numpy path tests every open pair.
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

__all__ = ["CORRIDOR_GROWTH", "HIT", "MISS", "OPEN", "corridor_hits", "line_tables",
           "pack_candidates", "quad_line_decision"]

CORRIDOR_GROWTH = 0.02
"""How far, as a fraction of the buffer distance, the corridor polygon is allowed to reach
beyond the buffer of its line in the exact miss test: GEOS may simplify shallow concavities of
the input line by up to 1 % of the distance before offsetting it (``BufferParameters``' simplify
factor), which moves the offset curve outward by at most that much; measured excess on smooth
and zigzag test lines: < 1e-5."""

HIT, MISS, OPEN = 0, 1, 2  # decisions of quad_line_decision


@njit
def _point_segment_d2(px: float, py: float, ax: float, ay: float, bx: float, by: float
                      ) -> float:
    """Squared distance of a point to a segment."""
    dx, dy = bx - ax, by - ay
    qx, qy = px - ax, py - ay
    len2 = dx * dx + dy * dy
    if len2 > 0.0:
        f = min(max((qx * dx + qy * dy) / len2, 0.0), 1.0)
        qx -= f * dx
        qy -= f * dy
    return qx * qx + qy * qy


@njit
def _in_quad(px: float, py: float, q: FloatArray) -> bool:
    """Whether a point lies in (or on) the convex quadrilateral ``q`` ``(4, 2)``, any winding."""
    pos = False
    neg = False
    for c in range(4):
        n = (c + 1) % 4
        cr = (q[n, 0] - q[c, 0]) * (py - q[c, 1]) - (q[n, 1] - q[c, 1]) * (px - q[c, 0])
        pos |= cr > 0.0
        neg |= cr < 0.0
    return not (pos and neg)


@njit
def _cross(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit
def _segment_quad_d2(ax: float, ay: float, bx: float, by: float, q: FloatArray) -> float:
    """Squared distance of a segment to a convex quadrilateral (0 when they meet).

    A proper crossing of an edge or an end point inside gives 0; otherwise the distance is
    attained between an end point of one and a segment of the other. Rounding only matters
    when the two nearly touch, where every answer is close to 0.
    """
    if _in_quad(ax, ay, q):
        return 0.0
    best = math.inf
    for c in range(4):
        n = (c + 1) % 4
        cx, cy, nx, ny = q[c, 0], q[c, 1], q[n, 0], q[n, 1]
        o1 = _cross(ax, ay, bx, by, cx, cy)
        o2 = _cross(ax, ay, bx, by, nx, ny)
        o3 = _cross(cx, cy, nx, ny, ax, ay)
        o4 = _cross(cx, cy, nx, ny, bx, by)
        if ((o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0)) and (
                (o3 > 0.0 and o4 < 0.0) or (o3 < 0.0 and o4 > 0.0)):
            return 0.0
        best = min(best, _point_segment_d2(ax, ay, cx, cy, nx, ny),
                   _point_segment_d2(bx, by, cx, cy, nx, ny),
                   _point_segment_d2(cx, cy, ax, ay, bx, by))
    return best


@njit
def _cap_missed(q: FloatArray, ex: float, ey: float, ux: float, uy: float, ok: bool,
                half_w: float) -> bool:
    """Whether box ``q`` certainly misses the square cap at end point ``(ex, ey)``.

    GEOS's square cap extends the end segment (outward unit direction ``u``) by the buffer
    distance: the square ``e + s u + r n``, ``0 <= s <= w``, ``|r| <= w``. The box misses it
    when it is farther than ``sqrt(2) w`` (grown) from the end point, or, where the direction
    is known (``ok``), farther than the growth from the square.
    """
    grow = CORRIDOR_GROWTH * half_w
    disc = math.sqrt(2.0) * half_w + grow
    if _in_quad(ex, ey, q):
        return False
    d2 = math.inf
    for c in range(4):
        n = (c + 1) % 4
        d2 = min(d2, _point_segment_d2(ex, ey, q[c, 0], q[c, 1], q[n, 0], q[n, 1]))
    if d2 > disc * disc:
        return True
    if not ok:
        return False
    nx, ny = -uy * half_w, ux * half_w
    fx, fy = ux * half_w, uy * half_w
    sq = np.empty((4, 2))
    sq[0, 0], sq[0, 1] = ex + nx, ey + ny
    sq[1, 0], sq[1, 1] = ex + nx + fx, ey + ny + fy
    sq[2, 0], sq[2, 1] = ex - nx + fx, ey - ny + fy
    sq[3, 0], sq[3, 1] = ex - nx, ey - ny
    for c in range(4):
        if _in_quad(q[c, 0], q[c, 1], sq):
            return False
    d2 = math.inf
    for c in range(4):
        n = (c + 1) % 4
        d2 = min(d2, _segment_quad_d2(sq[c, 0], sq[c, 1], sq[n, 0], sq[n, 1], q))
    return d2 > grow * grow


@njit
def _end_direction(line: FloatArray, last: bool) -> tuple[float, float, bool]:
    """Outward unit direction of the line's end segment (repeated points skipped, as GEOS
    removes them), and whether it is well defined (a segment of at least 1 mm)."""
    n = line.shape[0]
    i = n - 1 if last else 0
    step = -1 if last else 1
    j = i + step
    while 0 <= j < n and line[j, 0] == line[i, 0] and line[j, 1] == line[i, 1]:
        j += step
    if not 0 <= j < n:
        return 0.0, 0.0, False
    dx, dy = line[i, 0] - line[j, 0], line[i, 1] - line[j, 1]
    d = math.sqrt(dx * dx + dy * dy)
    if not d >= 1e-3:
        return 0.0, 0.0, False
    return dx / d, dy / d, True


@njit
def quad_line_decision(q: FloatArray, line: FloatArray, seg_lo: FloatArray, seg_hi: FloatArray,
                       half_w: float, ends: FloatArray, ends_ok: BoolArray) -> int:
    """Whether box ``q`` ``(4, 2)`` certainly meets (``HIT``), certainly misses (``MISS``) the
    square-cap buffer of ``line`` by ``half_w``, or is left open (``OPEN``).

    The polygon contains every point within ``cos(pi / 64) * half_w`` of the line (round joins
    by 16 chords a quadrant; GEOS's input simplification only grows it), so a box nearer than
    ``0.998 * half_w`` meets it; the polygon lies within ``half_w`` of the line (grown by
    ``CORRIDOR_GROWTH``) except the square caps, so a box farther than that from the line and
    missing both caps misses it.

    Args:
        q: Box corners.
        line: ``(L, 2)`` the corridor line's vertices, L >= 2.
        seg_lo, seg_hi: ``(L - 1, 2)`` each segment's bounding box.
        half_w: Buffer distance.
        ends: ``(2, 4)`` per end point (start, end): x, y and the outward unit direction.
        ends_ok: ``(2,)`` whether each direction is well defined.
    """
    in_w = 0.998 * half_w
    out_w = (1.0 + CORRIDOR_GROWTH) * half_w
    lo_x, lo_y = q[0, 0], q[0, 1]
    hi_x, hi_y = lo_x, lo_y
    for c in range(1, 4):
        lo_x, hi_x = min(lo_x, q[c, 0]), max(hi_x, q[c, 0])
        lo_y, hi_y = min(lo_y, q[c, 1]), max(hi_y, q[c, 1])
    lo_x -= out_w
    lo_y -= out_w
    hi_x += out_w
    hi_y += out_w
    # The box's extent along its two edge directions: a segment whose extent along one of
    # them lies farther than out_w from the box's is farther than out_w (separating axis).
    axes = np.zeros((2, 2))
    ext = np.zeros((2, 2))
    for a in range(2):
        c = 1 if a == 0 else 3
        ex, ey = q[c, 0] - q[0, 0], q[c, 1] - q[0, 1]
        norm = math.sqrt(ex * ex + ey * ey)
        if norm > 0.0:
            axes[a, 0], axes[a, 1] = ex / norm, ey / norm
        lo = hi = q[0, 0] * axes[a, 0] + q[0, 1] * axes[a, 1]
        for c in range(1, 4):
            v = q[c, 0] * axes[a, 0] + q[c, 1] * axes[a, 1]
            lo, hi = min(lo, v), max(hi, v)
        ext[a, 0], ext[a, 1] = lo - out_w, hi + out_w
    best = math.inf
    for s in range(line.shape[0] - 1):
        # A segment whose bounds lie farther than out_w from the box's is farther than out_w.
        if seg_lo[s, 0] > hi_x or seg_hi[s, 0] < lo_x or seg_lo[s, 1] > hi_y or seg_hi[s, 1] < lo_y:
            continue
        far = False
        for a in range(2):
            va = line[s, 0] * axes[a, 0] + line[s, 1] * axes[a, 1]
            vb = line[s + 1, 0] * axes[a, 0] + line[s + 1, 1] * axes[a, 1]
            far |= min(va, vb) > ext[a, 1] or max(va, vb) < ext[a, 0]
        if far:
            continue
        d2 = _segment_quad_d2(line[s, 0], line[s, 1], line[s + 1, 0], line[s + 1, 1], q)
        if d2 < in_w * in_w:
            return HIT
        best = min(best, d2)
    if not best > out_w * out_w:
        return OPEN
    for e in range(2):
        if not _cap_missed(q, ends[e, 0], ends[e, 1], ends[e, 2], ends[e, 3], ends_ok[e],
                           half_w):
            return OPEN
    return MISS


@njit
def line_tables(line: FloatArray, half_w: float
                ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, FloatArray]:
    """Segment bounds ``(L - 1, 2)`` x2, the two ends' points and outward directions
    ``(2, 4)`` with their validity ``(2,)``, and bounds ``(4,)`` containing the corridor
    polygon (``quad_line_decision``'s region: the line's within the grown half width, the
    grown square caps or, where an end's direction is not known, the disc around it)."""
    n_s = max(line.shape[0] - 1, 0)
    seg_lo = np.empty((n_s, 2))
    seg_hi = np.empty((n_s, 2))
    bounds = np.array([math.inf, math.inf, -math.inf, -math.inf])
    for s in range(n_s):
        for a in range(2):
            seg_lo[s, a] = min(line[s, a], line[s + 1, a])
            seg_hi[s, a] = max(line[s, a], line[s + 1, a])
            bounds[a] = min(bounds[a], seg_lo[s, a])
            bounds[2 + a] = max(bounds[2 + a], seg_hi[s, a])
    pad = (1.0 + CORRIDOR_GROWTH) * half_w + 1e-6
    for a in range(2):
        bounds[a] -= pad
        bounds[2 + a] += pad
    ends = np.zeros((2, 4))
    ends_ok = np.zeros(2, np.bool_)
    if n_s:
        grow = CORRIDOR_GROWTH * half_w + 1e-6
        disc = (math.sqrt(2.0) + CORRIDOR_GROWTH) * half_w + 1e-6
        for e in range(2):
            i = 0 if e == 0 else line.shape[0] - 1
            ex, ey = line[i, 0], line[i, 1]
            ux, uy, ok = _end_direction(line, e == 1)
            ends[e, 0], ends[e, 1], ends[e, 2], ends[e, 3] = ex, ey, ux, uy
            ends_ok[e] = ok
            if ok:  # the cap square's corners e +- w n and e + w u +- w n, grown
                for side in (-1.0, 1.0):
                    for fwd in (0.0, 1.0):
                        cx = ex + (fwd * ux - side * uy) * half_w
                        cy = ey + (fwd * uy + side * ux) * half_w
                        bounds[0] = min(bounds[0], cx - grow)
                        bounds[1] = min(bounds[1], cy - grow)
                        bounds[2] = max(bounds[2], cx + grow)
                        bounds[3] = max(bounds[3], cy + grow)
            else:
                bounds[0] = min(bounds[0], ex - disc)
                bounds[1] = min(bounds[1], ey - disc)
                bounds[2] = max(bounds[2], ex + disc)
                bounds[3] = max(bounds[3], ey + disc)
    return seg_lo, seg_hi, ends, ends_ok, bounds


@njit
def corridor_hits(
    boxes: IntArray, corners: FloatArray, centers: FloatArray, dxy: FloatArray,
    radii: FloatArray, t_s: FloatArray, polygon_bounds: FloatArray, half_w: float,
    s_lo: float, s_hi: float, line: FloatArray, ax: FloatArray, ay: FloatArray,
    dx: FloatArray, dy: FloatArray, len2: FloatArray, seg_len: FloatArray, start: FloatArray,
    origin: FloatArray, cell: float, shape: IntArray, cell_start: IntArray,
    cell_segs: IntArray, reach: float,
) -> tuple[IntArray, IntArray, FloatArray, BoolArray, FloatArray]:
    """Candidate (step, box) pairs of one path, in step-major, box order.

    Args:
        boxes: ``(B,)`` boxes that may be leads (ascending).
        corners, centers, dxy, radii: The forecast's ``(K, 4, 2)``, ``(K, 2)``, ``(K, 2)``,
            ``(K,)`` box corners and centres at t = 0, velocities and bounding radii.
        t_s: ``(T,)`` forecast time of each lead-search step [s].
        polygon_bounds: ``(4,)`` the corridor polygon's minx, miny, maxx, maxy (used without
            a line only).
        half_w: The corridor's buffer (half the ego width).
        s_lo, s_hi: Progress range of the corridor line's vertices.
        line: ``(L, 2)`` the corridor line's vertices (L < 2: no exact decisions).
        ax ... reach: The path's segment grid (see ``project_points``).

    Returns:
        ``(row, box, progress, unsure, unsure_corners)``: the step row and box index of every
        pair in the corridor or to be tested, its centre's progress on the path, whether it
        is to be tested, and the corners ``(U, 4, 2)`` of those to test.
    """
    n_t = t_s.shape[0]
    t_max = t_s.max() if n_t else 0.0
    exact = line.shape[0] >= 2
    seg_lo, seg_hi, ends, ends_ok, line_bounds = line_tables(line, half_w)
    bounds = line_bounds if exact else polygon_bounds
    # Prefilter by the bounding box swept over the horizon.
    kept = np.empty(boxes.shape[0], np.intp)
    box_lo = np.empty((boxes.shape[0], 2))
    box_hi = np.empty((boxes.shape[0], 2))
    n_b = 0
    for j in range(boxes.shape[0]):
        k = boxes[j]
        lo_x, lo_y = corners[k, 0, 0], corners[k, 0, 1]
        hi_x, hi_y = lo_x, lo_y
        for c in range(1, 4):
            lo_x, hi_x = min(lo_x, corners[k, c, 0]), max(hi_x, corners[k, c, 0])
            lo_y, hi_y = min(lo_y, corners[k, c, 1]), max(hi_y, corners[k, c, 1])
        # The box's bounds with its centre, for the per-step test below.
        box_lo[n_b, 0], box_lo[n_b, 1] = min(lo_x, centers[k, 0]), min(lo_y, centers[k, 1])
        box_hi[n_b, 0], box_hi[n_b, 1] = max(hi_x, centers[k, 0]), max(hi_y, centers[k, 1])
        sx, sy = dxy[k, 0] * t_max, dxy[k, 1] * t_max
        lo_x += min(sx, 0.0)
        lo_y += min(sy, 0.0)
        hi_x += max(sx, 0.0)
        hi_y += max(sy, 0.0)
        if lo_x <= bounds[2] and hi_x >= bounds[0] and lo_y <= bounds[3] and hi_y >= bounds[1]:
            kept[n_b] = k
            n_b += 1
    # Pairs whose bounds (centre included) miss the corridor's at their step can neither meet
    # it nor have their centre inside: skipped before the projection (rounding is monotone,
    # so the shifted bounds hold the shifted corners).
    pair_r = np.empty(n_t * n_b, np.intp)
    pair_j = np.empty(n_t * n_b, np.intp)
    pts = np.empty((n_t * n_b, 2))
    n_p = 0
    for r in range(n_t):
        for j in range(n_b):
            k = kept[j]
            ox, oy = t_s[r] * dxy[k, 0], t_s[r] * dxy[k, 1]
            if (box_lo[j, 0] + ox > bounds[2] or box_hi[j, 0] + ox < bounds[0]
                    or box_lo[j, 1] + oy > bounds[3] or box_hi[j, 1] + oy < bounds[1]):
                continue
            pair_r[n_p], pair_j[n_p] = r, j
            pts[n_p, 0] = centers[k, 0] + ox
            pts[n_p, 1] = centers[k, 1] + oy
            n_p += 1
    prog, dist = project_points(pts[:n_p], ax, ay, dx, dy, len2, seg_len, start, origin, cell,
                                shape, cell_start, cell_segs, reach)
    # The corridor polygon contains every point within cos(pi/64) * half width of its line
    # (GEOS approximates round joins by 16 chords a quadrant) and lies within sqrt(2) * half
    # width of it (square caps).
    in_w = 0.998 * half_w
    out_w = math.sqrt(2.0) * half_w
    rows = np.empty(n_p, np.intp)
    ids = np.empty(n_p, np.intp)
    progress = np.empty(n_p)
    unsure = np.zeros(n_p, np.bool_)
    box_corners = np.empty((n_p, 4, 2))
    q = np.empty((4, 2))
    n = 0
    n_u = 0
    for i in range(n_p):
        r = pair_r[i]
        k = kept[pair_j[i]]
        sure_in = dist[i] < in_w and prog[i] > s_lo and prog[i] < s_hi
        if not sure_in and dist[i] > out_w + radii[k] + 1e-6:
            continue
        if not sure_in:
            for c in range(4):
                q[c, 0] = corners[k, c, 0] + t_s[r] * dxy[k, 0]
                q[c, 1] = corners[k, c, 1] + t_s[r] * dxy[k, 1]
            decision = (quad_line_decision(q, line, seg_lo, seg_hi, half_w, ends, ends_ok)
                        if exact else OPEN)
            if decision == MISS:
                continue
            if decision == OPEN:
                unsure[n] = True
                box_corners[n_u] = q
                n_u += 1
        rows[n], ids[n], progress[n] = r, k, prog[i]
        n += 1
    return (rows[:n].copy(), ids[:n].copy(), progress[:n].copy(), unsure[:n].copy(),
            box_corners[:n_u].copy())


@njit
def pack_candidates(ids: IntArray, prog: FloatArray, bounds: IntArray, red_ids: IntArray,
                    red_prog: FloatArray, red_start: IntArray, width: int
                    ) -> tuple[IntArray, IntArray, FloatArray]:
    """The rollout kernel's ``(S, P, C)`` candidate tables from every path's hits.

    Args:
        ids, prog: The paths' box hits one after the other (each step-major).
        bounds: ``(P, S + 1)`` each path's step slices, relative to its own hits.
        red_ids, red_prog: The paths' red lights one after the other.
        red_start: ``(P + 1,)`` where each path's red lights start.
        width: ``C``, at least each (step, path)'s boxes and red lights.

    Returns:
        Box index (-1 for red lights and padding), red-light index (-1 for boxes and
        padding), progress (-inf for padding); each row holds the step's boxes, then the
        path's red lights (``CorridorLeads.candidates``' order).
    """
    n_p = bounds.shape[0]
    n_s = bounds.shape[1] - 1
    box = np.full((max(n_s, 1), n_p, width), -1, np.intp)
    red = np.full((max(n_s, 1), n_p, width), -1, np.intp)
    out = np.full((max(n_s, 1), n_p, width), -np.inf)
    base = 0
    for p in range(n_p):
        for s in range(n_s):
            c = 0
            for i in range(base + bounds[p, s], base + bounds[p, s + 1]):
                box[s, p, c] = ids[i]
                out[s, p, c] = prog[i]
                c += 1
            for i in range(red_start[p], red_start[p + 1]):
                red[s, p, c] = red_ids[i]
                out[s, p, c] = red_prog[i]
                c += 1
        base += bounds[p, n_s]
    return box, red, out
