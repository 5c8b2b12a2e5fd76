"""The participants of a built-in traffic scene: vehicles driven by the simulation
(``traffic_sim``) with their drivers and scripted stops, and objects on precomputed trajectories
(parked cars, cones, signs, pedestrians on scripted walks)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, ObjectType
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class Driver:
    """Longitudinal behaviour of one vehicle (IDM plus speed policy).

    Attributes:
        accel_mps2: IDM maximum acceleration a.
        decel_mps2: IDM comfortable deceleration b.
        max_brake_mps2: Hard limit of braking.
        headway_s: IDM time headway T.
        min_gap_m: IDM jam distance s0.
        delta: IDM acceleration exponent.
        speed_factor: Desired speed as a fraction of the speed limit.
        lat_accel_mps2: Curve speed cap ``v <= sqrt(a_lat / |kappa|)``.
        anticipation_mps2: Deceleration used to slow ahead of a lower speed cap.
        yellow_decel_mps2: Stops at yellow when this deceleration suffices.
        jerk_mps3: Jerk limit for smooth (human-like) acceleration changes, or None.
        lateral_margin_m: Extra corridor half width when looking for obstacles.
        pedestrian_lookahead_s: Yields this long before a pedestrian reaches its path.
    """

    accel_mps2: float = 1.5
    decel_mps2: float = 2.0
    max_brake_mps2: float = 7.0
    headway_s: float = 1.4
    min_gap_m: float = 2.0
    delta: float = 4.0
    speed_factor: float = 1.0
    lat_accel_mps2: float = 2.5
    anticipation_mps2: float = 1.2
    yellow_decel_mps2: float = 3.0
    jerk_mps3: float | None = None
    lateral_margin_m: float = 0.3
    pedestrian_lookahead_s: float = 2.5


CAREFUL = Driver(
    accel_mps2=1.2, decel_mps2=1.8, max_brake_mps2=6.0, headway_s=1.8, min_gap_m=3.0,
    speed_factor=0.95, lat_accel_mps2=2.2, anticipation_mps2=1.0, yellow_decel_mps2=2.5,
    jerk_mps3=2.5, lateral_margin_m=0.45, pedestrian_lookahead_s=4.0,
)
"""The expert ego: longer headway, softer acceleration, jerk-limited, stays under the limit."""


@dataclass(frozen=True, slots=True)
class Hold:
    """A scripted stop: stay behind ``s_m`` (front bumper) from ``from_s`` until ``until_s``."""

    s_m: float
    until_s: float
    from_s: float = 0.0


@dataclass(frozen=True)
class Vehicle:
    """A vehicle (or bicycle) driven by the simulation.

    Attributes:
        token: Track token.
        path: Path of the box centre (the ego: of the rear axle, see ``center_offset_m``).
        speed_limit_mps: Speed limit at each vertex of ``path`` ``(K,)``.
        length_m: Box length.
        width_m: Box width.
        s_m: Initial arc length along ``path``.
        v_mps: Initial speed.
        driver: Longitudinal behaviour.
        obj_type: VEHICLE or BICYCLE.
        max_speed_mps: Extra cap on the desired speed (slow trucks, crawling queues).
        light_stops: ``(s_m, connector_id)``: where the path enters a signalised connector.
        stop_signs: ``(s_m, dwell_s)``: stop lines of stop signs on the path.
        holds: Scripted stops.
        spawn_s: Time the vehicle appears (it waits while its entry is occupied).
        ignore_lights: Drives through red lights (a red-light runner).
        ignore_conflicts: Never yields at crossings (and everybody yields to it).
        priority: Conflict class; the higher class has right of way (major road > minor road).
        essential: The scenario depends on it (it is never dropped to resolve a collision).
        center_offset_m: Distance from the path point to the box centre along the heading
            (the ego's rear axle to centre, 0 for everything else).
        yield_to_pedestrians: Stops for pedestrians on its path.
        lanes: Lanes and connectors the path runs through (for conflicts).
        speed_scale: ``(time_s, factor)`` knots scaling the desired speed over time (linear in
            between, held outside; none: 1).
    """

    token: str
    path: Path
    speed_limit_mps: FloatArray
    length_m: float
    width_m: float
    s_m: float
    v_mps: float
    driver: Driver = Driver()
    obj_type: ObjectType = ObjectType.VEHICLE
    max_speed_mps: float = np.inf
    light_stops: tuple[tuple[float, str], ...] = ()
    stop_signs: tuple[tuple[float, float], ...] = ()
    holds: tuple[Hold, ...] = ()
    spawn_s: float = 0.0
    ignore_lights: bool = False
    ignore_conflicts: bool = False
    priority: int = 0
    essential: bool = False
    center_offset_m: float = 0.0
    yield_to_pedestrians: bool = True
    lanes: tuple[str, ...] = ()
    speed_scale: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class FixedObject:
    """An object on a precomputed trajectory (pedestrians, parked cars, cones).

    Attributes:
        token: Track token.
        obj_type: Its type.
        states: ``(T, 7)`` indexed by ``AgentIndex``.
        valid: ``(T,)`` observed.
        essential: The scenario depends on it.
    """

    token: str
    obj_type: ObjectType
    states: FloatArray
    valid: BoolArray
    essential: bool = False


def static_object(token: str, obj_type: ObjectType, pose: Sequence[float], length_m: float,
                  width_m: float, num_samples: int, essential: bool = False) -> FixedObject:
    """An object that never moves."""
    st = np.zeros((num_samples, len(AgentIndex)))
    st[:, :3] = pose
    st[:, AgentIndex.LENGTH] = length_m
    st[:, AgentIndex.WIDTH] = width_m
    return FixedObject(token, obj_type, st, np.ones(num_samples, bool), essential)


@dataclass(frozen=True)
class Walk:
    """A pedestrian's plan: walk ``path`` from time ``start_s`` at ``speed_mps``.

    Attributes:
        path: Walking line.
        start_s: When it starts walking (it stands at the start before).
        speed_mps: Walking speed.
        pauses: ``(arc_m, duration_s)``: stand at that point along the path for a while.
        size_m: Box (length, width).
        appear_s: When it is first observed.
        vanish_at_end: Unobserved once it reaches the end of its path.
    """

    path: Path
    start_s: float
    speed_mps: float
    pauses: tuple[tuple[float, float], ...] = ()
    size_m: tuple[float, float] = (0.6, 0.6)
    appear_s: float = 0.0
    vanish_at_end: bool = True


def pedestrian(token: str, walk: Walk, num_samples: int, dt_s: float = DT_S,
               essential: bool = False) -> FixedObject:
    """A pedestrian on a scripted walk (smooth 1.5 m/s^2 starts, 3 m/s^2 stops)."""
    t = np.arange(num_samples) * dt_s
    arc = np.zeros(num_samples)
    speed_t = np.zeros(num_samples)
    pos, speed = 0.0, 0.0
    pauses = sorted(walk.pauses)
    pause_until = -1.0
    for k in range(1, num_samples):
        tk = t[k]
        target = walk.speed_mps if tk >= walk.start_s else 0.0
        if pauses and pos >= pauses[0][0]:
            pause_until = tk + pauses[0][1]
            pauses = pauses[1:]
        if tk < pause_until:
            target = 0.0
        speed = max(speed + min(max(target - speed, -3.0 * dt_s), 1.5 * dt_s), 0.0)
        pos = min(pos + speed * dt_s, walk.path.length)
        arc[k] = pos
        speed_t[k] = speed if pos < walk.path.length else 0.0
    pose = walk.path.interpolate(arc)
    st = np.zeros((num_samples, len(AgentIndex)))
    st[:, :3] = pose
    st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH] = walk.size_m
    st[:, AgentIndex.VELOCITY_X] = speed_t * np.cos(pose[:, 2])
    st[:, AgentIndex.VELOCITY_Y] = speed_t * np.sin(pose[:, 2])
    valid = t >= walk.appear_s - 1e-9
    if walk.vanish_at_end:
        valid &= arc < walk.path.length - 1e-6
    return FixedObject(token, ObjectType.PEDESTRIAN, st, valid, essential)
