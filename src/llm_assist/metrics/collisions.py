"""Box collisions between the ego and tracked objects, classified as nuPlan does.

``in_collision`` (nuPlan's ``oriented_box.in_collision``) first rejects pairs whose centres are
at least the sum of the two circumscribed radii apart, then tests polygon intersection (touching
counts). Here it runs on whole arrays of box pairs with shapely 2. A track collides at most once
per scenario: at the first sample its box intersects the ego's; later samples of the same contact
are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_polygons
from llm_assist.core.indices import AgentIndex, BoxCorner, ObjectType
from llm_assist.metrics.kinematics import EgoKinematics
from llm_assist.world.scenario import Tracks

FloatArray = npt.NDArray[np.float64]

BEHIND_ANGLE_RAD = float(np.deg2rad(150.0))
"""A point is *behind* a pose when its bearing exceeds this (nuPlan's ``is_agent_behind``)."""
AHEAD_ANGLE_RAD = float(np.deg2rad(30.0))
"""A point is *ahead* of a pose when its bearing is below this (nuPlan's ``is_agent_ahead``)."""
COLLISION_MASS_RATIO = 2000.0 / (2000.0 + 2000.0)
"""Agent mass / (agent + ego mass) in nuPlan's collision energy (2000 kg each)."""

VRU_TYPES = (ObjectType.PEDESTRIAN, ObjectType.BICYCLE)
VEHICLE_TYPES = (ObjectType.VEHICLE,)
OBJECT_TYPES = (ObjectType.TRAFFIC_CONE, ObjectType.BARRIER, ObjectType.CZONE_SIGN,
                ObjectType.GENERIC_OBJECT)


class CollisionType(IntEnum):
    """nuPlan's collision classes (first matching rule wins, in this order)."""

    STOPPED_EGO_COLLISION = 0
    STOPPED_TRACK_COLLISION = 1
    ACTIVE_FRONT_COLLISION = 2
    ACTIVE_REAR_COLLISION = 3
    ACTIVE_LATERAL_COLLISION = 4


@dataclass(frozen=True, slots=True)
class Collision:
    """One ego collision.

    Attributes:
        index: History sample of the first contact.
        time_us: Its timestamp.
        track_token: The object's track token.
        object_type: The object's type.
        collision_type: nuPlan's class.
        at_fault: Whether nuPlan counts it against the ego.
        ego_delta_v_mps: nuPlan's collision energy
            ``0.5 * sqrt(v_e^2 + v_o^2 - 2 v_e v_o cos(h_e - h_o))`` [m/s].
    """

    index: int
    time_us: int
    track_token: str
    object_type: ObjectType
    collision_type: CollisionType
    at_fault: bool
    ego_delta_v_mps: float


def relative_angle(poses: FloatArray, points: FloatArray) -> FloatArray:
    """nuPlan's ``get_agent_relative_angle``: arccos of heading . unit(point - pose), unclipped
    (coincident points and rounding beyond +-1 give nan, which is neither ahead nor behind)."""
    d = points[..., :2] - poses[..., :2]
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = d / np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)[..., None]
        dot = np.cos(poses[..., 2]) * unit[..., 0] + np.sin(poses[..., 2]) * unit[..., 1]
        return np.asarray(np.arccos(dot), dtype=np.float64)


def circumradius_sum(length1: npt.ArrayLike, width1: npt.ArrayLike, length2: npt.ArrayLike,
                     width2: npt.ArrayLike) -> FloatArray:
    """``(hypot(w1, l1) + hypot(w2, l2)) / 2``, the quick-reject distance of ``in_collision``."""
    return np.asarray((np.hypot(width1, length1) + np.hypot(width2, length2)) / 2.0)


def in_collision(poses1: FloatArray, length1: npt.ArrayLike, width1: npt.ArrayLike,
                 poses2: FloatArray, length2: npt.ArrayLike, width2: npt.ArrayLike,
                 polygons1: npt.NDArray[np.object_] | None = None) -> npt.NDArray[np.bool_]:
    """Element-wise nuPlan ``in_collision`` for box pairs given as centre poses ``(..., 3)``.

    Args:
        poses1: Centre poses of the first boxes.
        length1: Their lengths (broadcastable).
        width1: Their widths.
        poses2: Centre poses of the second boxes.
        length2: Their lengths.
        width2: Their widths.
        polygons1: Optional prebuilt polygons of the first boxes (same shape as the pairs).
    """
    p1, p2 = np.broadcast_arrays(np.asarray(poses1, float), np.asarray(poses2, float))
    shape = p1.shape[:-1]
    l1, w1, l2, w2 = (np.broadcast_to(np.asarray(a, float), shape)
                      for a in (length1, width1, length2, width2))
    dist = np.hypot(p1[..., 0] - p2[..., 0], p1[..., 1] - p2[..., 1])
    near = dist < circumradius_sum(l1, w1, l2, w2)
    out = np.zeros(shape, dtype=bool)
    if near.any():
        g1 = (np.broadcast_to(polygons1, shape)[near] if polygons1 is not None
              else box_polygons(p1[near], l1[near], w1[near]))
        g2 = box_polygons(p2[near], l2[near], w2[near])
        out[near] = shapely.intersects(g1, g2)
    return out


def track_speeds(tracks: Tracks) -> FloatArray:
    """``(H, N)`` speed ``|(vx, vy)|`` of agents; 0 for static objects (nuPlan's rule)."""
    speed = np.hypot(tracks.states[..., AgentIndex.VELOCITY_X], tracks.states[..., AgentIndex.VELOCITY_Y])
    is_agent = tracks.types <= ObjectType.BICYCLE
    return np.where(is_agent[None, :], speed, 0.0)


def find_collisions(ego: EgoKinematics, tracks: Tracks, in_common_lane: npt.NDArray[np.bool_],
                    stopped_speed_mps: float) -> list[Collision]:
    """Every first contact between the ego footprint and a track, in time order.

    Args:
        ego: Ego kinematics over the H history samples.
        tracks: Tracked objects over the same samples.
        in_common_lane: ``(H,)`` ego corners in a common or connected lane at each sample
            (lateral collisions are at fault only where this is False).
        stopped_speed_mps: Ego / track speed at or below which it counts as stopped.
    """
    h, n = tracks.valid.shape
    if n == 0 or h == 0:
        return []
    ks, js = np.nonzero(tracks.valid)
    st = tracks.states[ks, js]
    hit = in_collision(ego.center[ks], ego.vehicle.length_m, ego.vehicle.width_m,
                       st[:, :3], st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH],
                       polygons1=ego.polygons[ks])
    first = np.full(n, h, dtype=np.int64)
    np.minimum.at(first, js[hit], ks[hit])
    collided = np.flatnonzero(first < h)
    if len(collided) == 0:
        return []
    order = np.lexsort((collided, first[collided]))
    collided = collided[order]
    k_arr = first[collided]
    obj = tracks.states[k_arr, collided]
    speeds = track_speeds(tracks)[k_arr, collided]
    ego_speed = ego.speed[k_arr]
    rear = ego.rear_axle[k_arr]
    behind = relative_angle(rear, obj[:, :2]) > BEHIND_ANGLE_RAD
    front = shapely.linestrings(ego.corners[k_arr][:, [BoxCorner.FRONT_LEFT, BoxCorner.FRONT_RIGHT]])
    obj_polys = box_polygons(obj[:, :3], obj[:, AgentIndex.LENGTH], obj[:, AgentIndex.WIDTH])
    front_hit = shapely.intersects(front, obj_polys)
    is_agent = tracks.types[collided] <= ObjectType.BICYCLE
    raw_speed = np.hypot(obj[:, AgentIndex.VELOCITY_X], obj[:, AgentIndex.VELOCITY_Y])
    track_stopped = ~is_agent | (raw_speed <= stopped_speed_mps)
    with np.errstate(invalid="ignore"):
        delta_v = COLLISION_MASS_RATIO * np.sqrt(
            ego_speed**2 + speeds**2
            - 2 * ego_speed * speeds * np.cos(rear[:, 2] - obj[:, AgentIndex.HEADING]))
    out: list[Collision] = []
    for i, j in enumerate(collided):
        if ego_speed[i] <= stopped_speed_mps:
            kind = CollisionType.STOPPED_EGO_COLLISION
        elif track_stopped[i]:
            kind = CollisionType.STOPPED_TRACK_COLLISION
        elif behind[i]:
            kind = CollisionType.ACTIVE_REAR_COLLISION
        elif front_hit[i]:
            kind = CollisionType.ACTIVE_FRONT_COLLISION
        else:
            kind = CollisionType.ACTIVE_LATERAL_COLLISION
        k = int(k_arr[i])
        at_fault = kind in (CollisionType.ACTIVE_FRONT_COLLISION,
                            CollisionType.STOPPED_TRACK_COLLISION) or (
            kind == CollisionType.ACTIVE_LATERAL_COLLISION and not in_common_lane[k])
        out.append(Collision(k, int(ego.time_us[k]), tracks.tokens[j], ObjectType(int(tracks.types[j])),
                             kind, bool(at_fault), float(delta_v[i])))
    return out
