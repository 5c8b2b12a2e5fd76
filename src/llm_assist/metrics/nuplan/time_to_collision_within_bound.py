"""``time_to_collision_within_bound`` (weighted, weight 5): projected time to collision > 0.95 s.

Per history sample k (nuPlan's ``compute_time_to_collision``):

1. Tracks considered: not yet collided (a track leaves after its collision sample) and either
   *ahead* (centre within 30 deg of the ego heading, seen from the rear axle), or, when the ego
   corners are not in one common lane or the rear axle is in an intersection, anything not
   *behind* (bearing <= 150 deg).
2. TTC = 0 at an at-fault collision sample; +inf when nothing is considered or the ego speed is
   <= 0.005 m/s.
3. Otherwise ego (centre, heading, rear-axle speed) and tracks (box heading, speed; 0 for static
   objects) move at constant velocity. Tracks whose 3 s swept box misses the ego's are dropped;
   then both advance in 0.1 s steps for tau in arange(0.1, 3.0, 0.1) (29 values, 3.0 s never
   tested) and TTC is the first tau with a box collision, else +inf.

Score 1 if TTC > 0.95 s at every sample (so a projected collision at 0.9 s fails, 1.0 s passes).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex
from llm_assist.metrics import registry
from llm_assist.metrics.collisions import (
    AHEAD_ANGLE_RAD,
    BEHIND_ANGLE_RAD,
    in_collision,
    relative_angle,
    track_speeds,
)
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries
from llm_assist.world.map import Layer

NAME = "time_to_collision_within_bound"
FloatArray = npt.NDArray[np.float64]


def time_to_collision(ctx: EvaluationContext) -> FloatArray:
    """``(H,)`` TTC per history sample [s] (+inf where none is found)."""
    cfg = ctx.config
    ego = ctx.ego
    tracks = ctx.history.tracks
    h, n = tracks.valid.shape
    ttc = np.full(h, np.inf)
    at_fault = np.zeros(h, dtype=bool)
    at_fault[list(ctx.at_fault_indices)] = True
    ttc[at_fault] = 0.0
    if n == 0:
        return ttc
    column = {tok: j for j, tok in enumerate(tracks.tokens)}
    collided_at = np.full(n, h, dtype=np.int64)
    for c in ctx.collisions:
        collided_at[column[c.track_token]] = c.index
    active = ~at_fault & (ego.speed > cfg.ttc_stopped_speed_mps)
    ks, js = np.nonzero(tracks.valid & active[:, None] & (collided_at[None, :] > np.arange(h)[:, None]))
    if len(ks) == 0:
        return ttc
    states = tracks.states[ks, js]
    angle = relative_angle(ego.rear_axle[ks], states[:, :2])
    in_junction = ctx.queries.in_layer(Layer.INTERSECTION, ego.rear_axle[:, :2])
    lateral_ok = ~ctx.in_common_lane | in_junction
    keep = (angle < AHEAD_ANGLE_RAD) | (lateral_ok[ks] & ~(angle > BEHIND_ANGLE_RAD))
    ks, js, states = ks[keep], js[keep], states[keep]
    if len(ks) == 0:
        return ttc

    step, horizon = cfg.ttc_time_step_s, cfg.ttc_time_horizon_s
    ego_pose = ego.center[ks]
    ego_speed = ego.speed[ks]
    ego_d = np.column_stack([np.cos(ego_pose[:, 2]) * ego_speed * step,
                             np.sin(ego_pose[:, 2]) * ego_speed * step])
    speed = track_speeds(tracks)[ks, js]
    trk_d = np.column_stack([np.cos(states[:, AgentIndex.HEADING]) * speed * step,
                             np.sin(states[:, AgentIndex.HEADING]) * speed * step])
    ego_len, ego_wid = ego.vehicle.length_m, ego.vehicle.width_m
    trk_len, trk_wid = states[:, AgentIndex.LENGTH], states[:, AgentIndex.WIDTH]

    # Pre-filter on boxes swept over the whole horizon.
    half = (horizon / step) / 2
    ego_swept = np.column_stack([half * ego_d + ego_pose[:, :2], ego_pose[:, 2]])
    trk_swept = np.column_stack([half * trk_d + states[:, :2], states[:, AgentIndex.HEADING]])
    relevant = in_collision(
        ego_swept, ego_len + np.hypot(ego_d[:, 0] * horizon / step, ego_d[:, 1] * horizon / step),
        ego_wid, trk_swept, trk_len + np.hypot(trk_d[:, 0] * horizon / step,
                                               trk_d[:, 1] * horizon / step), trk_wid)
    if not relevant.any():
        return ttc
    ks, ego_pose, ego_d = ks[relevant], ego_pose[relevant], ego_d[relevant]
    states, trk_d = states[relevant], trk_d[relevant]
    trk_len, trk_wid = trk_len[relevant], trk_wid[relevant]

    taus = np.arange(step, horizon, step)
    ego_xy = _advance(ego_pose[:, :2], ego_d, len(taus))  # (P, S, 2)
    trk_xy = _advance(states[:, :2], trk_d, len(taus))
    ego_poses = np.concatenate([ego_xy, np.broadcast_to(ego_pose[:, None, 2:3], ego_xy.shape[:2] + (1,))], -1)
    trk_poses = np.concatenate([trk_xy, np.broadcast_to(states[:, None, 2:3], trk_xy.shape[:2] + (1,))], -1)
    hit = in_collision(ego_poses, ego_len, ego_wid, trk_poses, trk_len[:, None], trk_wid[:, None])
    any_hit = hit.any(axis=1)
    first = np.where(any_hit, np.argmax(hit, axis=1), 0)
    pair_ttc = np.where(any_hit, taus[first], np.inf)
    np.minimum.at(ttc, ks, pair_ttc)
    return ttc


def _advance(start: FloatArray, delta: FloatArray, steps: int) -> FloatArray:
    """Positions ``(P, steps, 2)`` after 1..steps repeated additions of ``delta`` (sequential
    float sums, exactly like repeated ``+=``)."""
    seq = np.concatenate([start[:, None, :], np.repeat(delta[:, None, :], steps, axis=1)], axis=1)
    return np.cumsum(seq, axis=1)[:, 1:, :]


def compute(ctx: EvaluationContext) -> MetricResult:
    """Minimum TTC, the within-bound flag (score) and the TTC series."""
    ttc = time_to_collision(ctx)
    ok = bool(np.all(ctx.config.ttc_least_min_s < ttc))
    stats = (
        Statistic("min_time_to_collision", "seconds", StatisticType.MIN, float(np.min(ttc))),
        Statistic(NAME, StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN, ok),
    )
    unit = f"time_to_collision_under_{ctx.config.ttc_time_horizon_s}_seconds [s]"
    series = TimeSeries(unit, np.asarray(ctx.time_us, dtype=np.int64), ttc)
    return MetricResult(NAME, "Planning", float(ok), "bool", stats, series)


SPEC = registry.register(NAME, compute, "time to collision > 0.95 s at every sample")
