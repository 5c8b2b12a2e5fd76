"""Driver of the compiled IDM update (:mod:`idm_step_kernel`'s two calls): keeps every agent's
entry rings in one table across updates (rewritten by the kernel's commit) and the kernels'
workspace, and does the rare work the kernels leave to Python: GEOS buffers where a corridor's
path bends, rings of entries made outside the pass, red stop lines, and the buffers of bent
footprint pieces when the pass stops for them (it resumes at that agent). Where a buffer has
holes the pass's state writes are rolled back and the numpy path runs.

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
from llm_assist.sim.agents.idm_broad_kernel import broad_phase, oriented_boxes
from llm_assist.sim.agents.idm_geometry import AgentShapes
from llm_assist.sim.agents.idm_kernel import NEW_CURVED, NEW_CURVED_BUILT
from llm_assist.sim.agents.idm_step_kernel import SAVED_COLUMNS, advance, prepare
from llm_assist.sim.agents.idm_store import BUFFER_SLACK, Occupancy, box_bounds, lines
from llm_assist.sim.config import IDMAgentsConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class PassResult:
    """What the compiled pass handed to the IDM, per active agent (``act`` order); views of the
    workspace, valid until the next update.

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


@dataclass(frozen=True, slots=True)
class Screened:
    """Where the compiled update stopped at its first checks (rows of ``act``): ``keep`` /
    ``gone`` the rows within range of the ego and beyond it (with their counts), ``need`` the
    agents whose route needs extending. Views of the workspace."""

    keep: BoolArray
    n_keep: int
    gone: BoolArray
    n_gone: int
    need: IntArray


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
        # The kernels' workspace, reused across updates.
        self.saved = np.zeros((len(SAVED_COLUMNS), n))
        self.new_kind = np.zeros(n, dtype=np.int64)
        self.new_quads = np.zeros((n, 2, 5, 2))
        self.lead_key = np.full(n, -1, dtype=np.int64)
        self.lead = np.zeros((n, 3))
        self.changed = np.zeros(n, dtype=bool)
        self.keep = np.zeros(n, dtype=bool)
        self.gone = np.zeros(n, dtype=bool)
        self.need = np.zeros(n, dtype=np.int64)
        self.params = np.array([config.min_gap_to_lead_agent_m, config.accel_max_mps2,
                                config.decel_max_mps2, config.headway_time_s,
                                config.acceleration_exponent, 0.0])  # tspan last
        self.last_broad_phase: tuple[BoolArray, FloatArray, FloatArray] | None = None
        self._no_xy = np.zeros((0, 2))
        self._no_curve = np.zeros(n, dtype=np.int64)
        self._no_stop = np.zeros(n, dtype=bool)
        self._rect_off = 5 * np.arange(n, dtype=np.int64)  # the straight corridors' table
        self._rect_cnt = np.full(n, 5, dtype=np.int64)
        self._no_stops = (np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                          np.zeros((0, 4)))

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
                           old_bbox, fixed, *s.store.bound_arrays(), s.store.suffix_bounds(), tspan,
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

    def _corridors(self, agents: IntArray, bounded: FloatArray, rect: FloatArray,
                   straight: BoolArray) -> tuple[FloatArray, IntArray, IntArray] | None:
        """Closed corridor rings of ``agents`` as a table (rows, first row and vertex count of
        each): the kernel's rectangles ``rect (m, 5, 2)``, GEOS buffers where the path ahead
        bends (``~straight``); None where a buffer has holes."""
        m = len(agents)
        cnt = np.full(m, 5, dtype=np.int64)
        off = 5 * np.arange(m, dtype=np.int64)
        radius = self.shapes.width[agents] / 2.0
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

    def _stops(self, n: int, stop_lines: dict[int, list[tuple[str, Any]]]
               ) -> tuple[BoolArray, tuple[FloatArray, IntArray, IntArray, FloatArray]] | None:
        """Rows with red stop lines and the stop lines' ring table (rings, vertex counts, rows,
        boxes); None where one has holes."""
        if not stop_lines:
            return self._no_stop[:n], self._no_stops
        items = [(r, sid, poly) for r in sorted(stop_lines) for sid, poly in stop_lines[r]]
        rings = _exterior([e[2] for e in items])
        if rings is None:
            return None
        has_stop = np.zeros(n, dtype=bool)
        has_stop[list(stop_lines)] = True
        polys = np.array([e[2] for e in items], dtype=object)
        return has_stop, (np.concatenate(rings), np.array([len(r) for r in rings], np.int64),
                          np.array([e[0] for e in items], np.int64),
                          np.asarray(shapely.bounds(polys)))

    def step(self, *, act: IntArray, occ: Occupancy, bounded: FloatArray, ego: FloatArray,
             ego_speed: float, ego_heading: float, ego_length: float, ego_width: float,
             objects: FloatArray, stop_lines: dict[int, list[tuple[str, Any]]], tspan: float,
             progress: FloatArray, velocity: FloatArray, pose: FloatArray, target: FloatArray,
             end_limit: FloatArray, start: FloatArray, end: FloatArray, stuck: BoolArray
             ) -> PassResult | Screened | None:
        """Update every agent of ``act``: target speeds, state arrays, footprint parameters and
        boxes in ``occ``, in place; the fixed entries are the ego (centre pose ``ego``) and the
        open-loop objects (states ``objects``). Returns :class:`Screened`, changing nothing,
        where an agent is out of range or needs a route extension (``IDMAgents.update``'s first
        checks), and None where a polygon has holes, with everything but the target speeds as
        it was (the numpy path then runs)."""
        n = len(act)
        s, store, cfg = self.shapes, self.shapes.store, self.config
        stops = self._stops(n, stop_lines)
        if stops is None:
            return None
        has_stop, (stop_xy, stop_cnt, stop_row, stop_bbox) = stops
        key, base, x, y, h, off, nv = store.bound_arrays()
        path, run, _, _ = store.kernel_arrays()
        (n_keep, n_gone, n_need, near, cover, fixed_corners, fixed_bbox, rows, rect, straight,
         n_bent, missing) = prepare(
            act, pose, ego, cfg.radius_m, cfg.minimum_path_length_m, stuck, self.keep, self.gone,
            self.need, progress, velocity, start, end, bounded, s.length, s.width, target,
            end_limit, occ.bbox, self.cnt, ego_length, ego_width, objects, has_stop, key, base,
            x, y, h, off, nv, store.suffix_bounds(), path, run, tspan, cfg.accel_max_mps2,
            cfg.headway_time_s, BUFFER_SLACK)
        if n_gone or n_need:
            return Screened(self.keep[:n], n_keep, self.gone[:n], n_gone, self.need[:n_need])
        self.last_broad_phase = (near, cover, fixed_bbox)  # (for tests)
        m = len(rows)
        corr = ((rect.reshape(-1, 2), self._rect_off[:m], self._rect_cnt[:m]) if not n_bent
                else self._corridors(act[rows], bounded[act[rows]], rect, straight))
        if corr is None or (missing and not self._entry_rings(occ, act)):
            return None
        self.params[5] = tspan
        curved, curved_off, curved_cnt = self._no_xy, self._no_curve, self._no_curve
        curved_parts: list[FloatArray] = []
        row = 0
        while True:
            row, stale, xy, e_off, e_cnt = advance(
                row, act, near, cover, self.xy, self.off, self.cnt, rows, *corr, fixed_corners,
                fixed_bbox, ego_speed, ego_heading, stop_xy, stop_cnt, stop_row, stop_bbox, path,
                run, key, base, x, y, h, off, nv, s.length, s.width, target, self.params,
                BUFFER_SLACK, progress, velocity, pose, self.saved, occ.start, occ.end, occ.bbox,
                occ.is_footprint, occ.pose, occ.version, store.version, self.new_kind,
                self.new_quads, curved, curved_off, curved_cnt, self.lead_key, self.lead,
                self.changed)
            if row >= n:
                break
            # Buffer the bends marked so far (the rows before ``row`` are this update's).
            bent = np.flatnonzero(self.new_kind[:row] == NEW_CURVED)
            pieces = [s.paths[int(act[i])].trim_piece(
                float(occ.start[act[i]]), float(occ.end[act[i]]), float(s.width[act[i]]) / 2.0)[1]
                for i in bent.tolist()]
            built = _exterior(shapely.buffer(lines(pieces), s.width[act[bent]] / 2.0,
                                             cap_style="flat"))
            if built is None:
                self._roll_back(act, progress, velocity, pose, occ)
                return None
            if not curved_parts:
                curved_parts = [self._no_xy] * n
            for i, ring in zip(bent.tolist(), built, strict=True):
                curved_parts[i] = ring
            self.new_kind[bent] = NEW_CURVED_BUILT
            curved_cnt = np.array([len(c) for c in curved_parts], dtype=np.int64)
            curved_off = np.concatenate([[0], np.cumsum(curved_cnt)[:-1]]).astype(np.int64)
            curved = np.concatenate(curved_parts)
        # Committed in the kernel but for the occupancy's lazy polygons and paths.
        self.xy, self.off, self.cnt = xy, e_off, e_cnt
        occ.part0[act] = None
        occ.part1[act] = None
        if stale:
            for k in act[self.changed[:n]].tolist():
                occ.paths[k] = s.paths[k]
        return PassResult(self.lead_key[:n], self.lead[:n])

    def _roll_back(self, act: IntArray, progress: FloatArray, velocity: FloatArray,
                   pose: FloatArray, occ: Occupancy) -> None:
        """The state of ``act`` as saved before the pass."""
        saved = self.saved[:, act]
        progress[act], velocity[act] = saved[0], saved[1]
        pose[act] = saved[2:5].T
        occ.start[act], occ.end[act] = saved[5], saved[6]
