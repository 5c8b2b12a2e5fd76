"""Driver of the compiled IDM update (:mod:`idm_kernel`): packs the polygons of one update into a
ring table, runs the pass (buffering bent footprint pieces with GEOS when a later agent needs
them) and keeps each agent's new footprint rings for the next update.

The numpy path (``IDMAgents._exact``, the waves) stays the reference; both give the same
trajectories (``tests/sim/test_idm_compiled.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.sim.agents.idm_geometry import AgentShapes
from llm_assist.sim.agents.idm_kernel import NEW_CURVED, NEW_CURVED_BUILT, NEW_RECT, update_pass
from llm_assist.sim.agents.idm_store import Occupancy, lines
from llm_assist.sim.config import IDMAgentsConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

Rings = tuple[FloatArray, FloatArray | None]
"""An entry's closed rings: part 0 (the box, or the footprint's path piece) and part 1 (the
footprint's box, None for a box entry)."""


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


class CompiledAgents:
    """The compiled update of :class:`~llm_assist.sim.agents.idm.IDMAgents` and the rings of
    every agent's current entry (None: to take from the occupancy's shapely polygons)."""

    def __init__(self, n: int, shapes: AgentShapes, config: IDMAgentsConfig) -> None:
        self.rings: list[Rings | None] = [None] * n
        self.shapes = shapes
        self.config = config

    def forget(self, agents: IntArray) -> None:
        """The entries of ``agents`` changed outside the compiled pass."""
        for k in agents.tolist():
            self.rings[k] = None

    def _entry_rings(self, occ: Occupancy, act: IntArray) -> list[Rings] | None:
        missing = np.array([k for k in act.tolist() if self.rings[k] is None], dtype=np.int64)
        if len(missing):
            self.shapes.materialise(occ, missing)
            part0 = _exterior(occ.part0[missing])
            has1 = np.asarray(shapely.is_empty(occ.part1[missing]) == False)  # noqa: E712
            part1 = _exterior(occ.part1[missing][has1])
            if part0 is None or part1 is None:
                return None
            it = iter(part1)
            for k, r0, h1 in zip(missing.tolist(), part0, has1.tolist(), strict=True):
                self.rings[k] = (r0, next(it) if h1 else None)
        out: list[Rings] = []
        for k in act.tolist():
            rings = self.rings[k]
            assert rings is not None
            out.append(rings)
        return out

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
        old = self._entry_rings(occ, act)
        rows = np.flatnonzero(interacting)
        corr = _exterior(self.shapes.corridors(act[rows], bounded[act[rows]])) if len(rows) else []
        stop_items = [(r, sid, poly) for r in sorted(stop_lines) for sid, poly in stop_lines[r]]
        stops = _exterior([e[2] for e in stop_items])
        if old is None or corr is None or stops is None:
            return None
        closed = np.concatenate([fixed_corners, fixed_corners[:, :1]], axis=1)
        table: list[FloatArray] = []
        old_ring = np.full((n, 2), -1, dtype=np.int64)
        for r, (r0, r1) in enumerate(old):
            old_ring[r, 0] = len(table)
            table.append(r0)
            if r1 is not None:
                old_ring[r, 1] = len(table)
                table.append(r1)
        corridor = np.full(n, -1, dtype=np.int64)
        corridor[rows] = len(table) + np.arange(len(rows))
        table += corr
        fixed_ring = len(table) + np.arange(len(closed), dtype=np.int64)
        table += list(closed)
        stop_ring = len(table) + np.arange(len(stops), dtype=np.int64)
        table += stops
        cnt = np.array([len(t) for t in table], dtype=np.int64)
        off = np.concatenate([[0], np.cumsum(cnt)[:-1]]).astype(np.int64)
        ring_xy = np.concatenate(table) if table else np.zeros((0, 2))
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

        # Commit: state, footprint parameters, and the rings for the next update.
        progress[:], velocity[:], pose[:] = new_progress, new_velocity, new_pose
        occ.start[act], occ.end[act] = fp_start[act], fp_end[act]
        occ.is_footprint[act] = True
        occ.pose[act] = pose[act]
        occ.version[act] = self.shapes.store.version[act]
        occ.part0[act] = None
        occ.part1[act] = None
        for r, k in enumerate(act.tolist()):
            occ.paths[k] = self.shapes.paths[k]
            kind = new_kind[r]
            piece = new_quads[r, 0].copy() if kind == NEW_RECT else curved_parts[r]
            self.rings[k] = (piece, new_quads[r, 1].copy()) if kind != NEW_CURVED else None
        return PassResult(lead_key, lead)
