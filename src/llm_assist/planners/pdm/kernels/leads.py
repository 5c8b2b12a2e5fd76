"""IDM rollout with the leading-agent search of :class:`~llm_assist.planners.pdm.proposals.
ProposalGenerator` (reference ``proposal/pdm_generator.py``, ``proposal/pdm_generator.py``, leading-agent search), compiled.

The Python side keeps the corridor tests (shapely) and hands over, per lead-search step, each
path's candidates; this kernel then runs every IDM step and every lead search of the horizon:
ego footprint at ``t - 1`` (the path at the IDM progress), centre-distance pruning, exact
box-to-box distances, polygon distances to red lights, the nearest candidate (first minimum in
candidate order) and the reference's shared lead buffer (``lead_buffer_leak``).

Polygon distances are :func:`llm_assist.core.polygon_kernels.polygon_distance` (GEOS's
``DistanceOp``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.core.polygon_kernels import polygon_distance

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

__all__ = ["BOX_COLUMNS", "box_distance", "polygon_distance", "rollout_idm"]

BOX_COLUMNS = ("x", "y", "dx", "dy", "cos", "sin", "half_length", "half_width", "radius",
               "speed", "heading")
"""Columns of the ``(K, 11)`` object table: centre at t = 0, velocity, heading cos/sin, half
extents, bounding radius, speed (0 for static objects), heading."""


@njit
def box_distance(ax: float, ay: float, ac: float, as_: float, al: float, aw: float,
                 bx: float, by: float, bc: float, bs: float, bl: float, bw: float) -> float:
    """Distance of two oriented boxes (0 when they intersect); ``box_distance_scalar``'s maths."""
    dx, dy = bx - ax, by - ay
    cos_d = ac * bc + as_ * bs
    sin_d = as_ * bc - ac * bs
    cd, sd = abs(cos_d), abs(sin_d)
    if not (abs(dx * ac + dy * as_) > al + bl * cd + bw * sd
            or abs(dy * ac - dx * as_) > aw + bl * sd + bw * cd
            or abs(dx * bc + dy * bs) > bl + al * cd + aw * sd
            or abs(dy * bc - dx * bs) > bw + al * sd + aw * cd):
        return 0.0
    best = math.inf
    for side in range(2):
        if side == 0:  # corners of a in b's frame
            px, py, pc, ps, ql, qw, rl, rw, cdn, sdn = -dx, -dy, bc, bs, al, aw, bl, bw, cos_d, sin_d
        else:  # corners of b in a's frame (relative heading negated)
            px, py, pc, ps, ql, qw, rl, rw, cdn, sdn = dx, dy, ac, as_, bl, bw, al, aw, cos_d, -sin_d
        du = px * pc + py * ps
        dw = py * pc - px * ps
        for corner in range(4):
            sl = 1.0 if corner == 0 or corner == 3 else -1.0
            sw = 1.0 if corner < 2 else -1.0
            u = du + sl * ql * cdn - sw * qw * sdn
            w = dw + sl * ql * sdn + sw * qw * cdn
            eu = max(abs(u) - rl, 0.0)
            ew = max(abs(w) - rw, 0.0)
            d = math.sqrt(eu * eu + ew * ew)
            if d < best:
                best = d
    return best


@njit
def _interp3(q: float, xp: FloatArray, f0: FloatArray, f1: FloatArray, f2: FloatArray
             ) -> tuple[float, float, float]:
    """``np.interp`` of three tables at one point, one search (numpy's formula for each; the
    last vertex at or below ``q``)."""
    n = xp.shape[0]
    if q < xp[0]:
        return f0[0], f1[0], f2[0]
    if q >= xp[n - 1]:
        return f0[n - 1], f1[n - 1], f2[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:  # xp[lo] <= q < xp[hi]
        mid = (lo + hi) >> 1
        if q >= xp[mid]:
            lo = mid
        else:
            hi = mid
    if xp[lo] == q:
        return f0[lo], f1[lo], f2[lo]
    span = xp[lo + 1] - xp[lo]
    du = q - xp[lo]
    return ((f0[lo + 1] - f0[lo]) / span * du + f0[lo],
            (f1[lo + 1] - f1[lo]) / span * du + f1[lo],
            (f2[lo + 1] - f2[lo]) / span * du + f2[lo])


@njit
def _pose_at(q_raw: float, lo: float, hi: float, off: float, prog: FloatArray,
             ux: FloatArray, uy: FloatArray, uh: FloatArray) -> tuple[float, float, float]:
    """The laid-end-to-end path bundle at progress ``q_raw`` (``ProposalGenerator._poses_at``)."""
    q = min(max(q_raw, lo), hi) + off
    x, y, h = _interp3(q, prog, ux, uy, uh)
    return x, y, np.arctan2(np.sin(h), np.cos(h))


_FREE_ROAD = -2
"""Object index of a lead search that found nothing ahead (``-1``: a red light)."""


@njit
def _lead_search(
    x_e: float, p: int, j: int, slot: int, t_s: float, cand_box: IntArray, cand_red: IntArray,
    cand_prog: FloatArray, path_len: FloatArray, bundle: FloatArray, row_bundle: FloatArray,
    objects: FloatArray, red_rings: FloatArray, red_start: IntArray, ego_geom: FloatArray,
    cd: FloatArray, dist: FloatArray, ego_ring: FloatArray,
) -> tuple[float, int, float]:
    """Nearest candidate ahead of row ``j`` (path ``p``, progress ``x_e``) at a search step:
    ``(lead progress, object index or -1 (red light) or _FREE_ROAD, the object's speed along
    the ego heading)``; a function of ``(slot, p, x_e)`` alone (``row_bundle`` is per path)."""
    n_cand = cand_prog.shape[2]
    r2c, e_hl, e_hw, e_rad = ego_geom[0], ego_geom[1], ego_geom[2], ego_geom[3]
    prog, ux, uy, uh = bundle[0], bundle[1], bundle[2], bundle[3]
    best_k = -1
    has_box = False
    for c in range(n_cand):
        dist[c] = math.inf
        if cand_prog[slot, p, c] > x_e:
            if best_k < 0:
                best_k = c
            if cand_box[slot, p, c] >= 0:
                has_box = True
    if best_k < 0:  # free road
        return path_len[p], _FREE_ROAD, 0.0
    ex, ey, eh = _pose_at(x_e, row_bundle[0, j], row_bundle[1, j], row_bundle[2, j], prog, ux,
                          uy, uh)
    ec, es = np.cos(eh), np.sin(eh)
    gx, gy = ex + r2c * ec, ey + r2c * es
    if has_box:
        upper = math.inf
        for c in range(n_cand):
            cd[c] = math.inf
            b = cand_box[slot, p, c]
            if b >= 0 and cand_prog[slot, p, c] > x_e:
                ox = objects[b, 0] + t_s * objects[b, 2]
                oy = objects[b, 1] + t_s * objects[b, 3]
                cd[c] = np.hypot(ox - gx, oy - gy)
                upper = min(upper, cd[c])
        for c in range(n_cand):
            b = cand_box[slot, p, c]
            if (b >= 0 and cand_prog[slot, p, c] > x_e
                    and cd[c] - e_rad - objects[b, 8] <= upper + 1e-9):
                ox = objects[b, 0] + t_s * objects[b, 2]
                oy = objects[b, 1] + t_s * objects[b, 3]
                dist[c] = box_distance(gx, gy, ec, es, e_hl, e_hw, ox, oy, objects[b, 4],
                                       objects[b, 5], objects[b, 6], objects[b, 7])
    for c in range(n_cand):
        r = cand_red[slot, p, c]
        if r >= 0 and cand_prog[slot, p, c] > x_e:
            lon_x, lon_y = e_hl * ec, e_hl * es
            lat_x, lat_y = -e_hw * es, e_hw * ec
            ego_ring[0, 0], ego_ring[0, 1] = gx + lon_x + lat_x, gy + lon_y + lat_y
            ego_ring[1, 0], ego_ring[1, 1] = gx - lon_x + lat_x, gy - lon_y + lat_y
            ego_ring[2, 0], ego_ring[2, 1] = gx - lon_x - lat_x, gy - lon_y - lat_y
            ego_ring[3, 0], ego_ring[3, 1] = gx + lon_x - lat_x, gy + lon_y - lat_y
            ego_ring[4, 0], ego_ring[4, 1] = ego_ring[0, 0], ego_ring[0, 1]
            dist[c] = polygon_distance(ego_ring, red_rings[red_start[r]:red_start[r + 1]])
    k = 0
    for c in range(1, n_cand):
        if dist[c] < dist[k]:
            k = c
    b = cand_box[slot, p, k]
    speed = objects[b, 9] * np.cos(objects[b, 10] - eh) if b >= 0 else 0.0
    return x_e + dist[k], b, speed


@njit
def _memo_slot(keys: npt.NDArray[np.uint64], paths: IntArray, stamp: IntArray, key: np.uint64,
               p: int, step: int) -> np.int64:
    """Slot of ``(p, key)`` in the open-addressing table of search step ``step``: where it
    is (``stamp == step``, same path and key) or the free slot to take (``stamp != step``)."""
    mask = np.uint64(keys.shape[0] - 1)
    h = (key ^ (np.uint64(p) * np.uint64(0x9E3779B97F4A7C15))) * np.uint64(0xFF51AFD7ED558CCD)
    s = np.int64((h ^ (h >> np.uint64(29))) & mask)
    while stamp[s] == step and (paths[s] != p or keys[s] != key):
        s = np.int64((np.uint64(s) + np.uint64(1)) & mask)
    return s


@njit
def rollout_idm(
    x: FloatArray, v: FloatArray, lx: FloatArray, lv: FloatArray, lr: FloatArray,
    t_first: int, t_last: int, search_slot: IntArray, sample_time: FloatArray,
    lat: IntArray, group_start: IntArray, idm: FloatArray, idm_consts: FloatArray,
    cand_box: IntArray, cand_red: IntArray, cand_prog: FloatArray, path_len: FloatArray,
    bundle: FloatArray, row_bundle: FloatArray, objects: FloatArray,
    red_rings: FloatArray, red_start: IntArray, ego_geom: FloatArray, leak: bool,
    reuse: bool,
) -> None:
    """Steps ``t_first..t_last`` of the IDM rollout with lead searches, in place.

    Args:
        x, v: ``(T + 1, N)`` IDM progress [m] and speed [m/s]; row ``t_first - 1`` is given.
        lx, lv, lr: ``(T + 1, N)`` lead progress, speed and rear length (``LeadIndex``).
        t_first, t_last: Steps to compute.
        search_slot: ``(T + 1,)`` candidate slot of a lead-search step, -1 elsewhere.
        sample_time: ``(T + 1,)`` forecast time [s] of each step.
        lat: ``(N,)`` path of each row (index into the candidate tables).
        group_start: ``(N,)`` first row of each row's path group (shared lead buffer).
        idm: ``(5, N)`` target speed, ``s0``, headway, ``a``, ``b`` per row.
        idm_consts: ``(dt, exponent, clamp_desired_gap, clamp_velocity, square)``; ``square``
            0 squares ``s* / s`` by a product (numpy's ``x ** 2``), otherwise it is the
            exponent given to ``pow`` (Python's ``float ** 2`` in the scalar reference; a
            runtime value, so the compiler cannot turn it into a product).
        cand_box: ``(S, P, C)`` object index of each candidate, -1 for red lights and padding.
        cand_red: ``(S, P, C)`` red-light index, -1 for objects and padding.
        cand_prog: ``(S, P, C)`` candidate progress on the path, -inf for padding.
        path_len: ``(P,)`` path lengths (the lead of a free road).
        bundle: ``(4, Q)`` progress, x, y, unwrapped heading of the paths laid end to end.
        row_bundle: ``(3, N)`` clip range and offset of each row in the bundle.
        objects: ``(K, 11)`` object table (:data:`BOX_COLUMNS`).
        red_rings: ``(Q_r, 2)`` red-light rings, closed, laid end to end.
        red_start: ``(R + 1,)`` first vertex of each ring.
        ego_geom: ``(rear axle to centre, half length, half width, bounding radius)``.
        leak: The reference's shared lead buffer (quirk ``lead_buffer_leak``).
        reuse: Rows of a path whose progress equals an earlier row's bit for bit take that
            row's search result instead of searching again (the search is a function of path
            and progress alone; the shared buffer is still applied row by row). A sweep's
            policies often coincide: 8505 rows have ~2,800 distinct progress histories.
    """
    n = x.shape[1]
    n_cand = cand_prog.shape[2]
    dt, delta_exp = idm_consts[0], idm_consts[1]
    clamp_gap, clamp_v = idm_consts[2] != 0.0, idm_consts[3] != 0.0
    square = idm_consts[4]
    e_hl = ego_geom[1]
    cd = np.empty(n_cand)
    dist = np.empty(n_cand)
    ego_ring = np.empty((5, 2))
    x_bits = x.view(np.uint64)
    size = 1
    while size < 2 * n:
        size *= 2
    memo_key = np.zeros(size if reuse else 1, np.uint64)
    memo_path = np.zeros(size if reuse else 1, np.intp)
    memo_row = np.zeros(size if reuse else 1, np.intp)
    memo_stamp = np.full(size if reuse else 1, -1, np.intp)
    found_x, found_v = np.empty(n), np.empty(n)
    found_b = np.empty(n, np.intp)
    for t in range(t_first, t_last + 1):
        slot = search_slot[t]
        if slot < 0:
            for j in range(n):
                lx[t, j], lv[t, j], lr[t, j] = lx[t - 1, j], lv[t - 1, j], lr[t - 1, j]
        else:
            t_s = sample_time[t]
            buf_v, buf_r = 0.0, 0.0
            for j in range(n):
                if j == 0 or not leak or group_start[j] == j:
                    buf_v, buf_r = 0.0, 0.0  # a fresh shared vector per path (per row w/o leak)
                p = lat[j]
                x_e = x[t - 1, j]
                seen = -1
                if reuse:
                    s = _memo_slot(memo_key, memo_path, memo_stamp, x_bits[t - 1, j], p, t)
                    if memo_stamp[s] == t:
                        seen = memo_row[s]
                    else:
                        memo_stamp[s], memo_key[s], memo_path[s] = t, x_bits[t - 1, j], p
                        memo_row[s] = j
                if seen >= 0:
                    found_x[j], found_b[j], found_v[j] = found_x[seen], found_b[seen], found_v[seen]
                else:
                    found_x[j], found_b[j], found_v[j] = _lead_search(
                        x_e, p, j, slot, t_s, cand_box, cand_red, cand_prog, path_len, bundle,
                        row_bundle, objects, red_rings, red_start, ego_geom, cd, dist, ego_ring)
                lx[t, j] = found_x[j]
                b = found_b[j]
                if b == _FREE_ROAD:
                    buf_r = e_hl
                    if not leak:
                        buf_v = 0.0
                else:
                    if b >= 0:
                        buf_v = found_v[j]
                    elif not leak:
                        buf_v = 0.0
                    if not leak:
                        buf_r = 0.0
                lv[t, j], lr[t, j] = buf_v, buf_r
        # IDM step (``idm_step``), the progress advancing with the old speed.
        for j in range(n):
            vj = v[t - 1, j]
            target, s0, headway, a_max, b_max = idm[0, j], idm[1, j], idm[2, j], idm[3, j], idm[4, j]
            s_star = s0 + vj * headway + vj * (vj - lv[t, j]) / (2.0 * np.sqrt(a_max * b_max))
            if clamp_gap:
                s_star = max(s_star, 0.0)
            gap = max(lx[t, j] - x[t - 1, j] - lr[t, j], s0)
            if target > 0:
                ratio = vj / target
            else:
                ratio = 1.0 if vj == 0 else math.inf
            free = ratio**delta_exp
            q = s_star / gap
            dv = a_max * (1.0 - free - (q * q if square == 0.0 else q**square))
            dv = min(max(dv, -b_max), a_max)
            new_v = vj + dt * dv
            if clamp_v:
                new_v = max(new_v, 0.0)
            x[t, j] = x[t - 1, j] + dt * vj
            v[t, j] = new_v
