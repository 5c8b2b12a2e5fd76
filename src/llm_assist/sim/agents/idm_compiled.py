"""Driver of the compiled IDM update (:mod:`idm_kernel`): keeps every agent's entry rings in one
table across updates (rewritten from the pass's output), adds the corridors (rectangles from
the kernel, GEOS buffers only where the path ahead bends), the fixed entries and stop lines, runs
the pass (buffering bent footprint pieces with GEOS when a later agent needs them) and keeps the
new footprint rings for the next update.

The numpy path (``IDMAgents._exact``, the waves) stays the reference; both give the same
trajectories (``tests/sim/test_idm_compiled.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.jit import compiled_enabled
from llm_assist.sim.agents.idm_broad_kernel import broad_phase, footprint_boxes, oriented_boxes
from llm_assist.sim.agents.idm_geometry import AgentShapes
from llm_assist.sim.agents.idm_kernel import (
    NEW_CURVED,
    NEW_CURVED_BUILT,
    corridor_rings,
    update_pass,
)
from llm_assist.sim.agents.idm_store import BUFFER_SLACK, Occupancy, box_bounds, lines
from llm_assist.sim.agents.idm_table_kernel import entry_table, pass_table
from llm_assist.sim.config import IDMAgentsConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class PassResult:
    """What the compiled pass handed to the IDM, per active agent (``act`` order).

    Attributes:
        lead_key: ``(n,)`` the lead's occupancy key: an agent row (< n), a fixed entry
            (n .. n + f - 1), a stop line (n + f + index into the stop lines), -1 on a free road.
        lead: ``(n, 3)`` lead distance [m], lead speed along the heading [m/s], rear length [m].
    """

    lead_key: IntArray
    lead: FloatArray


def _exterior(polys: Any) -> list[FloatArray] | None:
    """Exterior rings of shapely polygons, or None if one has holes or is not a polygon."""
    arr = np.asarray(polys, dtype=object)
    if not len(arr):
        return []
    if (np.any(shapely.get_type_id(arr) != 3)
            or np.any(shapely.get_num_interior_rings(arr) != 0)):
        return None
    xy, idx = shapely.get_coordinates(arr, return_index=True)
    cut = np.flatnonzero(np.diff(idx)) + 1
    return np.split(xy, cut)


def fixed_boxes(pose: FloatArray, length: FloatArray, width: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Corners ``(n, 4, 2)`` and bounding boxes ``(n, 4)`` of the fixed entries' boxes (centre
    poses ``(n, 3)``): compiled, or the numpy reference."""
    if compiled_enabled():
        corners, bbox = oriented_boxes(pose, length, width)
        return corners, bbox
    return box_corners(pose, length, width), box_bounds(pose, length, width)


class CompiledAgents:
    """The compiled update of :class:`~llm_assist.sim.agents.idm.IDMAgents` and the rings of
    every agent's current entry, kept from one update to the next as one table (``xy``, with
    ``off``/``cnt (agents, 2)`` for part 0 and part 1; ``cnt[k, 0] == 0``: to take from the
    occupancy's shapely polygons, ``cnt[k, 1] == 0``: no part 1)."""

    def __init__(self, n: int, shapes: AgentShapes, config: IDMAgentsConfig) -> None:
        self.xy = np.zeros((0, 2))
        self.off = np.zeros((n, 2), dtype=np.int64)
        self.cnt = np.zeros((n, 2), dtype=np.int64)
        self.shapes = shapes
        self.config = config

    def forget(self, agents: IntArray) -> None:
        """The entries of ``agents`` changed outside the compiled pass."""
        self.cnt[agents] = 0

    def near_entries(self, act: IntArray, progress: FloatArray, velocity: FloatArray,
                     start: FloatArray, end: FloatArray, old_bbox: FloatArray,
                     bounded: FloatArray, fixed: FloatArray, tspan: float
                     ) -> tuple[BoolArray, FloatArray]:
        """``AgentShapes.near_entries``, compiled (the same boxes)."""
        s = self.shapes
        return broad_phase(act, progress, velocity, start, end, bounded, s.length, s.width,
                           old_bbox, fixed, *s.store.bound_arrays(), tspan,
                           self.config.accel_max_mps2, self.config.headway_time_s, BUFFER_SLACK)

    def _entry_rings(self, occ: Occupancy, act: IntArray) -> bool:
        """Add the rings of the entries of ``act`` that have none to the table (False: a
        polygon has holes)."""
        missing = act[self.cnt[act, 0] == 0]
        if not len(missing):
            return True
        self.shapes.materialise(occ, missing)
        part0 = _exterior(occ.part0[missing])
        has1 = np.asarray(shapely.is_empty(occ.part1[missing]) == False)  # noqa: E712
        part1 = _exterior(occ.part1[missing][has1])
        if part0 is None or part1 is None:
            return False
        cnt0 = np.array([len(r) for r in part0], dtype=np.int64)
        cnt1 = np.array([len(r) for r in part1], dtype=np.int64)
        base = len(self.xy)
        self.off[missing, 0] = base + np.cumsum(cnt0) - cnt0
        self.cnt[missing, 0] = cnt0
        base += int(cnt0.sum())
        with1 = missing[has1]
        self.off[with1, 1] = base + np.cumsum(cnt1) - cnt1
        self.cnt[missing, 1] = 0
        self.cnt[with1, 1] = cnt1
        self.xy = np.concatenate([self.xy, *part0, *part1])
        return True

    def _corridors(self, agents: IntArray, bounded: FloatArray) -> tuple[FloatArray, IntArray,
                                                                         IntArray] | None:
        """Closed corridor rings of ``agents`` as a table (rows, first row and vertex count of
        each): rectangles from the kernel, GEOS buffers where the path ahead bends."""
        m = len(agents)
        rect = np.empty((m, 5, 2))
        radius = self.shapes.width[agents] / 2.0
        path, run, path_off, path_n = self.shapes.store.kernel_arrays()
        straight = corridor_rings(path, run, path_off, path_n, agents, bounded, radius, rect)
        cnt = np.full(m, 5, dtype=np.int64)
        off = 5 * np.arange(m, dtype=np.int64)
        if straight.all():
            return rect.reshape(-1, 2), off, cnt
        bent = np.flatnonzero(~straight)
        pieces = [self.shapes.paths[int(agents[i])].to_go_piece(float(bounded[i]),
                                                                float(radius[i]))[1]
                  for i in bent.tolist()]
        built = _exterior(shapely.buffer(lines(pieces), radius[bent], cap_style="flat"))
        if built is None:
            return None
        cnt[bent] = [len(r) for r in built]
        off[bent] = 5 * m + np.cumsum(cnt[bent]) - cnt[bent]
        return np.concatenate([rect.reshape(-1, 2), *built]), off, cnt

    def run(self, *, act: IntArray, near: BoolArray, cover: FloatArray, interacting: BoolArray,
            occ: Occupancy, bounded: FloatArray, fixed_corners: FloatArray, fixed_bbox: FloatArray,
            fixed_moving: BoolArray, fixed_speed: FloatArray, fixed_heading: FloatArray,
            stop_lines: dict[int, list[tuple[str, Any]]], tspan: float, progress: FloatArray,
            velocity: FloatArray, pose: FloatArray, length: FloatArray, width: FloatArray,
            target: FloatArray) -> PassResult | None:
        """Update every agent of ``act`` (state arrays in place, footprint parameters in
        ``occ``), or return None, changing nothing, where a polygon has holes (the numpy path
        then runs)."""
        n = len(act)
        rows = np.flatnonzero(interacting)
        corr = self._corridors(act[rows], bounded[act[rows]])
        stop_items = [(r, sid, poly) for r in sorted(stop_lines) for sid, poly in stop_lines[r]]
        stops = _exterior([e[2] for e in stop_items])
        if not self._entry_rings(occ, act) or corr is None or stops is None:
            return None
        # The ring table: every agent's entry (ids 2k, 2k + 1), the corridors, the fixed
        # entries' boxes, the stop lines.
        corr_xy, corr_off, corr_cnt = corr
        stop_cnt = np.array([len(r) for r in stops], dtype=np.int64)
        ring_xy, off, cnt, old_ring, corridor, fixed_ring, stop_ring = pass_table(
            self.xy, self.off, self.cnt, act, rows, corr_xy, corr_off, corr_cnt, fixed_corners,
            np.concatenate(stops) if stops else np.zeros((0, 2)), stop_cnt)
        stop_row = np.array([e[0] for e in stop_items], dtype=np.int64)
        stop_bbox = (np.asarray(shapely.bounds(np.array([e[2] for e in stop_items], dtype=object)))
                     if stop_items else np.zeros((0, 4)))

        cfg = self.config
        params = np.array([cfg.min_gap_to_lead_agent_m, cfg.accel_max_mps2, cfg.decel_max_mps2,
                           cfg.headway_time_s, cfg.acceleration_exponent, tspan])
        path, run, path_off, path_n = self.shapes.store.kernel_arrays()
        new_progress, new_velocity, new_pose = progress.copy(), velocity.copy(), pose.copy()
        fp_start, fp_end = occ.start.copy(), occ.end.copy()
        new_kind = np.zeros(n, dtype=np.int64)
        new_quads = np.zeros((n, 2, 5, 2))
        curved_parts: list[FloatArray] = [np.zeros((0, 2))] * n
        curved, curved_off, curved_cnt = np.zeros((0, 2)), np.zeros(n, np.int64), np.zeros(n, np.int64)
        lead_key = np.full(n, -1, dtype=np.int64)
        lead = np.zeros((n, 3))
        row = 0
        while True:
            row = update_pass(row, act, near, cover, occ.bbox, old_ring, ring_xy, off, cnt,
                              corridor, fixed_ring, fixed_bbox, fixed_moving, fixed_speed,
                              fixed_heading, stop_row, stop_ring, stop_bbox, path, run, path_off,
                              path_n, length, width, target, velocity, pose[:, 2].copy(), params,
                              new_progress, new_velocity, new_pose, fp_start, fp_end, new_kind,
                              new_quads, curved, curved_off, curved_cnt, lead_key, lead)
            if row >= n:
                break
            bent = np.flatnonzero(new_kind == NEW_CURVED)
            pieces = [self.shapes.paths[int(act[i])].trim_piece(
                float(fp_start[act[i]]), float(fp_end[act[i]]), float(width[act[i]]) / 2.0)[1]
                for i in bent.tolist()]
            built = _exterior(shapely.buffer(lines(pieces), width[act[bent]] / 2.0,
                                             cap_style="flat"))
            if built is None:
                return None
            for i, ring in zip(bent.tolist(), built, strict=True):
                curved_parts[i] = ring
            new_kind[bent] = NEW_CURVED_BUILT
            curved_cnt = np.array([len(c) for c in curved_parts], dtype=np.int64)
            curved_off = np.concatenate([[0], np.cumsum(curved_cnt)[:-1]]).astype(np.int64)
            curved = np.concatenate(curved_parts)

        # Commit: state, footprint parameters, and the rings for the next update (the new
        # rectangles and boxes, then the buffered bends; bends not buffered yet are built from
        # the occupancy when needed).
        progress[:], velocity[:], pose[:] = new_progress, new_velocity, new_pose
        occ.start[act], occ.end[act] = fp_start[act], fp_end[act]
        occ.is_footprint[act] = True
        occ.pose[act] = pose[act]
        occ.version[act] = self.shapes.store.version[act]
        occ.part0[act] = None
        occ.part1[act] = None
        paths = self.shapes.paths
        for k in act.tolist():
            occ.paths[k] = paths[k]
        self.xy, self.off, self.cnt = entry_table(len(self.cnt), act, new_kind, new_quads, curved,
                                                  curved_off, curved_cnt)
        footprint_boxes(act, occ.start, occ.end, pose, self.shapes.length, self.shapes.width,
                        *self.shapes.store.bound_arrays(), BUFFER_SLACK, occ.bbox)
        return PassResult(lead_key, lead)
