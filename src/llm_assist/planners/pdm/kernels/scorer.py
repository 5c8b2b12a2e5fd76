"""Collision and TTC box checks of the scorer (reference ``scoring/pdm_scorer.py``), compiled.

:func:`box_hits` finds every (ego box, object) pair that overlaps on the ego box's forecast
layer, like ``scorer._box_hits``: the same axis-aligned bounds filter, then the same
separating-axis test (touching counts). The broad phase differs (objects of a layer sorted by
x, a binary-searched window per ego box instead of a grid), which only changes the order of
the pairs; callers sort them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
Int32Array = npt.NDArray[np.int32]

__all__ = [
    "collision_scores",
    "corner_boxes_intersect",
    "distinct_rows",
    "ego_area_flags",
    "first_box_hits",
    "rear_axle_boxes",
    "rear_axle_centers",
    "ttc_scores",
    "unique_rows",
    "worst_oncoming_stretch",
]


@njit
def _layer_table(objs: IntArray, layer_time: FloatArray, centers: FloatArray, dxy: FloatArray,
                 half_lengths: FloatArray, half_widths: FloatArray, cos_h: FloatArray,
                 sin_h: FloatArray) -> tuple[FloatArray, FloatArray, IntArray, FloatArray,
                                             FloatArray, FloatArray, FloatArray]:
    """Objects per forecast layer, sorted by x: ``(bx, by, order, bhx, bhy, sorted_x, y_range)``.

    ``bx, by, order, sorted_x`` are ``(L, O)``; ``bhx, bhy`` the half extents ``(O,)`` of the
    objects' axis-aligned bounds; ``y_range (L, 2)`` the lowest and highest y any object's
    bounds reach on the layer.
    """
    n_o = objs.shape[0]
    n_l = layer_time.shape[0]
    bx = np.empty((n_l, n_o))
    by = np.empty((n_l, n_o))
    order = np.empty((n_l, n_o), np.intp)
    bhx = np.empty(n_o)
    bhy = np.empty(n_o)
    for j in range(n_o):
        k = objs[j]
        bhx[j] = half_lengths[k] * abs(cos_h[k]) + half_widths[k] * abs(sin_h[k])
        bhy[j] = half_lengths[k] * abs(sin_h[k]) + half_widths[k] * abs(cos_h[k])
    xs = np.empty(n_o)
    sorted_x = np.empty((n_l, n_o))
    y_range = np.empty((n_l, 2))
    for lay in range(n_l):
        t_b = layer_time[lay]
        lo_y, hi_y = np.inf, -np.inf
        for j in range(n_o):
            k = objs[j]
            xs[j] = centers[k, 0] + t_b * dxy[k, 0]
            by[lay, j] = centers[k, 1] + t_b * dxy[k, 1]
            lo_y = min(lo_y, by[lay, j] - bhy[j])
            hi_y = max(hi_y, by[lay, j] + bhy[j])
        bx[lay] = xs
        order[lay] = np.argsort(xs)
        for j in range(n_o):
            sorted_x[lay, j] = xs[order[lay, j]]
        y_range[lay, 0], y_range[lay, 1] = lo_y, hi_y
    return bx, by, order, bhx, bhy, sorted_x, y_range


@njit
def _boxes_overlap(dx: float, dy: float, ac: float, as_: float, e_hl: float, e_hw: float,
                   bc: float, bs: float, bl: float, bw: float) -> bool:
    """``OrientedBoxes.intersects`` of one pair, ``(dx, dy)`` from the ego box to the object."""
    cd = abs(ac * bc + as_ * bs)
    sd = abs(as_ * bc - ac * bs)
    return not (abs(dx * ac + dy * as_) > e_hl + bl * cd + bw * sd
                or abs(dy * ac - dx * as_) > e_hw + bl * sd + bw * cd
                or abs(dx * bc + dy * bs) > bl + e_hl * cd + e_hw * sd
                or abs(dy * bc - dx * bs) > bw + e_hl * sd + e_hw * cd)


@njit
def first_box_hits(
    centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, speed: FloatArray,
    offsets: IntArray, dt: float, stopped_mps: float, project: bool, stride: int, fc_dt: float,
    e_hl: float, e_hw: float, objs: IntArray, obj_centers: FloatArray, dxy: FloatArray,
    half_lengths: FloatArray, half_widths: FloatArray, obj_cos: FloatArray,
    obj_sin: FloatArray,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """The first overlap of every (proposal, object) pair of the scorer's box checks
    (``scorer._collision_pairs`` and ``scorer._ttc_pairs``).

    Ego box ``(p, t, f)`` is the box at step ``t``, projected ``offsets[f]`` steps ahead at its
    speed along its heading when ``project`` (TTC; steps slower than ``stopped_mps`` are
    skipped), else the box itself (collisions; ``offsets`` is ``[0]``). It is tested against the
    forecast at step ``t + offsets[f]`` with the numpy path's axis-aligned bounds filter and
    separating-axis test (touching counts). Boxes are visited in (step, offset) order per
    proposal, so the first hit of an object is its first in that order and later boxes skip the
    object; per-layer y bounds of all objects and an x window over the objects sorted by x skip
    far boxes (both only drop pairs the bounds filter rejects).

    Args:
        centers: ``(N, T, 2)`` ego box centres.
        cos_h, sin_h, speed: ``(N, T)`` ego heading cos / sin and speed.
        offsets: ``(F,)`` projection offsets [steps]; ``dt`` the step [s].
        stopped_mps: With ``project``, steps slower than this are skipped.
        project: Project the boxes (TTC) or not (collisions).
        stride, fc_dt: The forecast's resolution [steps] and sampling interval [s].
        e_hl, e_hw: Ego half length and width.
        objs: ``(O,)`` objects taking part (valid, not ignored), ascending.
        obj_centers, dxy: ``(K, 2)`` object centres at t = 0 and velocities.
        half_lengths, half_widths, obj_cos, obj_sin: ``(K,)`` object extents and heading.

    Returns:
        ``(proposal, step, offset index, object)`` of each first hit, in (proposal, object)
        order.
    """
    n, t1 = speed.shape
    n_f = offsets.shape[0]
    n_o = objs.shape[0]
    empty = np.zeros(0, np.intp)
    if n_o == 0 or n == 0 or t1 == 0:
        return empty, empty, empty, empty
    n_l = 0
    for f in range(n_f):
        n_l = max(n_l, (t1 - 1 + offsets[f]) // stride + 1)
    layer_time = np.empty(n_l)
    for m in range(n_l):
        layer_time[m] = (m * stride) * fc_dt
    bx, by, order, bhx, bhy, sorted_x, y_range = _layer_table(
        objs, layer_time, obj_centers, dxy, half_lengths, half_widths, obj_cos, obj_sin)
    max_bhx = bhx.max()
    hit_t = np.full(n_o, -1, np.intp)
    hit_f = np.empty(n_o, np.intp)
    cap = 64
    out_p = np.empty(cap, np.intp)
    out_t = np.empty(cap, np.intp)
    out_f = np.empty(cap, np.intp)
    out_k = np.empty(cap, np.intp)
    count = 0
    for p in range(n):
        found = 0
        for t in range(t1):
            v = speed[p, t]
            if project and not v >= stopped_mps:
                continue
            ac, as_ = cos_h[p, t], sin_h[p, t]
            vx, vy = ac * v, as_ * v
            ahx = e_hl * abs(ac) + e_hw * abs(as_)
            ahy = e_hl * abs(as_) + e_hw * abs(ac)
            reach = ahx + max_bhx + 1e-6
            for f in range(n_f):
                if project:
                    shift = offsets[f] * dt
                    ex = centers[p, t, 0] + vx * shift
                    ey = centers[p, t, 1] + vy * shift
                else:
                    ex, ey = centers[p, t, 0], centers[p, t, 1]
                lay = (t + offsets[f]) // stride
                if lay < 0 or lay >= n_l:
                    continue
                # No object's bounds reach this y band (1e-3 m of slack over rounding).
                if ey - ahy > y_range[lay, 1] + 1e-3 or ey + ahy < y_range[lay, 0] - 1e-3:
                    continue
                lo = np.searchsorted(sorted_x[lay], ex - reach)
                for r in range(lo, n_o):
                    if sorted_x[lay, r] > ex + reach:
                        break
                    j = order[lay, r]
                    if hit_t[j] >= 0:
                        continue
                    dx, dy = bx[lay, j] - ex, by[lay, j] - ey
                    if not (abs(dx) <= ahx + bhx[j] and abs(dy) <= ahy + bhy[j]):
                        continue
                    k = objs[j]
                    if _boxes_overlap(dx, dy, ac, as_, e_hl, e_hw, obj_cos[k], obj_sin[k],
                                      half_lengths[k], half_widths[k]):
                        hit_t[j], hit_f[j] = t, f
                        found += 1
            if found == n_o:
                break
        if found == 0:
            continue
        if count + found > cap:
            cap = max(2 * cap, count + found)
            out_p, out_t = _grown(out_p, count, cap), _grown(out_t, count, cap)
            out_f, out_k = _grown(out_f, count, cap), _grown(out_k, count, cap)
        for j in range(n_o):
            if hit_t[j] >= 0:
                out_p[count], out_t[count] = p, hit_t[j]
                out_f[count], out_k[count] = hit_f[j], objs[j]
                count += 1
                hit_t[j] = -1
    return (out_p[:count].copy(), out_t[:count].copy(), out_f[:count].copy(),
            out_k[:count].copy())


@njit
def _separated(ax: float, ay: float, seg: FloatArray, box: FloatArray) -> bool:
    """``boxes._separated_on`` of one segment ``(2, 2)`` and one box ``(4, 2)`` on one axis:
    numpy's ``max`` / ``min`` carry a NaN, so any NaN projection means not separated."""
    s_lo, s_hi = np.inf, -np.inf
    b_lo, b_hi = np.inf, -np.inf
    nan = False
    for c in range(2):
        v = seg[c, 0] * ax + seg[c, 1] * ay
        nan |= np.isnan(v)
        s_lo, s_hi = min(s_lo, v), max(s_hi, v)
    for c in range(4):
        v = box[c, 0] * ax + box[c, 1] * ay
        nan |= np.isnan(v)
        b_lo, b_hi = min(b_lo, v), max(b_hi, v)
    return not nan and (s_hi < b_lo or b_hi < s_lo)


@njit
def collision_scores(
    pn: IntArray, pt: IntArray, k: IntArray, behind: npt.NDArray[np.bool_], states: FloatArray,
    cos_h: FloatArray, sin_h: FloatArray, speed: FloatArray, off_lane: npt.NDArray[np.bool_],
    obj_corners: FloatArray, dxy: FloatArray, is_agent: npt.NDArray[np.bool_],
    obj_speeds: FloatArray, stride: int, fc_dt: float, rear_to_center: float, half_l: float,
    half_w: float, ego_stopped_mps: float, track_stopped_mps: float, static_score: float,
) -> tuple[FloatArray, FloatArray]:
    """The no-collision scores and first at-fault steps ``(N,)`` of the first hits ``(pn, pt,
    k)`` (``scorer._collision_scores``' numpy path, the same decisions and floats).

    A hit is at fault where the ego moves and the track is stopped, or all three of ego moving,
    track moving and the track not ``behind`` hold and the ego's front edge (corners FL -> FR,
    ``rear_axle_boxes``' arithmetic) touches the track's box at the hit's forecast time or the
    ego box is off its lane (``off_lane (N, T)``).
    """
    n = speed.shape[0]
    no_collision = np.ones(n)
    collision_idx = np.full(n, np.inf)
    seg = np.empty((2, 2))
    box = np.empty((4, 2))
    for i in range(pn.shape[0]):
        p, t, j = pn[i], pt[i], k[i]
        ego_stopped = speed[p, t] <= ego_stopped_mps
        track_stopped = not is_agent[j] or obj_speeds[j] <= track_stopped_mps
        active = not ego_stopped and not track_stopped and not behind[i]
        at_fault = not ego_stopped and track_stopped
        if active and not at_fault:
            at_fault = off_lane[p, t] or _front_touches(
                states[p, t, 0], states[p, t, 1], cos_h[p, t], sin_h[p, t], rear_to_center,
                half_l, half_w, obj_corners[j], dxy[j],
                float((t // stride) * stride) * fc_dt, seg, box)
        if not at_fault:
            continue
        value = 0.0 if is_agent[j] else static_score
        no_collision[p] = min(no_collision[p], value)
        collision_idx[p] = min(collision_idx[p], float(t))
    return no_collision, collision_idx


@njit
def ttc_scores(pn: IntArray, pt: IntArray, bearing: FloatArray,
               off_lane: npt.NDArray[np.bool_], n: int, ahead_rad: float, behind_rad: float,
               ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """TTC scores and first infraction steps ``(N,)`` of the first TTC hits ``(pn, pt)`` with
    their bearings (``scorer._ttc_scores``' numpy path), and the hits whose verdict needs the
    intersection layer (neither ahead nor behind, the ego box on its lane): the caller adds
    those the map puts in an intersection. A NaN bearing is neither ahead nor behind."""
    ttc = np.ones(n)
    ttc_idx = np.full(n, np.inf)
    need = np.zeros(pn.shape[0], np.bool_)
    for i in range(pn.shape[0]):
        p, t = pn[i], pt[i]
        ahead = bearing[i] < ahead_rad
        not_behind = not bearing[i] > behind_rad
        if ahead or (off_lane[p, t] and not_behind):
            ttc[p] = 0.0
            ttc_idx[p] = min(ttc_idx[p], float(t))
        elif not_behind:
            need[i] = True
    return ttc, ttc_idx, need


@njit
def _front_touches(x: float, y: float, c: float, s: float, rear_to_center: float, half_l: float,
                   half_w: float, corners: FloatArray, dxy: FloatArray, time_s: float,
                   seg: FloatArray, box: FloatArray) -> bool:
    """``boxes.segment_intersects_box`` of the ego's front edge and an object box moved by
    ``time_s * dxy``; ``seg``, ``box`` scratch."""
    cx = x + rear_to_center * c
    cy = y + rear_to_center * s
    lon_x, lon_y = c * half_l, s * half_l
    lat_x, lat_y = -s * half_w, c * half_w
    seg[0, 0], seg[0, 1] = cx + lon_x + lat_x, cy + lon_y + lat_y
    seg[1, 0], seg[1, 1] = cx + lon_x - lat_x, cy + lon_y - lat_y
    for q in range(4):
        box[q, 0] = corners[q, 0] + time_s * dxy[0]
        box[q, 1] = corners[q, 1] + time_s * dxy[1]
    dx = seg[1, 0] - seg[0, 0]
    dy = seg[1, 1] - seg[0, 1]
    if _separated(-dy, dx, seg, box):
        return False
    for q in range(2):
        if _separated(box[q + 1, 0] - box[q, 0], box[q + 1, 1] - box[q, 1], seg, box):
            return False
    return True


@njit
def _grown(a: IntArray, count: int, cap: int) -> IntArray:
    out = np.empty(cap, np.intp)
    out[:count] = a[:count]
    return out


@njit
def ego_area_flags(box_off: Int32Array, polygon: Int32Array, mask: npt.NDArray[np.uint8],
                   on_route: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """Ego-area flags ``(poses, 3)`` (``scorer.EgoAreaIndex`` columns) from the containment of
    the poses' points (``DrivableAreaMap.box_point_masks``).

    Args:
        box_off: ``(poses + 1,)`` pose ``i``'s entries are ``box_off[i]:box_off[i + 1]``.
        polygon: The entries' polygons; ``mask`` their points strictly inside (bits 0-3 the
            corners, bit 4 the centre).
        on_route: Whether each polygon is an on-route lane.
    """
    poses = box_off.shape[0] - 1
    out = np.zeros((poses, 3), np.bool_)
    for i in range(poses):
        with_corner = 0
        all_four = False
        covered = 0
        center_on_route = False
        for e in range(box_off[i], box_off[i + 1]):
            m = mask[e]
            corners = m & 15
            covered |= corners
            if corners:
                with_corner += 1
                all_four |= corners == 15
            if m & 16 and on_route[polygon[e]]:
                center_on_route = True
        out[i, 0] = with_corner > 1 and not all_four
        out[i, 1] = covered != 15
        out[i, 2] = not center_on_route
    return out


@njit
def unique_rows(rows: npt.NDArray[np.uint64]) -> tuple[IntArray, IntArray]:
    """Bitwise-distinct rows ``(N, K)`` (float bits): ``(first (U,), inverse (N,))``, the first
    row of each distinct content in row order and the distinct index of every row."""
    n, k = rows.shape
    size = 1
    while size < 2 * n:
        size *= 2
    table = np.full(size, -1, np.intp)
    first = np.empty(n, np.intp)
    inverse = np.empty(n, np.intp)
    n_u = 0
    for i in range(n):
        h = np.uint64(14695981039346656037)
        for j in range(k):
            h = (h ^ rows[i, j]) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(size - 1))
        while True:
            u = table[slot]
            if u < 0:
                table[slot] = n_u
                first[n_u] = i
                inverse[i] = n_u
                n_u += 1
                break
            r = first[u]
            same = True
            for j in range(k):
                if rows[r, j] != rows[i, j]:
                    same = False
                    break
            if same:
                inverse[i] = u
                break
            slot = np.int64((slot + 1) & (size - 1))
    return first[:n_u].copy(), inverse


def distinct_rows(a: FloatArray) -> tuple[IntArray, IntArray]:
    """:func:`unique_rows` of the float64 rows ``a (N, ...)``: rows are equal where their bits
    are (the values a row-by-row computation cannot tell apart)."""
    rows = np.ascontiguousarray(a, np.float64).reshape(a.shape[0], -1)
    return unique_rows(rows.view(np.uint64))


@njit
def worst_oncoming_stretch(centers: FloatArray, oncoming: npt.NDArray[np.bool_]) -> FloatArray:
    """``scorer.driving_direction_scores``' largest distance ``(N,)`` travelled in one contiguous
    stretch of oncoming steps.

    As the numpy path: step ``t``'s length ``sqrt(dx^2 + dy^2)`` counts where step ``t`` is
    oncoming (the first step never), summed from 0 in step order per stretch; the largest sum,
    at least 0, NaN if any sum is NaN (numpy's ``max``).

    Args:
        centers: ``(N, T, 2)`` box centres.
        oncoming: ``(N, T)`` the centre outside the route lanes.
    """
    n, t1 = oncoming.shape
    out = np.empty(n)
    for p in range(n):
        worst, run = 0.0, 0.0
        nan = False
        for t in range(t1):
            if t > 0 and oncoming[p, t] != oncoming[p, t - 1]:
                nan |= np.isnan(run)
                worst = max(worst, run)
                run = 0.0
            if t > 0 and oncoming[p, t]:
                dx = centers[p, t, 0] - centers[p, t - 1, 0]
                dy = centers[p, t, 1] - centers[p, t - 1, 1]
                run += np.sqrt(dx * dx + dy * dy)
        nan |= np.isnan(run)
        out[p] = np.nan if nan else max(worst, run)
    return out


@njit
def corner_boxes_intersect(a: FloatArray, b: FloatArray) -> npt.NDArray[np.bool_]:
    """``boxes.boxes_intersect`` of box pairs ``(M, 4, 2)``: the same four separating axes
    (two edges of each box) and the same projections."""
    m = a.shape[0]
    out = np.empty(m, np.bool_)
    for i in range(m):
        sep = False
        for box in range(2):
            src = a if box == 0 else b
            for e in range(2):
                ax = src[i, e + 1, 0] - src[i, e, 0]
                ay = src[i, e + 1, 1] - src[i, e, 1]
                a_lo, a_hi = np.inf, -np.inf
                b_lo, b_hi = np.inf, -np.inf
                for c in range(4):
                    pa = a[i, c, 0] * ax + a[i, c, 1] * ay
                    pb = b[i, c, 0] * ax + b[i, c, 1] * ay
                    a_lo, a_hi = min(a_lo, pa), max(a_hi, pa)
                    b_lo, b_hi = min(b_lo, pb), max(b_hi, pb)
                if a_hi < b_lo or b_hi < a_lo:
                    sep = True
        out[i] = not sep
    return out


@njit
def rear_axle_centers(poses: FloatArray, cos_h: FloatArray, sin_h: FloatArray,
                      rear_to_center: float) -> FloatArray:
    """The centres ``(M, 2)`` of :func:`rear_axle_boxes` alone."""
    m = poses.shape[0]
    centers = np.empty((m, 2))
    for i in range(m):
        centers[i, 0] = poses[i, 0] + rear_to_center * cos_h[i]
        centers[i, 1] = poses[i, 1] + rear_to_center * sin_h[i]
    return centers


@njit
def rear_axle_boxes(poses: FloatArray, cos_h: FloatArray, sin_h: FloatArray, rear_to_center: float,
                    half_l: float, half_w: float) -> tuple[FloatArray, FloatArray]:
    """``boxes.box_corners_from_rear_axle``: centres ``(M, 2)`` and corners ``(M, 4, 2)`` (FL,
    RL, RR, FR) of rear-axle poses ``(M, >= 2)`` with heading cos / sin ``(M,)``, in the
    reference's operation order."""
    m = poses.shape[0]
    centers = np.empty((m, 2))
    corners = np.empty((m, 4, 2))
    for i in range(m):
        c, s = cos_h[i], sin_h[i]
        cx = poses[i, 0] + rear_to_center * c
        cy = poses[i, 1] + rear_to_center * s
        lon_x, lon_y = c * half_l, s * half_l
        lat_x, lat_y = -s * half_w, c * half_w
        centers[i, 0], centers[i, 1] = cx, cy
        corners[i, 0, 0], corners[i, 0, 1] = cx + lon_x + lat_x, cy + lon_y + lat_y
        corners[i, 1, 0], corners[i, 1, 1] = cx - lon_x + lat_x, cy - lon_y + lat_y
        corners[i, 2, 0], corners[i, 2, 1] = cx - lon_x - lat_x, cy - lon_y - lat_y
        corners[i, 3, 0], corners[i, 3, 1] = cx + lon_x - lat_x, cy + lon_y - lat_y
    return centers, corners
