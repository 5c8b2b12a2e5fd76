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

__all__ = ["box_hits"]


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
