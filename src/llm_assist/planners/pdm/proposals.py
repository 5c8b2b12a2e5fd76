"""Proposal generation of PDM-Closed (spec §4): lateral paths x IDM policies, rolled out with a
leading-agent search along each path.

Proposal ``j`` follows path ``lateral_idx[j]`` (0 = centerline, then one per offset) with policy
``longitudinal_idx[j]``; ``j = lateral_idx * L + longitudinal_idx``, which decides argmax ties.
The rollout integrates the IDM progress along the path and maps it to poses; it is vectorised
over all proposals, with one Python iteration per time step.

Leading agents (spec §4.4) are searched every ``leading_agent_update_rate`` steps inside a
corridor per path: the path ahead of the ego for 8 s at the highest target speed, buffered by half
the ego width with square caps. For each proposal the nearest object (box distance from the ego
footprint at ``t - 1``) whose projection lies ahead is the lead. The reference's shared lead
buffer (quirks 1-3) is reproduced behind :class:`~llm_assist.planners.pdm.config.PDMQuirks` flags.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm.boxes import box_corners_from_rear_axle, box_distance
from llm_assist.planners.pdm.config import IDMConfig, PDMQuirks, SamplingConfig
from llm_assist.planners.pdm.idm import IDMPolicySet, idm_step
from llm_assist.planners.pdm.observation import Forecast
from llm_assist.planners.pdm.paths import PDMPath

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
        idm: ``(N, T + 1, 2)`` progress and speed (``StateIDMIndex``).
        poses: ``(N, T + 1, 3)`` rear-axle reference poses (the path at the IDM progress).
        lead: ``(N, T + 1, 3)`` leading-agent states used at each step (``LeadIndex``).
        target_velocities: ``(N,)`` free-road speeds.
        num_steps: Steps filled (the proposal horizon; the best proposal is extended later).
    """

    idm: FloatArray
    poses: FloatArray
    lead: FloatArray
    target_velocities: FloatArray
    num_steps: int


@dataclass(eq=False)
class _PathLeads:
    """Lead candidates of one path at one step."""

    is_red: BoolArray  # (C,)
    box_idx: IntArray  # (C,) index into the forecast boxes (-1 for red lights)
    red_idx: IntArray  # (C,) index into the red lights (-1 for boxes)
    progress: FloatArray  # (C,) projection of the candidate's centroid


class ProposalGenerator:
    """Rolls out a proposal set for one planning step (spec §4.3-§4.4, §8.1)."""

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
        self.idm = np.zeros((n, horizon, 2))
        self.poses = np.zeros((n, horizon, 3))
        self.lead = np.zeros((n, horizon, 3))
        pol = proposals.policies
        li = proposals.longitudinal_idx
        self.target_velocities = pol.target_velocities(speed_limit_mps)[li]
        self._s0 = pol.min_gap_to_lead_agent[li]
        self._headway = pol.headway_time[li]
        self._accel = pol.accel_max[li]
        self._decel = pol.decel_max[li]
        self._max_target = float(np.max(np.abs(self.target_velocities)))
        self._box_tokens_ok = np.fromiter((t not in ignored for t in forecast.tokens), bool,
                                          forecast.num_boxes)
        self._red_ok = np.fromiter((t not in ignored for t in forecast.red_light_tokens), bool,
                                   len(forecast.red_light_tokens))
        self._corridors: dict[int, shapely.Polygon] = {}
        self._candidates: dict[tuple[int, int], _PathLeads] = {}
        self._path_len = np.array([p.length for p in proposals.paths])
        # t = 0: ego projected onto each path.
        rear = np.asarray(ego_state[:2], np.float64)
        x0 = np.array([p.project(rear) for p in proposals.paths])
        self._x0 = x0
        lat = proposals.lateral_idx
        self.idm[:, 0, StateIDMIndex.PROGRESS] = x0[lat]
        self.idm[:, 0, StateIDMIndex.VELOCITY] = float(ego_state[3])
        self._update_poses(0, np.arange(n))

    # --------------------------------------------------------------------------- public
    def rollout(self) -> Rollout:
        """Roll every proposal out over the proposal horizon."""
        everyone = np.arange(len(self.proposals))
        for t in range(1, self.sampling.proposal_num_poses + 1):
            self._step(t, everyone)
        self._fill_poses(self.sampling.proposal_num_poses, everyone)
        return Rollout(self.idm, self.poses, self.lead, self.target_velocities,
                       self.sampling.proposal_num_poses)

    def extend(self, index: int) -> tuple[FloatArray, FloatArray]:
        """Continue proposal ``index`` to the trajectory horizon (spec §8.1).

        Returns:
            Rear-axle poses ``(T + 1, 3)`` and IDM speeds ``(T + 1,)`` over the output horizon.
        """
        sel = np.array([index])
        for t in range(self.sampling.proposal_num_poses + 1,
                       self.sampling.trajectory_num_poses + 1):
            self._step(t, sel)
        self._fill_poses(self.sampling.trajectory_num_poses, sel)
        return self.poses[index].copy(), self.idm[index, :, StateIDMIndex.VELOCITY].copy()

    # --------------------------------------------------------------------------- stepping
    def _step(self, t: int, sel: IntArray) -> None:
        rate = self.idm_cfg.leading_agent_update_rate
        search = t % rate == 0 or (t == 1 and not self.quirks.first_step_lead_zero)
        if search:
            self._update_leads(t, sel)
        else:
            self.lead[sel, t] = self.lead[sel, t - 1]
        prev = self.idm[sel, t - 1]
        lead = self.lead[sel, t]
        x, v = idm_step(
            prev[:, 0], prev[:, 1], lead[:, 0], lead[:, 1], lead[:, 2],
            self.target_velocities[sel], self._s0[sel], self._headway[sel], self._accel[sel],
            self._decel[sel], self.sampling.dt_s,
            exponent=self.idm_cfg.acceleration_exponent,
            clamp_desired_gap=not self.quirks.idm_unclamped_desired_gap,
            clamp_velocity=not self.quirks.idm_allow_reverse,
        )
        self.idm[sel, t, 0] = x
        self.idm[sel, t, 1] = v

    def _update_poses(self, t: int, sel: IntArray) -> None:
        lat = self.proposals.lateral_idx[sel]
        for p in np.unique(lat):
            rows = sel[lat == p]
            self.poses[rows, t] = self.proposals.paths[p].interpolate(self.idm[rows, t, 0])

    def _fill_poses(self, t_end: int, sel: IntArray) -> None:
        """Poses of all steps up to ``t_end`` in one interpolation per path."""
        lat = self.proposals.lateral_idx[sel]
        for p in np.unique(lat):
            rows = sel[lat == p]
            path = self.proposals.paths[p]
            self.poses[rows, : t_end + 1] = path.interpolate(self.idm[rows, : t_end + 1, 0])

    # --------------------------------------------------------------------------- leads
    def _corridor(self, p: int) -> shapely.Polygon:
        if p not in self._corridors:
            path = self.proposals.paths[p]
            x0 = float(self._x0[p])
            reach = self._max_target * self.sampling.trajectory_num_poses * self.sampling.dt_s
            line = path.substring(x0, x0 + reach)
            corridor = line.buffer(self.vehicle.half_width_m, cap_style="square")
            shapely.prepare(corridor)
            self._corridors[p] = corridor
        return self._corridors[p]

    def _lead_candidates(self, p: int, t: int) -> _PathLeads:
        """Objects in path ``p``'s corridor at step ``t``, with their projected progress.

        Candidates of all lead-search steps of a horizon are computed in one batch.
        """
        key = (p, t)
        if key not in self._candidates:
            props = self.sampling.proposal_num_poses
            rate = self.idm_cfg.leading_agent_update_rate
            first = not self.quirks.first_step_lead_zero
            if t <= props:
                times = [s for s in range(1, props + 1) if s % rate == 0 or (s == 1 and first)]
            else:
                times = [s for s in range(props + 1, self.sampling.trajectory_num_poses + 1)
                         if s % rate == 0]
            self._compute_candidates(p, [s for s in times if (p, s) not in self._candidates])
        return self._candidates[key]

    def _compute_candidates(self, p: int, times: Sequence[int]) -> None:
        fc = self.forecast
        path = self.proposals.paths[p]
        corridor = self._corridor(p)
        cminx, cminy, cmaxx, cmaxy = corridor.bounds
        # Red lights are static: one test for all steps.
        red = np.flatnonzero(self._red_ok)
        if len(red):
            red = red[shapely.intersects(corridor, fc.red_light_polygons[red])]
        red_prog = (path.project(shapely.get_coordinates(
            shapely.centroid(fc.red_light_polygons[red]))) if len(red) else np.zeros(0))
        # Boxes: prefilter by the box's swept bounding box over the horizon.
        boxes = np.flatnonzero(self._box_tokens_ok)
        tt = np.asarray(times, np.intp)
        if len(boxes) and len(tt):
            t_s = fc.sample_time_s(tt)
            lo = fc.corners[boxes].min(1)
            hi = fc.corners[boxes].max(1)
            d_lo = np.minimum(0.0, fc.dxy[boxes] * t_s.max())
            d_hi = np.maximum(0.0, fc.dxy[boxes] * t_s.max())
            swept = ((lo[:, 0] + d_lo[:, 0] <= cmaxx) & (hi[:, 0] + d_hi[:, 0] >= cminx)
                     & (lo[:, 1] + d_lo[:, 1] <= cmaxy) & (hi[:, 1] + d_hi[:, 1] >= cminy))
            boxes = boxes[swept]
        hits = np.zeros((len(tt), len(boxes)), bool)
        prog = np.zeros((len(tt), len(boxes)))
        if len(boxes) and len(tt):
            t_s = fc.sample_time_s(tt)
            corners = fc.corners[boxes][None] + t_s[:, None, None, None] * fc.dxy[boxes][None, :,
                                                                                       None]
            polys = shapely.polygons(corners)
            hits = shapely.intersects(corridor, polys)
            if hits.any():
                centers = fc.centers[boxes][None] + t_s[:, None, None] * fc.dxy[boxes][None]
                prog[hits] = path.project(centers[hits])
        for row, s in enumerate(tt):
            b = boxes[hits[row]]
            self._candidates[(p, int(s))] = _PathLeads(
                is_red=np.concatenate([np.zeros(len(b), bool), np.ones(len(red), bool)]),
                box_idx=np.concatenate([b, np.full(len(red), -1)]).astype(np.intp),
                red_idx=np.concatenate([np.full(len(b), -1), red]).astype(np.intp),
                progress=np.concatenate([prog[row, hits[row]], red_prog]),
            )

    def _update_leads(self, t: int, sel: IntArray) -> None:
        """Lead states at step ``t`` for proposals ``sel`` (grouped by path, in index order)."""
        lat = self.proposals.lateral_idx[sel]
        for p in np.unique(lat):
            rows = sel[lat == p]
            self.lead[rows, t] = self._path_leads(p, t, rows)

    def _path_leads(self, p: int, t: int, rows: IntArray) -> FloatArray:
        fc = self.forecast
        n = len(rows)
        x_e = self.idm[rows, t - 1, StateIDMIndex.PROGRESS]
        cand = self._lead_candidates(p, t)
        ahead = cand.progress[None, :] > x_e[:, None]  # (n, C)
        has_lead = ahead.any(1)
        write_v = np.zeros(n, bool)
        lead_x = np.full(n, self._path_len[p])
        lead_v = np.zeros(n)
        if has_lead.any():
            self._update_poses(t - 1, rows)
            ego_pose = self.poses[rows, t - 1]
            _, ego_corners = box_corners_from_rear_axle(
                ego_pose, self.vehicle.rear_axle_to_center_m, self.vehicle.half_length_m,
                self.vehicle.half_width_m)
            dist = np.full(ahead.shape, np.inf)
            jj, cc = np.nonzero(ahead)
            is_box = ~cand.is_red[cc]
            if is_box.any():
                b = cand.box_idx[cc[is_box]]
                obj = fc.corners_at(t)[b]
                dist[jj[is_box], cc[is_box]] = box_distance(ego_corners[jj[is_box]], obj)
            if (~is_box).any():
                ego_polys = shapely.polygons(ego_corners[jj[~is_box]])
                red_polys = fc.red_light_polygons[cand.red_idx[cc[~is_box]]]
                dist[jj[~is_box], cc[~is_box]] = shapely.distance(ego_polys, red_polys)
            nearest = np.argmin(dist, axis=1)  # first minimum, as the reference list order
            lead_rows = np.flatnonzero(has_lead)
            k = nearest[lead_rows]
            lead_x[lead_rows] = x_e[lead_rows] + dist[lead_rows, k]
            box_lead = ~cand.is_red[k]
            write_v[lead_rows[box_lead]] = True
            b = cand.box_idx[k[box_lead]]
            rel = fc.headings[b] - ego_pose[lead_rows[box_lead], 2]
            lead_v[lead_rows[box_lead]] = np.where(fc.is_agent[b], fc.speeds[b] * np.cos(rel),
                                                   0.0)
        free = ~has_lead
        write_lr = free
        out = np.zeros((n, 3))
        out[:, LeadIndex.PROGRESS] = lead_x
        if self.quirks.lead_buffer_leak:
            # One shared 3-vector per path and step: unwritten fields keep the previous
            # proposal's value (forward fill in proposal order, starting from zeros).
            out[:, LeadIndex.VELOCITY] = _forward_fill(lead_v, write_v)
            out[:, LeadIndex.LENGTH_REAR] = _forward_fill(
                np.full(n, self.vehicle.half_length_m), write_lr)
        else:
            out[:, LeadIndex.VELOCITY] = np.where(write_v, lead_v, 0.0)
            out[:, LeadIndex.LENGTH_REAR] = np.where(write_lr, self.vehicle.half_length_m, 0.0)
        return out


def _forward_fill(values: FloatArray, written: BoolArray) -> FloatArray:
    """``out[i]`` = ``values`` at the last written index <= i, 0 before the first write."""
    idx = np.where(written, np.arange(len(values)), -1)
    last = np.maximum.accumulate(idx) if len(idx) else idx
    return np.where(last >= 0, values[np.maximum(last, 0)], 0.0)
