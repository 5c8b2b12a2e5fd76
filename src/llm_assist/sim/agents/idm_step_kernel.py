"""One compiled update of the reactive IDM agents in two kernel calls, so that the steady state
runs almost no Python: :func:`prepare` (target speeds, the fixed entries' boxes, the broad phase,
the corridor rectangles) and :func:`advance` (the pass's ring table, the sequential pass with the
agents' state written in place, then the commit: footprint parameters, the entry table for the
next update and the footprints' boxes). The driver (``idm_compiled``) steps in between only for
rare work: GEOS buffers of bent corridors and footprints, entries without rings, stop lines.

The arithmetic is the kernels' it calls (``idm_broad_kernel``, ``idm_kernel``,
``idm_table_kernel``); this module only copies values between them.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit
from llm_assist.sim.agents.idm_broad_kernel import broad_phase, footprint_boxes, oriented_boxes
from llm_assist.sim.agents.idm_kernel import corridor_rings, update_pass
from llm_assist.sim.agents.idm_table_kernel import entry_table, pass_table

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["SAVED_COLUMNS", "advance", "prepare"]

SAVED_COLUMNS = ("progress", "velocity", "x", "y", "heading", "fp_start", "fp_end")
"""Rows of the ``(7, agents)`` copy of the state before an update (the pass reads the old
velocity and heading of agents not yet updated; the driver rolls back from it)."""


@njit
def prepare(act: IntArray, pose: FloatArray, ego: FloatArray, radius: float, min_length: float,
            stuck: BoolArray, keep: BoolArray, gone: BoolArray, need: IntArray,
            progress: FloatArray, velocity: FloatArray, start: FloatArray, end: FloatArray,
            bounded: FloatArray, length: FloatArray, width: FloatArray, target: FloatArray,
            end_limit: FloatArray, old_bbox: FloatArray, entry_cnt: IntArray, ego_length: float,
            ego_width: float, objects: FloatArray, has_stop: BoolArray, key: FloatArray,
            base: FloatArray, x: FloatArray, y: FloatArray, h: FloatArray, off: IntArray,
            nv: IntArray, suffix: FloatArray, path: FloatArray, run: IntArray, tspan: float,
            accel_max: float, headway: float, slack: float
            ) -> tuple[int, int, int, BoolArray, FloatArray, FloatArray, FloatArray, IntArray,
                       FloatArray, BoolArray, int, int]:
    """``IDMAgents.update``'s first checks, then (where no agent leaves and none needs a route)
    the target speeds of ``act`` (the last route segment's limit where it has one, in place),
    the fixed entries' boxes (the ego's centre pose ``ego (3,)``, then the open-loop objects'
    states ``(f - 1, 7)``), the broad phase, the interacting rows (candidates or a stop line)
    and their corridor rectangles.

    The checks: ``keep``/``gone (n,)`` the rows within ``radius`` of the ego centre and beyond
    it, ``need`` the agents within whose route needs extending (less than ``min_length`` +
    headway at the target speed left, not stuck), written into the workspace; their counts
    come first. Where one is not zero, the rest is empty (the caller retires, extends and
    calls again).

    Then ``near``, ``cover`` (``broad_phase``), the fixed entries' corners ``(f, 4, 2)`` and
    boxes ``(f, 4)``, ``rows`` (interacting rows of ``act``), their closed corridor rectangles
    ``(m, 5, 2)``, straight mask and number of bent ones (``corridor_rings``; those need GEOS
    buffers), and the number of agents of ``act`` whose entry has no rings in the entry table.
    """
    n = act.shape[0]
    n_keep = n_gone = n_need = 0
    for r in range(n):
        k = act[r]
        d = math.hypot(pose[k, 0] - ego[0], pose[k, 1] - ego[1])
        keep[r], gone[r] = d <= radius, d > radius
        n_keep += keep[r]
        n_gone += gone[r]
        if keep[r] and end[k] - progress[k] < min_length + target[k] * headway and not stuck[k]:
            need[n_need] = k
            n_need += 1
    if n_gone or n_need:
        return (n_keep, n_gone, n_need, np.zeros((0, 0), dtype=np.bool_), np.zeros((0, 4)),
                np.zeros((0, 4, 2)), np.zeros((0, 4)), np.zeros(0, dtype=np.int64),
                np.zeros((0, 5, 2)), np.zeros(0, dtype=np.bool_), 0, 0)
    for r in range(n):
        k = act[r]
        if end_limit[k] > 0.0:
            target[k] = end_limit[k]
    f = objects.shape[0] + 1
    fixed_pose = np.empty((f, 3))
    fixed_len = np.empty(f)
    fixed_wid = np.empty(f)
    fixed_pose[0, 0], fixed_pose[0, 1], fixed_pose[0, 2] = ego[0], ego[1], ego[2]
    fixed_len[0], fixed_wid[0] = ego_length, ego_width
    for i in range(1, f):
        fixed_pose[i, 0], fixed_pose[i, 1] = objects[i - 1, 0], objects[i - 1, 1]
        fixed_pose[i, 2] = objects[i - 1, 2]
        fixed_len[i], fixed_wid[i] = objects[i - 1, 3], objects[i - 1, 4]
    fixed_corners, fixed_bbox = oriented_boxes(fixed_pose, fixed_len, fixed_wid)
    near, cover = broad_phase(act, progress, velocity, start, end, bounded, length, width,
                              old_bbox, fixed_bbox, key, base, x, y, h, off, nv, suffix, tspan,
                              accel_max, headway, slack)
    m = 0
    interacting = np.zeros(n, dtype=np.bool_)
    for r in range(n):
        interacting[r] = has_stop[r] or near[r].any()
        m += interacting[r]
    rows = np.empty(m, dtype=np.int64)
    agents = np.empty(m, dtype=np.int64)
    m = 0
    for r in range(n):
        if interacting[r]:
            rows[m], agents[m] = r, act[r]
            m += 1
    rect = np.empty((m, 5, 2))
    straight = corridor_rings(path, run, off, nv, agents, bounded[agents], width[agents] / 2.0,
                              rect)
    bent = m - straight.sum()
    missing = 0
    for r in range(n):
        missing += entry_cnt[act[r], 0] == 0
    return (n_keep, n_gone, n_need, near, cover, fixed_corners, fixed_bbox, rows, rect, straight,
            bent, missing)


@njit
def advance(first_row: int, act: IntArray, near: BoolArray, cover: FloatArray,
            entry_xy: FloatArray, entry_off: IntArray, entry_cnt: IntArray, rows: IntArray,
            corr_xy: FloatArray, corr_off: IntArray, corr_cnt: IntArray,
            fixed_corners: FloatArray, fixed_bbox: FloatArray, ego_speed: float,
            ego_heading: float, stop_xy: FloatArray, stop_cnt: IntArray, stop_row: IntArray,
            stop_bbox: FloatArray, path: FloatArray, run: IntArray, key: FloatArray,
            base: FloatArray, x: FloatArray, y: FloatArray, h: FloatArray, off: IntArray,
            nv: IntArray, length: FloatArray, width: FloatArray, target: FloatArray,
            params: FloatArray, slack: float, progress: FloatArray, velocity: FloatArray,
            pose: FloatArray, saved: FloatArray, fp_start: FloatArray, fp_end: FloatArray,
            bbox: FloatArray, is_footprint: BoolArray, occ_pose: FloatArray,
            occ_version: IntArray, version: IntArray, new_kind: IntArray, new_quads: FloatArray,
            curved: FloatArray, curved_off: IntArray, curved_cnt: IntArray, lead_key: IntArray,
            lead: FloatArray, changed: BoolArray
            ) -> tuple[int, int, FloatArray, IntArray, IntArray]:
    """The pass from ``first_row`` (0: a new update; the state is saved first) and, once every
    agent is done, the commit.

    The state (``progress``, ``velocity``, ``pose``; the occupancy's ``fp_start``/``fp_end``)
    is written in place as the pass goes; ``saved (7, agents)`` holds it from before the update
    (``SAVED_COLUMNS``). Returns ``(row, changed count, entry table)``: ``row < len(act)`` where
    the pass needs the bends marked in ``new_kind`` buffered (call again from there with them in
    ``curved*``); else ``len(act)`` after the commit (``bbox``, ``is_footprint``, ``occ_pose``,
    ``occ_version`` updated; ``changed[r]``: the occupancy's path of ``act[r]`` is stale) and the
    new entry table. ``new_kind``, ``new_quads``, ``lead_key``, ``lead``: ``update_pass``'s, by
    row (workspace reused across updates: only rows below the returned one are this update's).
    """
    n, f = act.shape[0], fixed_corners.shape[0]
    if first_row == 0:
        for r in range(n):
            k = act[r]
            saved[0, k], saved[1, k] = progress[k], velocity[k]
            saved[2, k], saved[3, k], saved[4, k] = pose[k, 0], pose[k, 1], pose[k, 2]
            saved[5, k], saved[6, k] = fp_start[k], fp_end[k]
    ring_xy, ring_off, ring_cnt, old_ring, corridor, fixed_ring, stop_ring = pass_table(
        entry_xy, entry_off, entry_cnt, act, rows, corr_xy, corr_off, corr_cnt, fixed_corners,
        stop_xy, stop_cnt)
    fixed_moving = np.zeros(f, dtype=np.bool_)
    fixed_speed = np.zeros(f)
    fixed_heading = np.zeros(f)
    fixed_moving[0], fixed_speed[0], fixed_heading[0] = True, ego_speed, ego_heading
    row = update_pass(first_row, act, near, cover, bbox, old_ring, ring_xy, ring_off, ring_cnt,
                      corridor, fixed_ring, fixed_bbox, fixed_moving, fixed_speed, fixed_heading,
                      stop_row, stop_ring, stop_bbox, path, run, off, nv, length, width, target,
                      saved[1], saved[4], params, progress, velocity, pose, fp_start, fp_end,
                      new_kind, new_quads, curved, curved_off, curved_cnt, lead_key, lead)
    if row < n:
        return row, 0, entry_xy[:0], entry_off[:0], entry_cnt[:0]
    stale = 0
    for r in range(n):
        k = act[r]
        changed[r] = not is_footprint[k] or occ_version[k] != version[k]
        stale += changed[r]
        is_footprint[k] = True
        occ_pose[k, 0], occ_pose[k, 1], occ_pose[k, 2] = pose[k, 0], pose[k, 1], pose[k, 2]
        occ_version[k] = version[k]
    xy, e_off, e_cnt = entry_table(entry_off.shape[0], act, new_kind, new_quads[:n], curved,
                                   curved_off, curved_cnt)
    footprint_boxes(act, fp_start, fp_end, pose, length, width, key, base, x, y, h, off, nv,
                    slack, bbox)
    return n, stale, xy, e_off, e_cnt
