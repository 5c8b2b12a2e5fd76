"""The PDM scorer (reference ``scoring/pdm_scorer.py``): nuPlan's closed-loop metrics re-implemented on simulated proposals.

:func:`score` is a pure function of the simulated states and the step's world (forecast,
drivable-area map, route lanes, centerline, map). It evaluates

* multiplicative metrics: no at-fault collision (1 / 0.5 static / 0 agent), drivable-area
  compliance, driving-direction compliance (1 / 0.5 / 0);
* weighted metrics: progress along the centerline (normalised by the best multiplicatively
  admissible proposal), time-to-collision within 1 s, comfort;

and aggregates ``score = prod(multiplicative) * (5 progress + 5 ttc + 2 comfort) / 12``.

Collision and TTC checks are vectorised: a grid broad phase over box bounds, exact box tests,
and the reference's per-track ignore lists reduced to one rule. A track that an ego polygon
overlaps is classified at its *first* overlap (in time, then projection order); an at-fault first
overlap scores, any other puts the track on the proposal's ignore list. Later overlaps of the same
track therefore never change the result, so only first overlaps are classified.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.core.jit import compiled_enabled
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm.boxes import (
    OrientedBoxes,
    box_corners_from_rear_axle_at,
    ego_boxes_from_rear_axle,
    ego_centers_from_rear_axle,
    overlapping_aabb_pairs,
    segment_intersects_box,
)
from llm_assist.planners.pdm.comfort import comfort_checks
from llm_assist.planners.pdm.config import ScorerConfig
from llm_assist.planners.pdm.drivable import DrivableAreaMap
from llm_assist.planners.pdm.kernels import scorer as kernels
from llm_assist.planners.pdm.observation import Forecast
from llm_assist.planners.pdm.paths import PDMPath
from llm_assist.world.map import Layer, Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]

__all__ = [
    "EgoAreaIndex",
    "MultiMetricIndex",
    "Scores",
    "WeightedMetricIndex",
    "aggregate_scores",
    "driving_direction_scores",
    "ego_areas",
    "ego_box_areas",
    "score",
]


class EgoAreaIndex(IntEnum):
    """Columns of the ego-area flags ``(N, T, 3)``."""

    MULTIPLE_LANES = 0
    NON_DRIVABLE_AREA = 1
    ONCOMING_TRAFFIC = 2


class MultiMetricIndex(IntEnum):
    """Rows of the multiplicative metrics ``(3, N)``."""

    NO_COLLISION = 0
    DRIVABLE_AREA = 1
    DRIVING_DIRECTION = 2


class WeightedMetricIndex(IntEnum):
    """Rows of the weighted metrics ``(3, N)``."""

    PROGRESS = 0
    TTC = 1
    COMFORTABLE = 2


@dataclass(frozen=True, eq=False)
class Scores:
    """Scores of ``N`` proposals.

    Attributes:
        total: ``(N,)`` final scores in [0, 1].
        no_collision: ``(N,)`` 1, 0.5 (at-fault hit of a static object) or 0 (of an agent).
        drivable_area: ``(N,)`` 1 or 0.
        driving_direction: ``(N,)`` 1, 0.5 or 0.
        progress: ``(N,)`` normalised progress (the weighted metric).
        progress_raw_m: ``(N,)`` progress of the box centre along the centerline [m].
        ttc: ``(N,)`` 1 or 0.
        comfort: ``(N,)`` 1 or 0.
        collision_time_s: ``(N,)`` first at-fault collision [s after now], inf if none.
        ttc_time_s: ``(N,)`` first TTC infraction [s], inf if none.
        ego_areas: ``(N, T + 1, 3)`` flags indexed by ``EgoAreaIndex``.
        comfort_checks: ``(N, 6)`` the six comfort checks (lon accel, lat accel, jerk, lon jerk,
            yaw accel, yaw rate).
    """

    total: FloatArray
    no_collision: FloatArray
    drivable_area: FloatArray
    driving_direction: FloatArray
    progress: FloatArray
    progress_raw_m: FloatArray
    ttc: FloatArray
    comfort: FloatArray
    collision_time_s: FloatArray
    ttc_time_s: FloatArray
    ego_areas: BoolArray
    comfort_checks: BoolArray

    def __len__(self) -> int:
        return len(self.total)

    @property
    def multiplicative(self) -> FloatArray:
        """``(3, N)`` rows indexed by ``MultiMetricIndex``."""
        return np.stack([self.no_collision, self.drivable_area, self.driving_direction])

    @property
    def weighted(self) -> FloatArray:
        """``(3, N)`` rows indexed by ``WeightedMetricIndex``."""
        return np.stack([self.progress, self.ttc, self.comfort])

    @property
    def best_index(self) -> int:
        """``argmax(total)``; ties go to the lowest index (reference)."""
        return int(np.argmax(self.total))


# ------------------------------------------------------------------------------- aggregation
def aggregate_scores(
    multiplicative: FloatArray,
    progress_raw_m: FloatArray,
    ttc: FloatArray,
    comfort: FloatArray,
    cfg: ScorerConfig,
) -> tuple[FloatArray, FloatArray]:
    """Final scores and normalised progress (reference ``scoring/pdm_scorer.py: _aggregate_scores``).

    Args:
        multiplicative: ``(3, N)`` multiplicative metrics.
        progress_raw_m: ``(N,)`` raw progress [m].
        ttc: ``(N,)`` TTC scores.
        comfort: ``(N,)`` comfort scores.
        cfg: Weights and the progress guard.

    Returns:
        ``(total, normalised_progress)``, both ``(N,)``.
    """
    m = np.prod(multiplicative, axis=0)
    raw = progress_raw_m * m
    best = float(np.max(raw)) if len(raw) else 0.0
    if best > cfg.progress_distance_threshold_m:
        progress = raw / best
    else:
        progress = np.where(m == 0.0, 0.0, 1.0)
    w = np.array(cfg.weights)
    weighted = (w[0] * progress + w[1] * ttc + w[2] * comfort) / w.sum()
    return m * weighted, progress


# ------------------------------------------------------------------------------- ego areas
def ego_areas(
    corners: FloatArray, centers: FloatArray, drivable: DrivableAreaMap, on_route: BoolArray
) -> BoolArray:
    """Ego-area flags ``(N, T, 3)`` (reference ``scoring/pdm_scorer.py: _calculate_ego_area``) from ego corners ``(N, T, 4, 2)`` and centres.

    Containment is strict (a corner on a lane edge is in neither lane). The numpy reference of
    :func:`ego_box_areas`.
    """
    n, t = centers.shape[:2]
    poses = n * t
    pts = np.concatenate([corners, centers[:, :, None, :]], axis=2).reshape(-1, 2)
    polys_with_corner = np.zeros(poses, np.intp)
    all_four = np.zeros(poses, bool)
    covered = np.zeros(poses * 5, bool)  # point (corner or centre) inside some polygon
    center_on_route = np.zeros(poses, bool)
    for p, hit in drivable.containment(pts):
        covered[hit] = True
        pose, slot = np.divmod(hit, 5)
        corner = slot < 4
        per_pose = np.bincount(pose[corner], minlength=poses)  # corners of each pose in p
        polys_with_corner += per_pose > 0
        all_four |= per_pose == 4
        if on_route[p]:
            center_on_route[pose[~corner]] = True
    out = np.zeros((poses, 3), bool)
    out[:, EgoAreaIndex.MULTIPLE_LANES] = (polys_with_corner > 1) & ~all_four
    out[:, EgoAreaIndex.NON_DRIVABLE_AREA] = ~covered.reshape(poses, 5)[:, :4].all(axis=1)
    out[:, EgoAreaIndex.ONCOMING_TRAFFIC] = ~center_on_route
    return out.reshape(n, t, 3)


def ego_box_areas(
    centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, vehicle: VehicleParameters,
    drivable: DrivableAreaMap, on_route: BoolArray, weights: IntArray | None = None,
) -> BoolArray:
    """:func:`ego_areas` of the ego boxes at centres ``(N, T, 2)`` with heading cos / sin
    ``(N, T)``, compiled: the corners (``box_corners_from_rear_axle``'s arithmetic) are made
    where the containment kernels read them; ``weights`` ``(N * T,)`` as
    ``DrivableAreaMap.box_point_masks``."""
    n, t = centers.shape[:2]
    box_off, polygon, mask = drivable.box_point_masks(
        np.ascontiguousarray(centers, np.float64).reshape(n * t, 2),
        np.ascontiguousarray(cos_h, np.float64).reshape(-1),
        np.ascontiguousarray(sin_h, np.float64).reshape(-1), vehicle.half_length_m,
        vehicle.half_width_m, weights)
    flags: BoolArray = kernels.ego_area_flags(box_off, polygon, mask,
                                              np.asarray(on_route, np.bool_))
    return flags.reshape(n, t, 3)


def driving_direction_scores(centers: FloatArray, oncoming: BoolArray, cfg: ScorerConfig
                             ) -> FloatArray:
    """Driving-direction compliance ``(N,)`` (reference ``scoring/pdm_scorer.py``): the largest distance travelled in one
    contiguous stretch outside the route lanes decides 1 / 0.5 / 0."""
    if compiled_enabled():
        worst: FloatArray = kernels.worst_oncoming_stretch(
            np.ascontiguousarray(centers, np.float64), np.ascontiguousarray(oncoming, np.bool_))
        return np.where(worst < cfg.direction_compliance_threshold_m, 1.0,
                        np.where(worst < cfg.direction_violation_threshold_m, 0.5, 0.0))
    n, t = oncoming.shape
    step = np.zeros((n, t))
    step[:, 1:] = np.sqrt(np.sum((centers[:, 1:] - centers[:, :-1]) ** 2, -1))
    step[~oncoming] = 0.0
    run = np.zeros((n, t), np.intp)
    run[:, 1:] = np.cumsum(oncoming[:, 1:] != oncoming[:, :-1], axis=1)
    flat = np.arange(n)[:, None] * t + run
    sums = np.bincount(flat.ravel(), weights=step.ravel(), minlength=n * t).reshape(n, t)
    worst = sums.max(axis=1)
    return np.where(worst < cfg.direction_compliance_threshold_m, 1.0,
                    np.where(worst < cfg.direction_violation_threshold_m, 0.5, 0.0))


# ------------------------------------------------------------------------------- interactions
def _bearing(pose: FloatArray, point: FloatArray) -> FloatArray:
    """Angle between the pose heading and the direction to a point (NaN when coincident, as
    the reference's unclipped ``arccos``)."""
    d = point - pose[..., :2]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (np.cos(pose[..., 2]) * d[..., 0] + np.sin(pose[..., 2]) * d[..., 1]) / np.hypot(
            d[..., 0], d[..., 1])
        out: FloatArray = np.arccos(cos)
    return out


def _first_hits(prop: IntArray, obj: IntArray, order_key: IntArray) -> IntArray:
    """Indices of the first hit (smallest ``order_key``) of every (proposal, object) pair, in
    (proposal, object) order."""
    if len(prop) == 0:
        return np.zeros(0, np.intp)
    idx = np.lexsort((order_key, obj, prop))
    p, o = prop[idx], obj[idx]
    first = np.ones(len(idx), bool)
    first[1:] = (p[1:] != p[:-1]) | (o[1:] != o[:-1])
    out: IntArray = idx[first]
    return out


def _box_hits(
    ego: OrientedBoxes,
    layer: IntArray,
    forecast: Forecast,
    valid_objects: BoolArray,
) -> tuple[IntArray, IntArray]:
    """(ego index, object index) of overlapping boxes; ego boxes ``(E,)`` against forecast map
    ``layer (E,)``."""
    n_maps = int(layer.max()) + 1 if len(layer) else 0
    objs = np.flatnonzero(valid_objects)
    if n_maps == 0 or len(objs) == 0:
        empty = np.zeros(0, np.intp)
        return empty, empty
    t_s = np.arange(n_maps) * forecast.stride * forecast.dt_s
    k = np.tile(objs, n_maps)
    t_b = np.repeat(t_s, len(objs))
    b = OrientedBoxes(forecast.centers[k, 0] + t_b * forecast.dxy[k, 0],
                      forecast.centers[k, 1] + t_b * forecast.dxy[k, 1], None,
                      forecast.half_lengths[k], forecast.half_widths[k],
                      cos=forecast.cos_h[k], sin=forecast.sin_h[k])
    layer_b = np.repeat(np.arange(n_maps), len(objs))
    ia, ib = overlapping_aabb_pairs(ego, layer, b, layer_b)
    if len(ia) == 0:
        return ia, ia
    sub_a = OrientedBoxes(ego.x[ia], ego.y[ia], None, ego.half_length, ego.half_width,
                          cos=ego.cos[ia], sin=ego.sin[ia])
    kb = k[ib]
    sub_b = OrientedBoxes(b.x[ib], b.y[ib], None, forecast.half_lengths[kb],
                          forecast.half_widths[kb], cos=b.cos[ib], sin=b.sin[ib])
    hit = sub_a.intersects(sub_b)
    return ia[hit], kb[hit]


def _collision_pairs(
    centers: FloatArray, cos_h: FloatArray, sin_h: FloatArray, speed: FloatArray,
    forecast: Forecast, valid: BoolArray, vehicle: VehicleParameters,
) -> tuple[IntArray, IntArray, IntArray]:
    """First overlaps of the ego boxes: ``(proposal, step, object)`` of the first ego box (in
    step order) that meets each object, in (proposal, object) order."""
    n, t1 = speed.shape
    if compiled_enabled():
        fc = forecast
        pn, pt, _, k = kernels.first_box_hits(
            centers, cos_h, sin_h, speed, np.zeros(1, np.intp), 0.0, 0.0, False, fc.stride,
            fc.dt_s, vehicle.half_length_m, vehicle.half_width_m, np.flatnonzero(valid),
            fc.centers, fc.dxy, fc.half_lengths, fc.half_widths, fc.cos_h, fc.sin_h)
        return pn, pt, k
    time_idx = np.tile(np.arange(t1), n)
    prop_idx = np.repeat(np.arange(n), t1)
    ego_boxes = OrientedBoxes(centers[..., 0].ravel(), centers[..., 1].ravel(), None,
                              vehicle.half_length_m, vehicle.half_width_m, cos=cos_h.ravel(),
                              sin=sin_h.ravel())
    ia, k = _box_hits(ego_boxes, time_idx // forecast.stride, forecast, valid)
    first = _first_hits(prop_idx[ia], k, time_idx[ia])
    ia, k = ia[first], k[first]
    return prop_idx[ia], time_idx[ia], k


def _ttc_pairs(
    states: FloatArray, centers: FloatArray, speed: FloatArray, cos_h: FloatArray,
    sin_h: FloatArray, offsets: IntArray, forecast: Forecast, valid: BoolArray,
    vehicle: VehicleParameters, cfg: ScorerConfig, dt: float,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """First TTC overlaps: ``(proposal, step, offset index, object)`` of the first projected
    ego box (in step, then offset order) that meets each object, in (proposal, object) order.

    Ego boxes of moving steps are projected ``offsets`` steps ahead at constant speed along
    their heading and tested against the forecast at the projected step.
    """
    n, t1 = speed.shape
    n_f = len(offsets)
    if compiled_enabled():
        fc = forecast
        hits: tuple[IntArray, IntArray, IntArray, IntArray] = kernels.first_box_hits(
            centers, cos_h, sin_h, speed, offsets, dt, cfg.ttc_stopped_speed_mps, True,
            fc.stride, fc.dt_s, vehicle.half_length_m, vehicle.half_width_m,
            np.flatnonzero(valid), fc.centers, fc.dxy, fc.half_lengths, fc.half_widths,
            fc.cos_h, fc.sin_h)
        return hits
    time_idx = np.tile(np.arange(t1), n)
    prop_idx = np.repeat(np.arange(n), t1)
    heading = states[..., EgoIndex.HEADING]
    dxy = np.stack([np.cos(heading) * speed, np.sin(heading) * speed], -1)  # (N, T, 2)
    shift = dxy[:, :, None, :] * (offsets * dt)[None, None, :, None]  # (N, T, F, 2)
    proj_centers = centers[:, :, None, :] + shift
    f_idx = np.tile(np.arange(n_f), n * t1)
    tt = np.repeat(time_idx, n_f)
    pp = np.repeat(prop_idx, n_f)
    moving = speed[pp, tt] >= cfg.ttc_stopped_speed_mps
    sel = np.flatnonzero(moving)
    pc = proj_centers.reshape(-1, 2)[sel]
    proj_boxes = OrientedBoxes(pc[:, 0], pc[:, 1], None, vehicle.half_length_m,
                               vehicle.half_width_m, cos=np.repeat(cos_h.ravel(), n_f)[sel],
                               sin=np.repeat(sin_h.ravel(), n_f)[sel])
    ia, k = _box_hits(proj_boxes, (tt[sel] + offsets[f_idx[sel]]) // forecast.stride,
                      forecast, valid)
    ia = sel[ia]
    first = _first_hits(pp[ia], k, tt[ia] * n_f + f_idx[ia])
    ia, k = ia[first], k[first]
    return pp[ia], tt[ia], f_idx[ia], k


def _collision_scores(
    states: FloatArray, corners: FloatArray | None, cos_h: FloatArray, sin_h: FloatArray,
    speed: FloatArray, off_lane: BoolArray, pn: IntArray, pt: IntArray, k: IntArray,
    forecast: Forecast, vehicle: VehicleParameters, cfg: ScorerConfig,
) -> tuple[FloatArray, FloatArray]:
    """No-collision scores, first at-fault steps ``(N,)`` of the first hits (reference
    ``_calculate_no_at_fault_collision``); ``corners`` ``None``: made from the poses and trig."""
    n = states.shape[0]
    if len(pn) == 0:
        return np.ones(n), np.full(n, np.inf)
    st = states[pn, pt]
    obj_center = forecast.centers[k] + forecast.sample_time_s(pt)[:, None] * forecast.dxy[k]
    behind = _bearing(st[:, :3], obj_center) > cfg.agent_behind_tolerance_rad
    if compiled_enabled() and corners is None:
        fc = forecast  # the bearing's arccos stays in numpy
        verdicts: tuple[FloatArray, FloatArray] = kernels.collision_scores(
            pn, pt, k, behind, states, cos_h, sin_h, speed, off_lane, fc.corners, fc.dxy,
            fc.is_agent, fc.speeds, fc.stride, fc.dt_s, vehicle.rear_axle_to_center_m,
            vehicle.half_length_m, vehicle.half_width_m, cfg.collision_stopped_speed_mps,
            cfg.track_stopped_speed_mps, cfg.static_collision_score)
        return verdicts
    no_collision, collision_idx = np.ones(n), np.full(n, np.inf)
    ego_stopped = speed[pn, pt] <= cfg.collision_stopped_speed_mps
    track_stopped = ~forecast.is_agent[k] | (forecast.speeds[k] <= cfg.track_stopped_speed_mps)
    ego_c = corners[pn, pt] if corners is not None else box_corners_from_rear_axle_at(
        states[pn, pt, :3], cos_h[pn, pt], sin_h[pn, pt], vehicle)
    obj_corners = forecast.corners[k] + forecast.sample_time_s(pt)[:, None, None] * (
        forecast.dxy[k][:, None, :])
    front = segment_intersects_box(ego_c[:, 0], ego_c[:, 3], obj_corners)
    active = ~ego_stopped & ~track_stopped & ~behind
    at_fault = (~ego_stopped & track_stopped) | (active & front) | (
        active & ~front & off_lane[pn, pt])
    value = np.where(forecast.is_agent[k], 0.0, cfg.static_collision_score)
    np.minimum.at(no_collision, pn[at_fault], value[at_fault])
    np.minimum.at(collision_idx, pn[at_fault], pt[at_fault].astype(np.float64))
    return no_collision, collision_idx


def _ttc_scores(
    states: FloatArray, off_lane: BoolArray, pn: IntArray, pt: IntArray, shift: IntArray,
    k: IntArray, forecast: Forecast, scene_map: Map, cfg: ScorerConfig,
) -> tuple[FloatArray, FloatArray]:
    """TTC scores, first infraction steps ``(N,)`` of the first TTC hits projected ``shift``
    steps ahead (reference ``_calculate_ttc``); bearings and the map query in numpy."""
    n = states.shape[0]
    if len(pn) == 0:
        return np.ones(n), np.full(n, np.inf)
    obj_center = forecast.centers[k] + forecast.sample_time_s(pt + shift)[:, None] * (
        forecast.dxy[k])
    rear = states[pn, pt, :3]
    bearing = _bearing(rear, obj_center)
    if compiled_enabled():
        ttc, ttc_idx, need_map = kernels.ttc_scores(
            pn, pt, bearing, off_lane, n, cfg.agent_ahead_tolerance_rad, cfg.agent_behind_tolerance_rad)
        if need_map.any():  # the pairs only the intersection layer can make infractions
            ask = np.flatnonzero(need_map)
            hit = ask[scene_map.points_in_layer(Layer.INTERSECTION, rear[ask, :2])]
            ttc[pn[hit]] = 0.0
            np.minimum.at(ttc_idx, pn[hit], pt[hit].astype(np.float64))
        return ttc, ttc_idx
    ttc, ttc_idx = np.ones(n), np.full(n, np.inf)
    ahead = bearing < cfg.agent_ahead_tolerance_rad
    not_behind = ~(bearing > cfg.agent_behind_tolerance_rad)
    risky = off_lane[pn, pt].copy()
    need_map = ~ahead & not_behind & ~risky
    if need_map.any():
        risky[need_map] = scene_map.points_in_layer(Layer.INTERSECTION, rear[need_map, :2])
    infraction = ahead | (risky & not_behind)
    ttc[pn[infraction]] = 0.0
    np.minimum.at(ttc_idx, pn[infraction], pt[infraction].astype(np.float64))
    return ttc, ttc_idx


@dataclass(frozen=True, eq=False)
class _Metrics:
    """The per-proposal parts of :class:`Scores` (all but comfort and the aggregation)."""

    no_collision: FloatArray
    collision_idx: FloatArray
    drivable_area: FloatArray
    driving_direction: FloatArray
    progress_raw_m: FloatArray
    ttc: FloatArray
    ttc_idx: FloatArray
    ego_areas: BoolArray

    def take(self, idx: IntArray) -> _Metrics:
        """The rows ``idx``."""
        return _Metrics(*(getattr(self, f.name)[idx] for f in fields(self)))


def _proposal_metrics(
    states: FloatArray,
    trig: tuple[FloatArray, FloatArray] | None,
    speed: FloatArray,
    weights: IntArray | None,
    forecast: Forecast,
    valid: BoolArray,
    drivable: DrivableAreaMap,
    on_route: BoolArray,
    centerline: PDMPath,
    scene_map: Map,
    vehicle: VehicleParameters,
    cfg: ScorerConfig,
    dt: float,
    progress_clip_negative: bool,
) -> _Metrics:
    """Every metric of a proposal that depends on its states alone (no comfort: its filters'
    BLAS products run on the whole batch); ``trig`` the heading cos / sin on the compiled path
    (``None``: the numpy path), ``weights`` the proposals each row stands for."""
    corners: FloatArray | None = None
    if trig is not None:  # no corner arrays: the kernels make the corners they read
        cos_h, sin_h = trig
        centers = ego_centers_from_rear_axle(states[..., :3], cos_h, sin_h,
                                             vehicle.rear_axle_to_center_m)
        box_weights = None if weights is None else np.repeat(weights, states.shape[1])
        areas = ego_box_areas(centers, cos_h, sin_h, vehicle, drivable, on_route, box_weights)
    else:
        centers, corners, cos_h, sin_h = ego_boxes_from_rear_axle(
            states[..., :3], vehicle.rear_axle_to_center_m, vehicle.half_length_m,
            vehicle.half_width_m)
        areas = ego_areas(corners, centers, drivable, on_route)
    off_lane = areas[..., EgoAreaIndex.MULTIPLE_LANES] | areas[..., EgoAreaIndex.NON_DRIVABLE_AREA]

    # --- no at-fault collision ---------------------------------------------------------
    pn, pt, k = _collision_pairs(centers, cos_h, sin_h, speed, forecast, valid, vehicle)
    no_collision, collision_idx = _collision_scores(states, corners, cos_h, sin_h, speed, off_lane,
                                                    pn, pt, k, forecast, vehicle, cfg)

    # --- drivable area and driving direction --------------------------------------------
    drivable_score = np.where(areas[..., EgoAreaIndex.NON_DRIVABLE_AREA].any(axis=1), 0.0, 1.0)
    direction = driving_direction_scores(centers, areas[..., EgoAreaIndex.ONCOMING_TRAFFIC], cfg)

    # --- progress along the centerline -------------------------------------------------
    s = centerline.project(centers[:, [0, -1]])
    progress_raw = s[:, 1] - s[:, 0]
    if progress_clip_negative:
        progress_raw = np.maximum(progress_raw, 0.0)

    # --- time to collision ------------------------------------------------------------
    offsets = np.asarray(cfg.ttc_future_steps, np.intp)
    pn, pt, pf, k = _ttc_pairs(states, centers, speed, cos_h, sin_h, offsets, forecast, valid,
                               vehicle, cfg, dt)
    ttc, ttc_idx = _ttc_scores(states, off_lane, pn, pt, offsets[pf], k, forecast, scene_map, cfg)

    return _Metrics(no_collision, collision_idx, drivable_score, direction, progress_raw, ttc,
                    ttc_idx, areas)


def _speed(states: FloatArray) -> FloatArray:
    """``(N, T + 1)`` speed of simulated states."""
    out: FloatArray = np.hypot(states[..., EgoIndex.VELOCITY_X], states[..., EgoIndex.VELOCITY_Y])
    return out


def score(
    states: FloatArray,
    forecast: Forecast,
    ignored: set[str] | frozenset[str],
    drivable: DrivableAreaMap,
    route_lane_ids: frozenset[str],
    centerline: PDMPath,
    scene_map: Map,
    vehicle: VehicleParameters,
    cfg: ScorerConfig,
    dt: float,
    *,
    yaw_default_window: bool = True,
    progress_clip_negative: bool = True,
) -> Scores:
    """Score simulated proposals (reference ``scoring/pdm_scorer.py``).

    Args:
        states: ``(N, T + 1, 11)`` simulated ego states (``EgoIndex``, rear axle), t = 0 now.
        forecast: Objects and their constant-velocity forecast.
        ignored: Tokens the collision and TTC checks skip (collided ids).
        drivable: Drivable-area map of the step.
        route_lane_ids: On-route lanes (oncoming = centre outside them).
        centerline: The centerline progress is measured on.
        scene_map: The map (intersection layer for TTC).
        vehicle: Ego geometry.
        cfg: Scorer constants.
        dt: Step [s].
        yaw_default_window: Quirk 10 (see ``PDMQuirks``).
        progress_clip_negative: Quirk 11 (see ``PDMQuirks``).
    """
    n = states.shape[0]
    valid = np.fromiter((tok not in ignored for tok in forecast.tokens), bool,
                        forecast.num_boxes)
    args = (forecast, valid, drivable, drivable.on_route_mask(route_lane_ids), centerline,
            scene_map, vehicle, cfg, dt, progress_clip_negative)
    if compiled_enabled():
        # Bitwise-equal proposals (a sweep's policies often coincide) are scored once: every
        # metric but comfort is a function of the proposal's own rows (speed and heading trig
        # too: elementwise).
        first, inverse = kernels.distinct_rows(states)
        distinct = states[first] if len(first) < n else states
        heading = distinct[..., EgoIndex.HEADING]
        trig = np.cos(heading), np.sin(heading)
        speed = _speed(distinct)
        if len(first) < n:
            m = _proposal_metrics(distinct, trig, speed,
                                  np.bincount(inverse, minlength=len(first)), *args).take(inverse)
        else:
            m = _proposal_metrics(states, trig, speed, None, *args)
    else:
        m = _proposal_metrics(states, None, _speed(states), None, *args)


    # --- comfort and aggregation ------------------------------------------------------
    checks = comfort_checks(states, dt, cfg.comfort, yaw_default_window=yaw_default_window)
    comfort: FloatArray = np.asarray(checks.all(axis=1), dtype=np.float64)
    multi = np.stack([m.no_collision, m.drivable_area, m.driving_direction])
    total, progress = aggregate_scores(multi, m.progress_raw_m, m.ttc, comfort, cfg)
    return Scores(
        total=total,
        no_collision=m.no_collision,
        drivable_area=m.drivable_area,
        driving_direction=m.driving_direction,
        progress=progress,
        progress_raw_m=m.progress_raw_m,
        ttc=m.ttc,
        comfort=comfort,
        collision_time_s=m.collision_idx * dt,
        ttc_time_s=m.ttc_idx * dt,
        ego_areas=m.ego_areas,
        comfort_checks=checks,
    )
