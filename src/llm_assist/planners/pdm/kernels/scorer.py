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

__all__ = [
    "box_hits",
    "corner_boxes_intersect",
    "ego_area_flags",
    "first_hits",
    "rear_axle_boxes",
    "ttc_hits",
]


@njit
def box_hits(
    ex: FloatArray, ey: FloatArray, ecos: FloatArray, esin: FloatArray, e_hl: float,
    e_hw: float, layer: IntArray, objs: IntArray, layer_time: FloatArray, centers: FloatArray,
    dxy: FloatArray, half_lengths: FloatArray, half_widths: FloatArray, cos_h: FloatArray,
    sin_h: FloatArray,
) -> tuple[IntArray, IntArray]:
    """``(ego index, object index)`` of every overlapping pair.

    Args:
        ex, ey, ecos, esin: ``(E,)`` ego box centres and heading cos / sin.
        e_hl, e_hw: Ego half length and width.
        layer: ``(E,)`` forecast layer of each ego box.
        objs: ``(O,)`` objects taking part (valid, not ignored).
        layer_time: ``(L,)`` forecast time [s] of each layer.
        centers, dxy: ``(K, 2)`` object centres at t = 0 and velocities.
        half_lengths, half_widths, cos_h, sin_h: ``(K,)`` object extents and heading.
    """
    n_e = ex.shape[0]
    n_o = objs.shape[0]
    n_l = layer_time.shape[0]
    # Objects per layer, sorted by x: positions, half extents of their axis-aligned bounds.
    bx = np.empty((n_l, n_o))
    by = np.empty((n_l, n_o))
    order = np.empty((n_l, n_o), np.intp)
    bhx = np.empty(n_o)
    bhy = np.empty(n_o)
    for j in range(n_o):
        k = objs[j]
        bhx[j] = half_lengths[k] * abs(cos_h[k]) + half_widths[k] * abs(sin_h[k])
        bhy[j] = half_lengths[k] * abs(sin_h[k]) + half_widths[k] * abs(cos_h[k])
    max_bhx = bhx.max() if n_o else 0.0
    xs = np.empty(n_o)
    sorted_x = np.empty((n_l, n_o))
    for lay in range(n_l):
        t_b = layer_time[lay]
        for j in range(n_o):
            k = objs[j]
            xs[j] = centers[k, 0] + t_b * dxy[k, 0]
            by[lay, j] = centers[k, 1] + t_b * dxy[k, 1]
        bx[lay] = xs
        order[lay] = np.argsort(xs)
        for j in range(n_o):
            sorted_x[lay, j] = xs[order[lay, j]]
    cap = 64
    out_e = np.empty(cap, np.intp)
    out_k = np.empty(cap, np.intp)
    count = 0
    for i in range(n_e):
        lay = layer[i]
        if lay < 0 or lay >= n_l or n_o == 0:
            continue
        ac, as_ = ecos[i], esin[i]
        ahx = e_hl * abs(ac) + e_hw * abs(as_)
        ahy = e_hl * abs(as_) + e_hw * abs(ac)
        reach = ahx + max_bhx + 1e-6
        lo = np.searchsorted(sorted_x[lay], ex[i] - reach)
        for r in range(lo, n_o):
            if sorted_x[lay, r] > ex[i] + reach:
                break
            j = order[lay, r]
            dx, dy = bx[lay, j] - ex[i], by[lay, j] - ey[i]
            if not (abs(dx) <= ahx + bhx[j] and abs(dy) <= ahy + bhy[j]):
                continue
            k = objs[j]
            bc, bs = cos_h[k], sin_h[k]
            bl, bw = half_lengths[k], half_widths[k]
            cd = abs(ac * bc + as_ * bs)
            sd = abs(as_ * bc - ac * bs)
            if (abs(dx * ac + dy * as_) > e_hl + bl * cd + bw * sd
                    or abs(dy * ac - dx * as_) > e_hw + bl * sd + bw * cd
                    or abs(dx * bc + dy * bs) > bl + e_hl * cd + e_hw * sd
                    or abs(dy * bc - dx * bs) > bw + e_hl * sd + e_hw * cd):
                continue
            if count == cap:
                cap *= 2
                grown_e = np.empty(cap, np.intp)
                grown_k = np.empty(cap, np.intp)
                grown_e[:count] = out_e[:count]
                grown_k[:count] = out_k[:count]
                out_e, out_k = grown_e, grown_k
            out_e[count], out_k[count] = i, k
            count += 1
    return out_e[:count].copy(), out_k[:count].copy()


@njit
def ego_area_flags(hits: IntArray, offsets: IntArray, on_route: npt.NDArray[np.bool_],
                   poses: int) -> npt.NDArray[np.bool_]:
    """Ego-area flags ``(poses, 3)`` (``scorer.EgoAreaIndex`` columns) from the containment hits.

    Args:
        hits: Point indices (pose * 5 + slot; slots 0-3 the corners, 4 the centre) strictly
            inside a polygon, ascending per polygon.
        offsets: ``(A + 1,)`` polygon ``a``'s hits are ``hits[offsets[a]:offsets[a + 1]]``.
        on_route: ``(A,)`` whether polygon ``a`` is an on-route lane.
        poses: Number of poses.
    """
    polys_with_corner = np.zeros(poses, np.intp)
    all_four = np.zeros(poses, np.bool_)
    covered = np.zeros(poses * 5, np.bool_)
    center_on_route = np.zeros(poses, np.bool_)
    for a in range(offsets.shape[0] - 1):
        last, count = -1, 0
        for q in range(offsets[a], offsets[a + 1] + 1):
            pose = hits[q] // 5 if q < offsets[a + 1] else -2
            if pose != last:  # the corners of pose ``last`` in polygon a are counted
                if count > 0:
                    polys_with_corner[last] += 1
                    if count == 4:
                        all_four[last] = True
                last, count = pose, 0
            if q == offsets[a + 1]:
                break
            covered[hits[q]] = True
            if hits[q] % 5 < 4:
                count += 1
            elif on_route[a]:
                center_on_route[pose] = True
    out = np.zeros((poses, 3), np.bool_)
    for i in range(poses):
        out[i, 0] = polys_with_corner[i] > 1 and not all_four[i]
        out[i, 1] = not (covered[5 * i] and covered[5 * i + 1] and covered[5 * i + 2]
                         and covered[5 * i + 3])
        out[i, 2] = not center_on_route[i]
    return out


@njit
def ttc_hits(
    centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, speed: FloatArray,
    offsets: IntArray, dt: float, stopped_mps: float, stride: int, fc_dt: float, e_hl: float,
    e_hw: float, objs: IntArray, obj_centers: FloatArray, dxy: FloatArray,
    half_lengths: FloatArray, half_widths: FloatArray, obj_cos: FloatArray,
    obj_sin: FloatArray,
) -> tuple[IntArray, IntArray]:
    """The TTC check's overlapping pairs (``scorer.score``): every ego box of a moving step
    projected ``offsets`` steps ahead at its speed, against the forecast at that step.

    Args:
        centers: ``(N, T, 2)`` ego box centres.
        cos_h, sin_h, speed: ``(N, T)`` ego heading cos / sin and speed.
        offsets: ``(F,)`` projection offsets [steps]; ``dt`` the step [s].
        stopped_mps: Steps slower than this are skipped.
        stride, fc_dt: The forecast's resolution [steps] and sampling interval [s].
        e_hl, e_hw: Ego half length and width.
        objs ... obj_sin: As :func:`box_hits`.

    Returns:
        ``(flat, object)``: ``flat = (proposal * T + step) * F + offset index`` of each pair.
    """
    n, t1 = speed.shape
    n_f = offsets.shape[0]
    count = 0
    for p in range(n):
        for t in range(t1):
            if speed[p, t] >= stopped_mps:
                count += n_f
    flat = np.empty(count, np.intp)
    ex = np.empty(count)
    ey = np.empty(count)
    ecos = np.empty(count)
    esin = np.empty(count)
    layer = np.empty(count, np.intp)
    i = 0
    n_maps = 0
    for p in range(n):
        for t in range(t1):
            v = speed[p, t]
            if not v >= stopped_mps:
                continue
            vx, vy = cos_h[p, t] * v, sin_h[p, t] * v
            for f in range(n_f):
                shift = offsets[f] * dt
                flat[i] = (p * t1 + t) * n_f + f
                ex[i] = centers[p, t, 0] + vx * shift
                ey[i] = centers[p, t, 1] + vy * shift
                ecos[i], esin[i] = cos_h[p, t], sin_h[p, t]
                layer[i] = (t + offsets[f]) // stride
                n_maps = max(n_maps, layer[i] + 1)
                i += 1
    if count == 0 or objs.shape[0] == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    layer_time = np.empty(n_maps)
    for m in range(n_maps):
        layer_time[m] = (m * stride) * fc_dt
    ia, k = box_hits(ex, ey, ecos, esin, e_hl, e_hw, layer, objs, layer_time, obj_centers, dxy,
                     half_lengths, half_widths, obj_cos, obj_sin)
    return flat[ia], k


@njit
def first_hits(prop: IntArray, obj: IntArray, key: IntArray, n_prop: int, n_obj: int
               ) -> IntArray:
    """``scorer._first_hits``: the hit with the smallest ``key`` (the first on ties) of every
    (proposal, object) pair, in (proposal, object) order."""
    best = np.full(n_prop * n_obj, -1, np.intp)
    for i in range(prop.shape[0]):
        cell = prop[i] * n_obj + obj[i]
        if best[cell] < 0 or key[i] < key[best[cell]]:
            best[cell] = i
    n = 0
    for cell in range(best.shape[0]):
        if best[cell] >= 0:
            n += 1
    out = np.empty(n, np.intp)
    n = 0
    for cell in range(best.shape[0]):
        if best[cell] >= 0:
            out[n] = best[cell]
            n += 1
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
