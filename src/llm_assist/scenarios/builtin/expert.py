"""The logged expert ego: a careful human driver on a smooth path, with consistent kinematics.

The expert's rear axle follows a reference path made from its route lanes, optionally blended
into a neighbouring lane sequence (a lane change) and shifted by a smooth lateral offset profile
(a nudge around an obstacle). The path is smoothed (Gaussian, in arc length) so its curvature is
continuous. Its speed comes from the traffic simulation (``traffic.CAREFUL``: long headway, under
the speed limit, curve speed cap, jerk-limited). ``ego_states`` then turns (path, s, v, a) into
``EgoIndex`` states exactly as a kinematic bicycle at the rear axle would report them:
``vx = v``, ``vy = 0``, ``ax = dv/dt``, ``ay = kappa v^2``, ``yaw_rate = kappa v``,
``yaw_accel = d(yaw_rate)/dt``, ``steering = atan(L kappa)``, ``steering_rate = d(steering)/dt``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter1d

from llm_assist.core.indices import EgoIndex
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.scenarios.builtin import shapes
from llm_assist.scenarios.builtin.lane_paths import blend_paths, lane_sequence_path
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]

STEP_M = 0.25
"""Vertex spacing of the expert's reference path [m]."""


@dataclass(frozen=True)
class LaneChange:
    """Blend from the base lanes into ``lanes`` between arc lengths ``s0_m`` and ``s1_m``."""

    lanes: tuple[str, ...]
    s0_m: float
    s1_m: float


@dataclass(frozen=True)
class EgoPath:
    """The expert's smoothed rear-axle path.

    Attributes:
        path: Rear-axle path (vertices every ``STEP_M``).
        kappa: Signed curvature at the vertices ``(K,)`` [1/m].
        speed_limit_mps: Speed limit at the vertices ``(K,)`` (the lowest of the lanes under
            the rear axle and the box centre; the road's limit where none contains it).
        lanes: Lane ids it drives through, in order (base lanes, then a lane change target).
        lane_s: Arc length along ``path`` where each of ``lanes`` starts.
    """

    path: Path
    kappa: FloatArray
    speed_limit_mps: FloatArray
    lanes: tuple[str, ...]
    lane_s: FloatArray

    def s_of_lane(self, lane_id: str) -> float:
        """Arc length where the path enters a lane (KeyError if it does not)."""
        try:
            return float(self.lane_s[self.lanes.index(lane_id)])
        except ValueError:
            raise KeyError(lane_id) from None


def build_ego_path(
    m: Map,
    lanes: Sequence[str],
    *,
    change: LaneChange | None = None,
    offsets: Sequence[tuple[float, float]] = (),
    smooth_m: float = 1.5,
    vehicle: VehicleParameters = PACIFICA,
) -> EgoPath:
    """Compose, smooth and annotate the expert's path.

    Args:
        m: The map.
        lanes: Base lane sequence (lanes and connectors in driving order).
        change: Optional lane change into a parallel lane sequence.
        offsets: Lateral offset knots ``(s_m, d_m)`` (left +), joined by smoothsteps; the offset
            is 0 before the first knot and holds the last value after it.
        smooth_m: Gaussian smoothing scale [m].
        vehicle: For the centre point used in the speed-limit lookup.
    """
    base = lane_sequence_path(m, lanes)
    s = np.arange(0.0, base.length, STEP_M)
    xy = base.interpolate(s)[:, :2]
    lane_seq = list(lanes)
    if change is not None:
        target = lane_sequence_path(m, change.lanes)
        xy = blend_paths(base, target, change.s0_m, change.s1_m, STEP_M).xy
        s = shapes.arc_length(xy)
        lane_seq = _merge_lane_lists(m, lane_seq, change)
    if offsets:
        knots_s = np.array([k[0] for k in offsets])
        knots_d = np.array([k[1] for k in offsets])
        d = np.zeros(len(s))
        prev = 0.0
        for k in range(len(knots_s)):
            start = knots_s[k - 1] if k > 0 else knots_s[0] - 1e-3
            span = max(knots_s[k] - start, 1e-3)
            d += (knots_d[k] - prev) * shapes.smoothstep((s - start) / span)
            prev = knots_d[k]
        xy = shapes.offset(xy, d)
    xy = _smooth(xy, smooth_m / STEP_M)
    xy = shapes.resample(xy, STEP_M)
    path = Path(xy)
    heading = path.heading
    kappa = gaussian_filter1d(np.gradient(heading, path.s), 2.0, mode="nearest")
    lane_s = _lane_starts(m, lane_seq, path)
    limits = _speed_limits(m, path, lane_seq, lane_s, vehicle)
    return EgoPath(path, kappa, limits, tuple(lane_seq), lane_s)


def offset_ego_path(m: Map, ego: EgoPath, lateral_m: FloatArray, *, smooth_m: float = 1.0,
                    vehicle: VehicleParameters = PACIFICA) -> EgoPath:
    """``ego`` shifted sideways by ``lateral_m`` at each vertex (left +), smoothed and
    annotated again (a nudge added to a finished path)."""
    xy = _smooth(shapes.offset(ego.path.xy, lateral_m), smooth_m / STEP_M)
    path = Path(shapes.resample(xy, STEP_M))
    kappa = gaussian_filter1d(np.gradient(path.heading, path.s), 2.0, mode="nearest")
    lane_s = _lane_starts(m, ego.lanes, path)
    limits = _speed_limits(m, path, ego.lanes, lane_s, vehicle)
    return EgoPath(path, kappa, limits, ego.lanes, lane_s)


def _smooth(xy: FloatArray, sigma: float) -> FloatArray:
    """Gaussian smoothing along the polyline, extrapolating straight past both ends."""
    if sigma <= 0:
        return xy
    pad = int(np.ceil(4 * sigma))
    t0 = xy[1] - xy[0]
    t1 = xy[-1] - xy[-2]
    head = xy[0] - t0 * np.arange(pad, 0, -1)[:, None]
    tail = xy[-1] + t1 * np.arange(1, pad + 1)[:, None]
    ext = np.vstack([head, xy, tail])
    out = np.column_stack([gaussian_filter1d(ext[:, i], sigma, mode="nearest") for i in (0, 1)])
    return out[pad:-pad]


def _merge_lane_lists(m: Map, base: list[str], change: LaneChange) -> list[str]:
    """Lanes of a blended path: the base lanes up to the middle of the change, then the
    target lanes from the one beside it."""
    mid = 0.5 * (change.s0_m + change.s1_m)
    base_path = lane_sequence_path(m, base)
    i_mid = _index_at(m, base, mid)
    target = list(change.lanes)
    q = float(lane_sequence_path(m, target).project(base_path.interpolate(mid)[:2]))
    j_mid = _index_at(m, target, q)
    return base[: i_mid + 1] + [lane for lane in target[j_mid:] if lane not in base[: i_mid + 1]]


def _index_at(m: Map, lanes: Sequence[str], s: float) -> int:
    starts = np.concatenate([[0.0], np.cumsum([m.lanes[i].baseline.length for i in lanes])])
    return int(np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(lanes) - 1))


def _lane_starts(m: Map, lanes: Sequence[str], path: Path) -> FloatArray:
    """Arc length along ``path`` of each lane's start (projection of its first vertex)."""
    starts = np.array([m.lanes[i].baseline.xy[0] for i in lanes])
    s = path.project(starts)
    return np.maximum.accumulate(s)


def _speed_limits(m: Map, path: Path, lanes: Sequence[str], lane_s: FloatArray,
                  vehicle: VehicleParameters) -> FloatArray:
    """Speed limit at each vertex: the lower of the lanes holding the rear axle and the box
    centre (lanes in driving order, entered at ``lane_s``)."""
    limits = np.array([m.lanes[i].speed_limit_mps or np.inf for i in lanes])
    if not np.isfinite(limits).any():
        limits[:] = 15.0
    limits = np.where(np.isfinite(limits), limits, np.nanmin(np.where(np.isfinite(limits),
                                                                       limits, np.nan)))
    k_rear = np.clip(np.searchsorted(lane_s, path.s, side="right") - 1, 0, len(lanes) - 1)
    k_centre = np.clip(np.searchsorted(lane_s, path.s + vehicle.rear_axle_to_center_m,
                                       side="right") - 1, 0, len(lanes) - 1)
    return np.minimum(limits[k_rear], limits[k_centre])


def ego_states(
    ego: EgoPath, s: FloatArray, v: FloatArray, a: FloatArray, dt_s: float = DT_S,
    vehicle: VehicleParameters = PACIFICA,
) -> FloatArray:
    """``(T, 11)`` ``EgoIndex`` states of the expert from its arc length, speed and acceleration.

    Args:
        ego: The path.
        s: ``(T,)`` rear-axle arc length.
        v: ``(T,)`` speed (>= 0).
        a: ``(T,)`` acceleration applied after each sample (``v[t+1] = v[t] + a[t] dt``).
        dt_s: Sampling interval.
        vehicle: Wheel base for the steering angle.
    """
    p = ego.path
    pose = p.interpolate(s)
    kappa = np.interp(s, p.s, ego.kappa)
    out = np.zeros((len(s), len(EgoIndex)))
    out[:, EgoIndex.X] = pose[:, 0]
    out[:, EgoIndex.Y] = pose[:, 1]
    out[:, EgoIndex.HEADING] = pose[:, 2]
    out[:, EgoIndex.VELOCITY_X] = v
    out[:, EgoIndex.ACCELERATION_X] = a
    out[:, EgoIndex.ACCELERATION_Y] = kappa * v**2
    steering = np.arctan(vehicle.wheel_base_m * kappa)
    out[:, EgoIndex.STEERING_ANGLE] = steering
    out[:, EgoIndex.STEERING_RATE] = np.gradient(steering, dt_s)
    yaw_rate = kappa * v
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = np.gradient(yaw_rate, dt_s)
    return out


def route_roadblocks(
    m: Map, ego: EgoPath, s_start: float, s_end: float, extend_m: float = 40.0
) -> tuple[str, ...]:
    """Roadblock ids the expert drives through between two arc lengths, in order.

    The roadblock after the last one is added while the expert ends less than ``extend_m``
    before the end of its last roadblock's lane, so a planner driving a little further than
    the expert still has route ahead of it.
    """
    ids: list[str] = []
    for k, lane_id in enumerate(ego.lanes):
        start = ego.lane_s[k]
        end = ego.lane_s[k + 1] if k + 1 < len(ego.lanes) else ego.path.length
        if end < s_start - 1e-6:
            continue
        if start > s_end + 1e-6:
            if end - start > 0 and start - s_end < extend_m:
                rb = m.lanes[lane_id].roadblock_id
                if rb not in ids:
                    ids.append(rb)
            break
        rb = m.lanes[lane_id].roadblock_id
        if rb not in ids:
            ids.append(rb)
    return tuple(ids)
