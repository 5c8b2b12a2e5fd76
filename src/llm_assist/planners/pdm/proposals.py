"""Proposal generation of PDM-Closed (reference ``proposal/pdm_generator.py``): lateral paths x IDM policies, rolled out with a
leading-agent search along each path.

Proposal ``j`` follows path ``lateral_idx[j]`` (0 = centerline, then one per offset) with policy
``longitudinal_idx[j]``; ``j = lateral_idx * L + longitudinal_idx``, which decides argmax ties.
The rollout integrates the IDM progress along the path and maps it to poses; it is vectorised
over all proposals, with one Python iteration per time step.

Leading agents (reference ``proposal/pdm_generator.py``, leading-agent search) are searched every ``leading_agent_update_rate`` steps inside a
corridor per path (:mod:`~llm_assist.planners.pdm.corridor_leads`): the path ahead of the ego for 8 s at the highest target speed, buffered by half
the ego width with square caps. For each proposal the nearest object (box distance from the ego
footprint at ``t - 1``) whose projection lies ahead is the lead. The reference's shared lead
buffer (quirks 1-3) is reproduced behind :class:`~llm_assist.planners.pdm.config.PDMQuirks` flags.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.jit import compiled_enabled
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm import kernels
from llm_assist.planners.pdm.boxes import (
    OrientedBoxes,
    box_corners_from_rear_axle,
    box_distance_scalar,
)
from llm_assist.planners.pdm.config import IDMConfig, PDMQuirks, SamplingConfig
from llm_assist.planners.pdm.corridor_leads import CorridorLeads
from llm_assist.planners.pdm.idm import IDMPolicySet, idm_step, idm_step_scalar
from llm_assist.planners.pdm.kernels.rollout import extend_compiled, rollout_compiled
from llm_assist.planners.pdm.kernels.scorer import distinct_rows
from llm_assist.planners.pdm.observation import Forecast
from llm_assist.planners.pdm.paths import MIN_PROGRESS_M, PDMPath

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["LeadIndex", "ProposalGenerator", "ProposalSet", "Rollout", "StateIDMIndex"]


class StateIDMIndex(IntEnum):
    """Columns of the IDM state ``(..., 2)``."""

    PROGRESS = 0  # m along the path
    VELOCITY = 1  # m/s


class LeadIndex(IntEnum):
    """Columns of the leading-agent state ``(..., 3)``."""

    PROGRESS = 0  # m along the path
    VELOCITY = 1  # m/s along the ego heading
    LENGTH_REAR = 2  # m subtracted from the gap


@dataclass(frozen=True, eq=False)
class ProposalSet:
    """The proposals of one step: paths x policies.

    Attributes:
        paths: Lateral paths, the centerline first.
        offsets_m: ``(P,)`` lateral offset of each path (0 for the centerline).
        policies: ``L`` longitudinal IDM policies.
        lateral_idx: ``(N,)`` path of each proposal.
        longitudinal_idx: ``(N,)`` policy of each proposal.
    """

    paths: tuple[PDMPath, ...]
    offsets_m: FloatArray
    policies: IDMPolicySet
    lateral_idx: IntArray = field(init=False)
    longitudinal_idx: IntArray = field(init=False)

    def __post_init__(self) -> None:
        if len(self.paths) != len(self.offsets_m) or not self.paths:
            raise ValueError("ProposalSet needs one offset per path and at least one path")
        n_l = len(self.policies)
        object.__setattr__(self, "lateral_idx", np.repeat(np.arange(len(self.paths)), n_l))
        object.__setattr__(self, "longitudinal_idx", np.tile(np.arange(n_l), len(self.paths)))

    @staticmethod
    def build(centerline: PDMPath, offsets_m: Sequence[float], policies: IDMPolicySet
              ) -> ProposalSet:
        """Centerline plus one parallel path per offset (order kept)."""
        paths = (centerline, *(centerline.offset(float(o)) for o in offsets_m))
        return ProposalSet(paths, np.array([0.0, *offsets_m], np.float64), policies)

    def __len__(self) -> int:
        return len(self.lateral_idx)

    @property
    def centerline(self) -> PDMPath:
        """Path 0."""
        return self.paths[0]


@dataclass(frozen=True, eq=False)
class Rollout:
    """IDM rollout of every proposal along its path.

    Attributes:
        poses: ``(N, T + 1, 3)`` rear-axle reference poses (the path at the IDM progress).
        target_velocities: ``(N,)`` free-road speeds.
        num_steps: Steps filled (the proposal horizon; the best proposal is extended later).
        steps: ``(5, num_steps + 1, N)`` progress, speed and the lead's progress, speed and
            rear length of the filled steps, time-major (:attr:`idm` and :attr:`lead` lay them
            out per proposal when asked: a sweep's 8505 proposals need only the poses).
    """

    poses: FloatArray
    target_velocities: FloatArray
    num_steps: int
    steps: FloatArray

    @property
    def idm(self) -> FloatArray:
        """``(N, T + 1, 2)`` progress and speed (``StateIDMIndex``), zero after ``num_steps``."""
        return self._per_proposal(0, 2)

    @property
    def lead(self) -> FloatArray:
        """``(N, T + 1, 3)`` leading-agent states used at each step (``LeadIndex``), zero after
        ``num_steps``."""
        return self._per_proposal(2, 5)

    def _per_proposal(self, start: int, stop: int) -> FloatArray:
        out = np.zeros((*self.poses.shape[:2], stop - start))
        out[:, : self.num_steps + 1] = self.steps[start:stop].transpose(2, 1, 0)
        return out


SCALAR_LEAD_ROWS = 4
"""Up to this many proposals the lead search runs in plain floats (numpy above; measured
break-even: plain floats cost ~50 us per proposal, numpy ~0.4 ms per step)."""

_FREE, _BOX, _RED = 0, 1, 2  # lead kinds of the scalar search


class ProposalGenerator:
    """Rolls out a proposal set for one planning step (reference ``proposal/pdm_generator.py``, ``proposal/pdm_generator.py``, leading-agent search, ``proposal/pdm_generator.py: generate_trajectory``).

    State is kept time-major (``(T + 1, N)`` per quantity) so that every step reads and writes
    contiguous rows.
    """

    def __init__(
        self,
        proposals: ProposalSet,
        ego_state: FloatArray,
        forecast: Forecast,
        ignored: set[str] | frozenset[str],
        speed_limit_mps: float | None,
        vehicle: VehicleParameters,
        sampling: SamplingConfig,
        idm_cfg: IDMConfig,
        quirks: PDMQuirks,
    ) -> None:
        """Set up the step.

        Args:
            proposals: Paths and policies.
            ego_state: Current ego state ``(11,)`` (``EgoIndex``).
            forecast: Objects and red lights.
            ignored: Tokens that cannot be leads (collided ids).
            speed_limit_mps: Starting lane's limit (None: fallback speeds).
            vehicle: Ego geometry.
            sampling: Time grid.
            idm_cfg: IDM constants.
            quirks: Reference quirks.
        """
        self.proposals = proposals
        self.forecast = forecast
        self.vehicle = vehicle
        self.sampling = sampling
        self.idm_cfg = idm_cfg
        self.quirks = quirks
        n = len(proposals)
        horizon = sampling.trajectory_num_poses + 1
        # Time-major state: IDM progress / speed, lead progress / speed / rear length.
        self._x, self._v = np.zeros((horizon, n)), np.zeros((horizon, n))
        self._lx, self._lv, self._lr = (np.zeros((horizon, n)) for _ in range(3))
        pol = proposals.policies
        li = proposals.longitudinal_idx
        self.target_velocities = pol.target_velocities(speed_limit_mps)[li]
        self._s0 = pol.min_gap_to_lead_agent[li]
        self._headway = pol.headway_time[li]
        self._accel = pol.accel_max[li]
        self._decel = pol.decel_max[li]
        self._lat = proposals.lateral_idx
        self._num_policies = len(pol)
        self._path_len = np.array([p.length for p in proposals.paths])
        self._ego_radius = float(np.hypot(vehicle.half_length_m, vehicle.half_width_m))
        # t = 0: the ego projected onto each path.
        rear = np.asarray(ego_state[:2], np.float64)
        self._x0 = np.array([float(p.project(rear)) for p in proposals.paths])
        self._x[0] = self._x0[self._lat]
        self._v[0] = float(ego_state[3])
        self._starts_cache: dict[int, IntArray] = {}
        max_target = float(np.max(np.abs(self.target_velocities)))
        self._leads = CorridorLeads(proposals.paths, self._x0, forecast, ignored, max_target,
                                    vehicle.half_width_m, sampling, idm_cfg, quirks)

    # --------------------------------------------------------------------------- public
    def rollout(self) -> Rollout:
        """Roll every proposal out over the proposal horizon."""
        n_p = len(self.proposals.paths)
        everyone = slice(None)
        lat_local = self._lat
        if not (compiled_enabled() and rollout_compiled(self)):
            for t in range(1, self.sampling.proposal_num_poses + 1):
                self._step(t, everyone, tuple(range(n_p)), lat_local)
        t_end = self.sampling.proposal_num_poses
        poses = np.zeros((len(self._lat), self._x.shape[0], 3))
        self._fill_poses(t_end, range(n_p), poses)
        steps = np.stack([a[: t_end + 1] for a in (self._x, self._v, self._lx, self._lv,
                                                    self._lr)])
        return Rollout(poses, self.target_velocities, t_end, steps)

    def extend(self, index: int) -> tuple[FloatArray, FloatArray]:
        """Continue proposal ``index`` to the trajectory horizon (reference ``proposal/pdm_generator.py: generate_trajectory``).

        A single proposal is cheaper in plain floats than in numpy, so the loop is scalar; it
        follows :meth:`_step` and :meth:`_update_leads` exactly (one proposal per group, so the
        shared lead buffer starts from zeros at every search).

        Returns:
            Rear-axle poses ``(T + 1, 3)`` and IDM speeds ``(T + 1,)`` over the output horizon.
        """
        p = int(self._lat[index])
        path = self.proposals.paths[p]
        t0 = self.sampling.proposal_num_poses
        t_end = self.sampling.trajectory_num_poses
        if compiled_enabled() and extend_compiled(self, index):
            return path.interpolate(self._x[: t_end + 1, index]), self._v[: t_end + 1, index].copy()
        rate = self.idm_cfg.leading_agent_update_rate
        x, v = float(self._x[t0, index]), float(self._v[t0, index])
        lx, lv, lr = (float(a[t0, index]) for a in (self._lx, self._lv, self._lr))
        consts = (float(self.target_velocities[index]), float(self._s0[index]),
                  float(self._headway[index]), float(self._accel[index]),
                  float(self._decel[index]))
        dt = self.sampling.dt_s
        delta = self.idm_cfg.acceleration_exponent
        clamp_gap = not self.quirks.idm_unclamped_desired_gap
        clamp_v = not self.quirks.idm_allow_reverse
        for t in range(t0 + 1, t_end + 1):
            if t % rate == 0:
                lx, lv, lr = self._lead_one(p, t, x)
            x_new, v = idm_step_scalar(x, v, lx, lv, lr, *consts, dt, exponent=delta,
                                       clamp_desired_gap=clamp_gap, clamp_velocity=clamp_v)
            x = x_new
            self._x[t, index], self._v[t, index] = x, v
            self._lx[t, index], self._lv[t, index], self._lr[t, index] = lx, lv, lr
        poses = path.interpolate(self._x[: t_end + 1, index])
        return poses, self._v[: t_end + 1, index].copy()

    def _lead_one(self, p: int, t: int, x_e: float) -> tuple[float, float, float]:
        """Lead (progress, speed, rear length) of one proposal on path ``p`` at step ``t``."""
        kind, x, v = self._lead_scalar(p, t, x_e)
        if kind == _FREE:
            return x, 0.0, self.vehicle.half_length_m
        return x, v if kind == _BOX else 0.0, 0.0

    @cached_property
    def _objects(self) -> tuple[list[float], ...]:
        """Per-box data as Python lists for the scalar lead search."""
        fc = self.forecast
        return tuple(a.tolist() for a in (
            fc.centers[:, 0], fc.centers[:, 1], fc.dxy[:, 0], fc.dxy[:, 1], fc.cos_h, fc.sin_h,
            fc.half_lengths, fc.half_widths, fc.radii, np.where(fc.is_agent, fc.speeds, 0.0),
            fc.headings))

    def _lead_scalar(self, p: int, t: int, x_e: float) -> tuple[int, float, float]:
        """Nearest object ahead in plain floats: ``(kind, lead progress, lead speed)``.

        ``kind`` is ``_FREE`` (nothing ahead; progress = path length), ``_BOX`` (an object;
        speed = its speed along the ego heading, 0 for static objects) or ``_RED`` (a red light,
        which writes no speed). Follows :meth:`_update_leads` exactly.
        """
        veh = self.vehicle
        cand = self._leads.candidates(p, t)
        prog, boxes = cand.lists()
        ahead = [i for i, s in enumerate(prog) if s > x_e]
        if not ahead:
            return _FREE, float(self._path_len[p]), 0.0
        cx_l, cy_l, dx_l, dy_l, cos_l, sin_l, hl_l, hw_l, r_l, sp_l, hd_l = self._objects
        ex, ey, eh = self.proposals.paths[p].interpolate_one(x_e)
        ec, es = math.cos(eh), math.sin(eh)
        cx, cy = ex + veh.rear_axle_to_center_m * ec, ey + veh.rear_axle_to_center_m * es
        t_s = float(self.forecast.sample_time_s(t))
        # Centre-distance bounds prune boxes that cannot be the nearest.
        near: list[tuple[int, float, float, float]] = []
        upper = math.inf
        for i in ahead:
            b = boxes[i]
            if b >= 0:
                ox, oy = cx_l[b] + t_s * dx_l[b], cy_l[b] + t_s * dy_l[b]
                cd = math.hypot(ox - cx, oy - cy)
                upper = min(upper, cd)
                near.append((i, cd, ox, oy))
        dist: dict[int, float] = {}
        for i, cd, ox, oy in near:
            b = boxes[i]
            if cd - self._ego_radius - r_l[b] <= upper + 1e-9:
                dist[i] = box_distance_scalar(cx, cy, ec, es, veh.half_length_m,
                                              veh.half_width_m, ox, oy, cos_l[b], sin_l[b],
                                              hl_l[b], hw_l[b])
        reds = [i for i in ahead if boxes[i] < 0]
        if reds:
            _, ego_c = box_corners_from_rear_axle(np.array([ex, ey, eh]),
                                                  veh.rear_axle_to_center_m, veh.half_length_m,
                                                  veh.half_width_m)
            polys = self.forecast.red_light_polygons[cand.red_idx[reds]]
            for i, d in zip(reds, shapely.distance(shapely.Polygon(ego_c), polys).tolist(),
                            strict=True):
                dist[i] = d
        best = min(sorted(dist), key=dist.__getitem__)  # first minimum in candidate order
        b = boxes[best]
        if b < 0:
            return _RED, x_e + dist[best], 0.0
        return _BOX, x_e + dist[best], sp_l[b] * math.cos(hd_l[b] - eh)

    def _update_leads_scalar(self, t: int, rows: slice, lat_local: IntArray) -> None:
        """:meth:`_update_leads` for a few rows, in plain floats (cheaper than numpy there)."""
        start = rows.start or 0
        x_e = self._x[t - 1, rows].tolist()
        lat = self._lat[rows].tolist()
        groups = lat_local.tolist()
        leak = self.quirks.lead_buffer_leak
        half = self.vehicle.half_length_m
        vec = [0.0, 0.0, 0.0]
        prev_group = None
        for j, (x, p, g) in enumerate(zip(x_e, lat, groups, strict=True)):
            if not leak or g != prev_group:
                vec = [0.0, 0.0, 0.0]  # a fresh shared vector per path (per row without leak)
                prev_group = g
            kind, lx, lv = self._lead_scalar(p, t, x)
            vec[0] = lx
            if kind == _BOX:
                vec[1] = lv
            elif kind == _FREE:
                vec[2] = half
            r = start + j
            self._lx[t, r], self._lv[t, r], self._lr[t, r] = vec

    # --------------------------------------------------------------------------- stepping
    def _step(self, t: int, rows: slice, paths: tuple[int, ...], lat_local: IntArray) -> None:
        rate = self.idm_cfg.leading_agent_update_rate
        if t % rate == 0 or (t == 1 and not self.quirks.first_step_lead_zero):
            self._update_leads(t, rows, paths, lat_local)
        else:
            self._lx[t, rows] = self._lx[t - 1, rows]
            self._lv[t, rows] = self._lv[t - 1, rows]
            self._lr[t, rows] = self._lr[t - 1, rows]
        x, v = idm_step(
            self._x[t - 1, rows], self._v[t - 1, rows], self._lx[t, rows], self._lv[t, rows],
            self._lr[t, rows], self.target_velocities[rows], self._s0[rows],
            self._headway[rows], self._accel[rows], self._decel[rows], self.sampling.dt_s,
            exponent=self.idm_cfg.acceleration_exponent,
            clamp_desired_gap=not self.quirks.idm_unclamped_desired_gap,
            clamp_velocity=not self.quirks.idm_allow_reverse,
        )
        self._x[t, rows] = x
        self._v[t, rows] = v

    def _poses_at(self, t: int, rows: slice, paths: tuple[int, ...]) -> FloatArray:
        """Reference poses ``(n, 3)`` of ``rows`` at step ``t`` (the path at the IDM progress).

        With several paths, one interpolation over all paths laid end to end (each shifted by
        an integer offset) replaces one per path; the result differs from the per-path one by
        rounding only (~1e-13 m) and is used for the lead search, not for the output.
        """
        x = self._x[t, rows]
        if len(paths) == 1:
            return self.proposals.paths[paths[0]].interpolate(x)
        prog, ux, uy, uh, lo, hi, off = self._bundle
        q = np.minimum(np.maximum(x, lo), hi) + off
        out = np.empty((len(x), 3))
        out[:, 0] = np.interp(q, prog, ux)
        out[:, 1] = np.interp(q, prog, uy)
        out[:, 2] = wrap_angle(np.interp(q, prog, uh))
        return out

    @cached_property
    def _bundle(self) -> tuple[FloatArray, ...]:
        """The paths laid end to end (progress, x, y, unwrapped heading) and each row's clip
        range and offset in them."""
        table, row = self._bundle_tables
        return (*table, *row)

    @cached_property
    def _bundle_tables(self) -> tuple[FloatArray, FloatArray]:
        """:attr:`_bundle` as a ``(4, M)`` path table and a ``(3, N)`` row table."""
        table, lengths, offsets = _path_bundle(self.proposals.paths)
        lat = self._lat
        return table, np.stack([np.full(len(lat), MIN_PROGRESS_M), lengths[lat], offsets[lat]])

    def _path_table(self, p: int) -> FloatArray:
        """Path ``p`` alone as a ``(4, K)`` bundle table (progress, x, y, unwrapped heading)."""
        return _path_bundle((self.proposals.paths[p],))[0]

    def _fill_poses(self, t_end: int, paths: range, out: FloatArray) -> None:
        """Poses ``out[:, : t_end + 1]`` of every proposal in one interpolation per path.

        On the compiled path a path's bitwise-equal progress histories (a sweep's policies often
        coincide) are interpolated once: the interpolation is elementwise, so the copies carry
        the same bits.
        """
        n_l = self._num_policies
        for p in paths:
            sl = slice(p * n_l, (p + 1) * n_l)
            x = self._x[: t_end + 1, sl].T
            path = self.proposals.paths[p]
            if n_l > 1 and kernels.DEDUPLICATE and compiled_enabled():
                x = np.ascontiguousarray(x)
                first, inverse = distinct_rows(x)
                if len(first) < n_l:
                    out[sl, : t_end + 1] = path.interpolate(x[first])[inverse]
                    continue
            out[sl, : t_end + 1] = path.interpolate(x)

    def _update_leads(self, t: int, rows: slice, paths: tuple[int, ...], lat_local: IntArray
                      ) -> None:
        """Lead states at step ``t`` for ``rows`` (reference ``proposal/pdm_generator.py``, leading-agent search)."""
        if len(lat_local) <= SCALAR_LEAD_ROWS:
            self._update_leads_scalar(t, rows, lat_local)
            return
        fc = self.forecast
        veh = self.vehicle
        x_e = self._x[t - 1, rows]
        n = len(x_e)
        cand = self._leads.step_candidates(t, paths)
        lead_x = self._path_len[self._lat[rows]]
        lead_v = np.zeros(n)
        write_v = np.zeros(n, bool)
        ahead = cand.progress[lat_local] > x_e[:, None]  # (n, C)
        has_lead: BoolArray = np.asarray(ahead.any(axis=1))
        if has_lead.any():
            pose = self._poses_at(t - 1, rows, paths)
            box = cand.box_idx[lat_local]
            dist = np.full(ahead.shape, np.inf)
            is_box = ahead & (box >= 0)
            if is_box.any():
                dist = self._box_lead_distances(t, pose, box, is_box)
            is_red = ahead & (box < 0)
            if is_red.any():
                jj, cc = np.nonzero(is_red)
                _, ego_c = box_corners_from_rear_axle(pose[jj], veh.rear_axle_to_center_m,
                                                      veh.half_length_m, veh.half_width_m)
                red = cand.red_idx[lat_local][jj, cc]
                dist[jj, cc] = shapely.distance(shapely.polygons(ego_c),
                                                fc.red_light_polygons[red])
            # Nearest per row; ties keep the candidate order (the reference's list order).
            k = np.argmin(dist, axis=1)
            lead_rows = np.flatnonzero(has_lead)
            kk = k[lead_rows]
            lead_x[lead_rows] = x_e[lead_rows] + dist[lead_rows, kk]
            bb = box[lead_rows, kk]
            box_lead = bb >= 0
            b = bb[box_lead]
            r = lead_rows[box_lead]
            rel = fc.headings[b] - pose[r, 2]
            lead_v[r] = np.where(fc.is_agent[b], fc.speeds[b] * np.cos(rel), 0.0)
            write_v[r] = True
        self._lx[t, rows] = lead_x
        free = np.logical_not(has_lead)
        if self.quirks.lead_buffer_leak:
            # One shared 3-vector per path and step: unwritten fields keep the previous
            # proposal's value (forward fill within each path group, starting from zeros).
            group_start = self._group_starts(lat_local)
            self._lv[t, rows] = _forward_fill(lead_v, write_v, group_start)
            self._lr[t, rows] = np.where(
                _forward_fill(np.ones(n), free, group_start) > 0, veh.half_length_m, 0.0)
        else:
            self._lv[t, rows] = lead_v
            self._lr[t, rows] = np.where(free, veh.half_length_m, 0.0)

    def _group_starts(self, lat_local: IntArray) -> IntArray:
        """For every row, the first row of its path group (rows are sorted by path)."""
        key = len(lat_local)
        cached = self._starts_cache.get(key)
        if cached is None:
            n = len(lat_local)
            first = np.ones(n, bool)
            first[1:] = lat_local[1:] != lat_local[:-1]
            cached = np.maximum.accumulate(np.where(first, np.arange(n), 0))
            self._starts_cache[key] = cached
        return cached

    def _box_lead_distances(self, t: int, pose: FloatArray, box: IntArray, is_box: BoolArray
                            ) -> FloatArray:
        """Ego-footprint to object-box distances ``(n, C)`` (inf where not a box ahead).

        Pairs that cannot be a row's nearest box are skipped with centre-distance bounds
        (box distance <= centre distance; >= centre distance - both bounding radii).
        """
        fc = self.forecast
        veh = self.vehicle
        t_s = float(fc.sample_time_s(t))
        ego = OrientedBoxes.from_rear_axle(pose, veh.rear_axle_to_center_m, veh.half_length_m,
                                           veh.half_width_m)
        b = np.where(is_box, box, 0)
        ox = (fc.centers[:, 0] + t_s * fc.dxy[:, 0])[b]
        oy = (fc.centers[:, 1] + t_s * fc.dxy[:, 1])[b]
        cd = np.where(is_box, np.hypot(ox - ego.x[:, None], oy - ego.y[:, None]), np.inf)
        upper = cd.min(axis=1, keepdims=True)
        keep = is_box & (cd - self._ego_radius - fc.radii[b] <= upper + 1e-9)
        jj, cc = np.nonzero(keep)
        k = b[jj, cc]
        obj = OrientedBoxes(ox[jj, cc], oy[jj, cc], None, fc.half_lengths[k], fc.half_widths[k],
                            cos=fc.cos_h[k], sin=fc.sin_h[k])
        sub = OrientedBoxes(ego.x[jj], ego.y[jj], None, veh.half_length_m, veh.half_width_m,
                            cos=ego.cos[jj], sin=ego.sin[jj])
        out = np.full(box.shape, np.inf)
        out[jj, cc] = sub.distance(obj)
        return out


_BUNDLES: dict[tuple[PDMPath, ...], tuple[FloatArray, FloatArray, FloatArray]] = {}
"""Path tables of :func:`_path_bundle` by path tuple (the planner keeps its paths from one step
to the next; a few entries)."""


def _path_bundle(paths: tuple[PDMPath, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The paths laid end to end, each shifted by an integer offset: ``(4, M)`` progress, x, y
    and unwrapped heading, the path lengths and offsets (cached by the paths' identity)."""
    hit = _BUNDLES.get(paths)
    if hit is None:
        lengths = np.array([p.length for p in paths])
        offsets = np.concatenate([[0.0], np.cumsum(np.ceil(lengths) + 16.0)[:-1]])
        table = np.empty((4, sum(len(p) for p in paths)))
        table[0] = np.concatenate([p.progress + o for p, o in zip(paths, offsets, strict=True)])
        for i in range(3):
            table[1 + i] = np.concatenate([p.unwrapped[:, i] for p in paths])
        if len(_BUNDLES) >= 8:
            _BUNDLES.pop(next(iter(_BUNDLES)))
        hit = _BUNDLES[paths] = (table, lengths, offsets)
    return hit


def _forward_fill(values: FloatArray, written: BoolArray, group_start: IntArray) -> FloatArray:
    """``out[i]`` = ``values`` at the last written index <= i within i's group, else 0.

    Args:
        values: ``(n,)`` candidate values.
        written: ``(n,)`` where a value was written.
        group_start: ``(n,)`` first index of each row's group.
    """
    n = len(values)
    last = np.maximum.accumulate(np.where(written, np.arange(n), -1))
    return np.where(last >= group_start, values[np.maximum(last, 0)], 0.0)
