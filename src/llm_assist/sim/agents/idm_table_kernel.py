"""The compiled agent update's ring tables, compiled: the table one pass reads (every agent's
entry, the corridors, the fixed entries' boxes, the stop lines) and the entry table the next
update starts from (the pass's new rectangles and boxes, then the buffered bends). Pure copies:
the rings are the inputs' values.

Ring tables: ``xy (m, 2)`` rings back to back, ``off``/``cnt`` each ring's first row and vertex
count. Entry tables index by agent: ``off``/``cnt (agents, 2)`` for part 0 and part 1
(``cnt[k, 0] == 0``: no rings yet, ``cnt[k, 1] == 0``: no part 1).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.sim.agents.idm_kernel import NEW_CURVED_BUILT, NEW_RECT

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

__all__ = ["entry_table", "pass_table"]

@njit
def pass_table(entry_xy: FloatArray, entry_off: IntArray, entry_cnt: IntArray, act: IntArray,
               rows: IntArray, corr_xy: FloatArray, corr_off: IntArray, corr_cnt: IntArray,
               fixed_corners: FloatArray, stop_xy: FloatArray, stop_cnt: IntArray
               ) -> tuple[FloatArray, IntArray, IntArray, IntArray, IntArray, IntArray, IntArray]:
    """The ring table of one pass: ring ids ``2k`` / ``2k + 1`` for agent ``k``'s entry, then
    the corridors of ``act[rows]``, the fixed boxes ``(f, 4, 2)`` (closed here), the stop lines.
    Returns the table (xy, off, cnt) and the ids: ``old_ring (n, 2)`` (-1: no part 1),
    ``corridor (n,)`` (-1: none), ``fixed_ring (f,)``, ``stop_ring (q,)``."""
    n_agents, n, m = entry_off.shape[0], act.shape[0], rows.shape[0]
    f, q = fixed_corners.shape[0], stop_cnt.shape[0]
    e_rows, c_rows, s_rows = entry_xy.shape[0], corr_xy.shape[0], stop_xy.shape[0]
    xy = np.empty((e_rows + c_rows + 5 * f + s_rows, 2))
    off = np.empty(2 * n_agents + m + f + q, dtype=np.int64)
    cnt = np.empty(2 * n_agents + m + f + q, dtype=np.int64)
    xy[:e_rows] = entry_xy
    for k in range(n_agents):
        for part in range(2):
            off[2 * k + part], cnt[2 * k + part] = entry_off[k, part], entry_cnt[k, part]
    base, ring = e_rows, 2 * n_agents
    xy[base:base + c_rows] = corr_xy
    for i in range(m):
        off[ring + i], cnt[ring + i] = base + corr_off[i], corr_cnt[i]
    base, ring = base + c_rows, ring + m
    for i in range(f):
        first = base + 5 * i
        for v in range(4):
            xy[first + v, 0], xy[first + v, 1] = fixed_corners[i, v, 0], fixed_corners[i, v, 1]
        xy[first + 4, 0], xy[first + 4, 1] = fixed_corners[i, 0, 0], fixed_corners[i, 0, 1]
        off[ring + i], cnt[ring + i] = first, 5
    base, ring = base + 5 * f, ring + f
    xy[base:base + s_rows] = stop_xy
    for i in range(q):
        off[ring + i], cnt[ring + i] = base, stop_cnt[i]
        base += stop_cnt[i]
    old_ring = np.empty((n, 2), dtype=np.int64)
    for r in range(n):
        k = act[r]
        old_ring[r, 0] = 2 * k
        old_ring[r, 1] = 2 * k + 1 if entry_cnt[k, 1] > 0 else -1
    corridor = np.full(n, -1, dtype=np.int64)
    for i in range(m):
        corridor[rows[i]] = 2 * n_agents + i
    fixed_ring = 2 * n_agents + m + np.arange(f)
    stop_ring = 2 * n_agents + m + f + np.arange(q)
    return xy, off, cnt, old_ring, corridor, fixed_ring, stop_ring


@njit
def entry_table(n_agents: int, act: IntArray, new_kind: IntArray, new_quads: FloatArray,
                curved: FloatArray, curved_off: IntArray, curved_cnt: IntArray
                ) -> tuple[FloatArray, IntArray, IntArray]:
    """The entry table after a pass: each agent of ``act`` (row ``r``) gets its new piece (the
    rectangle ``new_quads[r, 0]`` or its buffered bend in ``curved``; a bend not buffered yet:
    none) and its box ``new_quads[r, 1]``; other agents none."""
    n = act.shape[0]
    quads = new_quads.shape[0] * 10
    xy = np.empty((quads + curved.shape[0], 2))
    xy[:quads] = new_quads.reshape(quads, 2)
    xy[quads:] = curved
    off = np.zeros((n_agents, 2), dtype=np.int64)
    cnt = np.zeros((n_agents, 2), dtype=np.int64)
    for r in range(n):
        k = act[r]
        if new_kind[r] == NEW_RECT:
            off[k, 0], cnt[k, 0] = 10 * r, 5
        elif new_kind[r] == NEW_CURVED_BUILT:
            off[k, 0], cnt[k, 0] = quads + curved_off[r], curved_cnt[r]
        off[k, 1], cnt[k, 1] = 10 * r + 5, 5
    return xy, off, cnt
