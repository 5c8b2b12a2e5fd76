"""From a scenario plan (``Spec``) to a ``Scenario``: simulate, check, resolve, package.

A generator in ``types.py`` describes a scenario as a ``Spec``: the map, the expert's path and
initial state, the other vehicles, pedestrians and static objects, and the traffic-light plan.
``realise`` simulates everything together (the expert is vehicle 0, so traffic reacts to it),
drops background vehicles that collide with each other (and re-simulates), and rejects the plan
(``PlanRejected``) if the expert would collide, leave the drivable area or miss the situation
the generator asked for; the suite then retries with the next sub-seed.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S, NUM_HISTORY_SAMPLES, NUM_ITERATIONS
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import collisions, situations, traffic, traffic_sim
from llm_assist.scenarios.builtin.expert import EgoPath, ego_states, route_roadblocks
from llm_assist.scenarios.builtin.lane_paths import blend_paths, lane_sequence_path
from llm_assist.scenarios.builtin.maps import ARMS, IntersectionInfo
from llm_assist.scenarios.builtin.traffic import CAREFUL, Driver, FixedObject, Hold, Vehicle
from llm_assist.world.map import Layer, Map
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights, uniform_time_axis

FloatArray = npt.NDArray[np.float64]

NUM_SAMPLES = NUM_HISTORY_SAMPLES + NUM_ITERATIONS
"""T: 2 s of history plus 15 s of iterations at 0.1 s (170 samples)."""

T0_S = NUM_HISTORY_SAMPLES * DT_S
"""Time of iteration 0 from the first sample [s]."""

EPOCH_US = 1_630_000_000_000_000
"""Timestamp of the first sample (a nuPlan-like epoch in microseconds)."""

EGO_MARGIN_M = 0.25
"""The expert keeps at least this clearance to every other box."""

AGENT_MARGIN_M = 0.05
"""Background boxes may come this close to each other, not closer."""

DRIVABLE_TOLERANCE_M = 0.05
"""The expert's corners may be this far outside the drivable area."""


class PlanRejected(RuntimeError):
    """The plan does not give a valid scenario (the suite retries with another sub-seed)."""


@dataclass
class Spec:
    """A scenario plan.

    Attributes:
        map: The map.
        ego: The expert's path.
        ego_s_m: Rear-axle arc length at the first sample (2 s before iteration 0).
        ego_v_mps: Speed at the first sample.
        description: One line saying what happens.
        ego_driver: The expert's behaviour.
        ego_holds: Scripted stops of the expert.
        ego_stop_signs: Stop signs on the expert's path ``(s_m, dwell_s)``.
        ego_speed_scale: ``(time_s, factor)`` knots scaling the expert's desired speed.
        vehicles: Other driven vehicles.
        fixed: Pedestrians and static objects.
        light_ids: Signalised connector ids (columns of ``light_status``).
        light_status: ``(T, M)`` ``TrafficLightStatus`` codes.
        check: Optional test of the defining situation on the built scenario (reject if False).
        details: Extra JSON-safe metadata.
    """

    map: Map
    ego: EgoPath
    ego_s_m: float
    ego_v_mps: float
    description: str
    ego_driver: Driver = CAREFUL
    ego_holds: tuple[Hold, ...] = ()
    ego_stop_signs: tuple[tuple[float, float], ...] = ()
    ego_speed_scale: tuple[tuple[float, float], ...] = ()
    vehicles: list[Vehicle] = field(default_factory=list)
    fixed: list[FixedObject] = field(default_factory=list)
    light_ids: tuple[str, ...] = ()
    light_status: npt.NDArray[np.int8] | None = None
    check: Callable[[Scenario], bool] | None = None
    details: dict[str, Any] = field(default_factory=dict)


# ===================================================================================== helpers
class Ctx:
    """Per-scenario helper: the RNG, unique tokens, and vehicle factories."""

    def __init__(self, rng: np.random.Generator, m: Map | None = None) -> None:
        self.rng = rng
        self.map: Map | None = m
        self._count: dict[str, int] = {}

    def token(self, prefix: str) -> str:
        """A new unique track token ``f"{prefix}_{k:03d}"``."""
        k = self._count.get(prefix, 0)
        self._count[prefix] = k + 1
        return f"{prefix}_{k:03d}"

    @property
    def m(self) -> Map:
        """The map (set before building vehicles)."""
        if self.map is None:
            raise RuntimeError("Ctx.map is not set")
        return self.map

    def driver(self, **over: float) -> Driver:
        """A random ordinary driver."""
        r = self.rng
        kw: dict[str, Any] = dict(
            accel_mps2=r.uniform(1.2, 2.0), decel_mps2=r.uniform(1.8, 2.6),
            headway_s=r.uniform(1.0, 1.7), min_gap_m=r.uniform(1.5, 2.5),
            speed_factor=r.uniform(0.85, 1.02), lat_accel_mps2=r.uniform(2.2, 3.2),
        )
        kw.update(over)
        return Driver(**kw)

    def car_size(self) -> tuple[float, float]:
        """(length, width) of a passenger car."""
        return float(self.rng.uniform(4.3, 5.2)), float(self.rng.uniform(1.8, 2.0))

    def long_size(self) -> tuple[float, float]:
        """(length, width) of a bus or truck."""
        return float(self.rng.uniform(10.0, 16.0)), float(self.rng.uniform(2.45, 2.6))

    def vehicle(
        self,
        lanes: Sequence[str],
        s_m: float,
        v_mps: float | None = None,
        *,
        size: tuple[float, float] | None = None,
        driver: Driver | None = None,
        change: tuple[Sequence[str], float, float] | None = None,
        prefix: str = "veh",
        **kw: Any,
    ) -> Vehicle:
        """A vehicle on a lane sequence (optionally changing into a parallel one).

        ``v_mps`` defaults to the driver's desired speed at the start; light stops are taken
        from the signalised connectors of the lanes.
        """
        m = self.m
        path = lane_sequence_path(m, lanes)
        lane_lists: list[Sequence[str]] = [lanes]
        if change is not None:
            target, s0, s1 = change
            path = blend_paths(path, lane_sequence_path(m, target), s0, s1)
            lane_lists.append(target)
        limits = _path_limits(m, path, lane_lists)
        drv = driver or self.driver()
        length, width = size or self.car_size()
        if v_mps is None:
            v_mps = float(np.interp(s_m, path.s, limits)) * drv.speed_factor
        stops = light_stops(m, path, [lane for seq in lane_lists for lane in seq])
        return Vehicle(
            token=self.token(prefix), path=path, speed_limit_mps=limits, length_m=length,
            width_m=width, s_m=s_m, v_mps=v_mps, driver=drv, light_stops=stops,
            lanes=tuple(dict.fromkeys(lane for seq in lane_lists for lane in seq)), **kw,
        )

    def stream(
        self,
        lanes: Sequence[str],
        s_from: float,
        s_to: float,
        *,
        spacing: tuple[float, float] = (14.0, 30.0),
        avoid: Sequence[tuple[float, float]] = (),
        v_mps: float | None = None,
        long_share: float = 0.0,
        max_count: int = 12,
        **kw: Any,
    ) -> list[Vehicle]:
        """Vehicles along a lane sequence between two arc lengths (gaps ``spacing``, bumper to
        bumper), leaving the ``avoid`` ranges free; placed from the far end backwards."""
        out: list[Vehicle] = []
        s = s_to
        while s > s_from and len(out) < max_count:
            size = self.long_size() if self.rng.uniform() < long_share else self.car_size()
            centre = s - size[0] / 2
            if centre - size[0] / 2 < s_from:
                break
            if not any(lo - size[0] / 2 < centre < hi + size[0] / 2 for lo, hi in avoid):
                out.append(self.vehicle(lanes, centre, v_mps, size=size, **kw))
            s = centre - size[0] / 2 - self.rng.uniform(*spacing)
        return out


def _path_limits(m: Map, path: Path, lane_lists: Sequence[Sequence[str]]) -> FloatArray:
    """Speed limit at each path vertex: that of the lane the vertex projects into.

    For a blend into a second sequence, the first sequence applies up to where the path
    comes within 1 m of the second one.
    """
    base = sequence_limits(m, lane_lists[0], path.s)
    if len(lane_lists) == 1:
        return base
    target = lane_sequence_path(m, lane_lists[1])
    fr = target.frenet(path.xy)
    on_target = np.abs(fr[:, 1]) < 1.0
    switched = np.maximum.accumulate(on_target)
    return np.where(switched, sequence_limits(m, lane_lists[1], fr[:, 0]), base)


def sequence_limits(m: Map, lanes: Sequence[str], s: FloatArray, default: float = 15.0
                    ) -> FloatArray:
    """Speed limit at arc lengths ``s`` along the concatenated baselines of ``lanes``."""
    starts = np.concatenate([[0.0], np.cumsum([m.lanes[i].baseline.length for i in lanes])])
    limits = np.array([m.lanes[i].speed_limit_mps or default for i in lanes])
    k = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(lanes) - 1)
    return limits[k]


def light_stops(m: Map, path: Path, lanes: Sequence[str]) -> tuple[tuple[float, str], ...]:
    """``(s_m, connector_id)`` where ``path`` enters each signalised connector of ``lanes``."""
    out = []
    for lane_id in dict.fromkeys(lanes):
        lane = m.lanes[lane_id]
        if lane.is_connector and lane.has_traffic_light:
            s = float(path.project(lane.baseline.xy[0]))
            if np.hypot(*(path.interpolate(s)[:2] - lane.baseline.xy[0])) < 1.0:
                out.append((s, lane_id))
    return tuple(out)


# ================================================================================ light plans
GREEN, YELLOW, RED = TrafficLightStatus.GREEN, TrafficLightStatus.YELLOW, TrafficLightStatus.RED
YELLOW_S = 3.0
ALL_RED_S = 1.0


@dataclass(frozen=True)
class Phase:
    """A signal phase: the movements ``(arm_in, arm_out)`` that have green, and for how long."""

    movements: frozenset[tuple[str, str]]
    green_s: float


def phases_4way(green_s: Sequence[float]) -> list[Phase]:
    """The standard 4-phase cycle: N/S through and right, N/S left, E/W through and right,
    E/W left (protected lefts, so no two green movements cross)."""
    def moves(arms: tuple[str, str], kinds: tuple[str, ...]) -> frozenset[tuple[str, str]]:
        from llm_assist.scenarios.builtin.maps import turn_type

        return frozenset(
            (a, o) for a in arms for o in ARMS if o != a and turn_type(a, o) in kinds
        )

    return [
        Phase(moves(("N", "S"), ("STRAIGHT", "RIGHT")), green_s[0]),
        Phase(moves(("N", "S"), ("LEFT",)), green_s[1]),
        Phase(moves(("E", "W"), ("STRAIGHT", "RIGHT")), green_s[2]),
        Phase(moves(("E", "W"), ("LEFT",)), green_s[3]),
    ]


def phase_of(arm_in: str, arm_out: str) -> int:
    """Index of the standard phase that serves a movement."""
    from llm_assist.scenarios.builtin.maps import turn_type

    left = turn_type(arm_in, arm_out) == "LEFT"
    return (0 if arm_in in ("N", "S") else 2) + (1 if left else 0)


def signal_plan(
    ix: IntersectionInfo, phases: Sequence[Phase], anchor_phase: int, anchor_green_s: float,
    num_samples: int = NUM_SAMPLES, dt_s: float = DT_S,
) -> tuple[tuple[str, ...], npt.NDArray[np.int8]]:
    """Statuses of every signalised connector over time for a cyclic phase plan.

    ``anchor_phase``'s green starts at ``anchor_green_s`` (seconds from the first sample; may
    be negative or beyond the scenario); every green is followed by 3 s yellow and 1 s all-red.

    Returns:
        The connector ids and the ``(T, M)`` status codes.
    """
    ids: list[str] = []
    movement_of: list[tuple[str, str]] = []
    for mv, conns in ix.connectors.items():
        for c in conns:
            ids.append(c)
            movement_of.append(mv)
    starts = []
    t = 0.0
    for ph in phases:
        starts.append(t)
        t += ph.green_s + YELLOW_S + ALL_RED_S
    period = t
    times = np.arange(num_samples) * dt_s
    tau = np.mod(times - anchor_green_s + starts[anchor_phase], period)
    status = np.full((num_samples, len(ids)), RED, np.int8)
    for k, ph in enumerate(phases):
        rel = tau - starts[k]
        green = (rel >= 0) & (rel < ph.green_s)
        yellow = (rel >= ph.green_s) & (rel < ph.green_s + YELLOW_S)
        cols = np.array([j for j, mv in enumerate(movement_of) if mv in ph.movements], np.intp)
        if cols.size:
            status[np.ix_(np.flatnonzero(green), cols)] = GREEN
            status[np.ix_(np.flatnonzero(yellow), cols)] = YELLOW
    return tuple(ids), status


def green_window(status: npt.NDArray[np.int8], ids: Sequence[str], conn: str) -> FloatArray:
    """Times [s] at which a connector is green."""
    col = list(ids).index(conn)
    return np.asarray(np.flatnonzero(status[:, col] == GREEN) * DT_S, dtype=np.float64)


# ===================================================================================== realise
@dataclass(frozen=True)
class Realised:
    """A built scenario and its simulation (for diagnostics)."""

    scenario: Scenario
    result: traffic_sim.SimResult


def ego_vehicle(spec: Spec) -> Vehicle:
    """The expert as simulation vehicle 0."""
    lanes = list(spec.ego.lanes)
    return Vehicle(
        token="ego", path=spec.ego.path, speed_limit_mps=spec.ego.speed_limit_mps,
        length_m=PACIFICA.length_m, width_m=PACIFICA.width_m, s_m=spec.ego_s_m,
        v_mps=spec.ego_v_mps, driver=spec.ego_driver,
        light_stops=light_stops(spec.map, spec.ego.path, lanes), stop_signs=spec.ego_stop_signs,
        holds=spec.ego_holds, essential=True, center_offset_m=PACIFICA.rear_axle_to_center_m,
        lanes=tuple(lanes), speed_scale=spec.ego_speed_scale,
    )


def realise(
    spec: Spec, *, token: str, scenario_type: str, metadata: dict[str, Any],
    max_rounds: int = 4,
) -> Realised:
    """Simulate a plan and package it as a ``Scenario`` (raises ``PlanRejected``)."""
    t_n = NUM_SAMPLES
    m = spec.map
    ids = spec.light_ids
    status = (spec.light_status if spec.light_status is not None
              else np.zeros((t_n, 0), np.int8))
    vehicles = [ego_vehicle(spec), *spec.vehicles]
    fixed = list(spec.fixed)
    for _ in range(max_rounds):
        res = traffic_sim.simulate(vehicles, fixed, ids, status, t_n, lane_map=m)
        states, valid, essential = _all_objects(res, vehicles, fixed)
        drop = _collisions_to_drop(states, valid, essential)
        if not drop:
            break
        keep_v = [v for k, v in enumerate(vehicles) if k not in drop]
        keep_f = [f for k, f in enumerate(fixed) if k + len(vehicles) not in drop]
        vehicles, fixed = keep_v, keep_f
    else:
        raise PlanRejected("collisions remain after dropping vehicles")
    ego = ego_states(spec.ego, res.s[:, 0], res.v[:, 0], res.a[:, 0])
    _check_comfort(ego)
    _check_drivable(m, ego)
    tracks = _tracks(res, vehicles, fixed)
    end = res.s[-1, 0]
    start = res.s[NUM_HISTORY_SAMPLES, 0]
    route = route_roadblocks(m, spec.ego, start, end)
    meta = dict(metadata)
    meta["description"] = spec.description
    meta.update(spec.details)
    scenario = Scenario(
        token=token, scenario_type=scenario_type, log_name="builtin", map=m,
        route_roadblock_ids=route, mission_goal=ego[-1, :3].copy(),
        time_us=uniform_time_axis(t_n, EPOCH_US), ego_states=ego, tracks=tracks,
        traffic_lights=TrafficLights(tuple(ids), status.astype(np.int8)),
        num_history=NUM_HISTORY_SAMPLES, vehicle=PACIFICA, metadata=meta,
    )
    check = spec.check or situations.PREDICATES.get(scenario_type)
    if check is not None and not check(scenario):
        raise PlanRejected("the defining situation did not occur")
    return Realised(scenario, res)


def _all_objects(
    res: traffic_sim.SimResult, vehicles: Sequence[Vehicle], fixed: Sequence[FixedObject]
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    states = np.concatenate(
        [res.states, np.stack([f.states for f in fixed], 1) if fixed
         else np.zeros((res.states.shape[0], 0, len(AgentIndex)))], 1)
    valid = np.concatenate(
        [res.alive, np.stack([f.valid for f in fixed], 1) if fixed
         else np.zeros((res.alive.shape[0], 0), bool)], 1)
    essential = np.array([v.essential for v in vehicles] + [f.essential for f in fixed], bool)
    return states, valid, essential


def _collisions_to_drop(
    states: FloatArray, valid: npt.NDArray[np.bool_], essential: npt.NDArray[np.bool_]
) -> set[int]:
    """Indices to remove so that no two boxes overlap (ego: with ``EGO_MARGIN_M``)."""
    drop: set[int] = set()
    # Ego (row 0) against everything, with margin.
    ego = states[:, :1]
    others = states[:, 1:]
    hit = collisions.box_overlaps(ego, others, EGO_MARGIN_M / 2) & valid[:, 1:] & valid[:, :1]
    for j in (np.flatnonzero(hit.any(0)) + 1).tolist():
        if essential[j]:
            raise PlanRejected(f"the expert would hit essential object {j}")
        drop.add(j)
    # Static / pedestrian objects never move out of the way: background pairs.
    for _, i0, j0 in collisions.colliding_pairs(states[:, 1:], valid[:, 1:], AGENT_MARGIN_M / 2):
        i, j = int(i0) + 1, int(j0) + 1
        if i in drop or j in drop:
            continue
        if essential[i] and essential[j]:
            raise PlanRejected("two essential objects collide")
        drop.add(j if not essential[j] else i)
    return drop


COMFORT_LIMITS = {"max_accel_mps2": 2.3, "max_decel_mps2": 4.0, "max_lat_accel_mps2": 4.5}
"""A careful driver stays inside nuPlan's comfort bounds (2.40, -4.05, 4.89) with a margin."""


def _check_comfort(ego: FloatArray) -> None:
    ax = ego[:, EgoIndex.ACCELERATION_X]
    ay = np.abs(ego[:, EgoIndex.ACCELERATION_Y])
    if (ax.max() > COMFORT_LIMITS["max_accel_mps2"] or -ax.min() > COMFORT_LIMITS["max_decel_mps2"]
            or ay.max() > COMFORT_LIMITS["max_lat_accel_mps2"]):
        raise PlanRejected("the expert would brake, accelerate or corner uncomfortably hard")


def _check_drivable(m: Map, ego: FloatArray) -> None:
    centre = PACIFICA.rear_axle_to_center(ego[:, :3])
    corners = box_corners(centre, PACIFICA.length_m, PACIFICA.width_m).reshape(-1, 2)
    area = _drivable_union(m)
    inside = shapely.contains_xy(area, corners[:, 0], corners[:, 1])
    if inside.all():
        return
    dist = m.distance_to_drivable_area(corners[~inside])
    if dist.max() > DRIVABLE_TOLERANCE_M:
        raise PlanRejected(f"the expert leaves the drivable area by {dist.max():.2f} m")


def _drivable_union(m: Map) -> shapely.Geometry:
    """The drivable area as one prepared geometry (cached per map)."""
    cached = _DRIVABLE.get(m)
    if cached is None:
        polys = [a.polygon for a in m.layer_objects(Layer.DRIVABLE_AREA).values()]
        cached = shapely.union_all(polys)
        shapely.prepare(cached)
        _DRIVABLE[m] = cached
    return cached


_DRIVABLE: weakref.WeakKeyDictionary[Map, shapely.Geometry] = weakref.WeakKeyDictionary()


def _tracks(res: traffic_sim.SimResult, vehicles: Sequence[Vehicle],
            fixed: Sequence[FixedObject]) -> Tracks:
    tokens: list[str] = []
    types: list[int] = []
    cols: list[FloatArray] = []
    valids: list[npt.NDArray[np.bool_]] = []
    for k, v in enumerate(vehicles[1:], start=1):
        if not res.alive[:, k].any():
            continue
        tokens.append(v.token)
        types.append(int(v.obj_type))
        cols.append(res.states[:, k])
        valids.append(res.alive[:, k])
    for f in fixed:
        if not f.valid.any():
            continue
        tokens.append(f.token)
        types.append(int(f.obj_type))
        cols.append(f.states)
        valids.append(f.valid)
    t_n = res.states.shape[0]
    if not tokens:
        return Tracks.empty(t_n)
    states = np.stack(cols, 1)
    valid = np.stack(valids, 1)
    states = np.where(valid[..., None], states, 0.0)
    return Tracks(tuple(tokens), np.array(types, np.int8), np.ascontiguousarray(states), valid)


def ego_speed(scenario: Scenario) -> FloatArray:
    """Expert speed over the iterations."""
    return np.asarray(scenario.expert_iterations[:, EgoIndex.VELOCITY_X])


def cone(token: str, xy: Sequence[float], heading: float = 0.0) -> FixedObject:
    """A traffic cone (0.5 m square)."""
    return traffic.static_object(token, ObjectType.TRAFFIC_CONE, (xy[0], xy[1], heading), 0.5,
                                 0.5, NUM_SAMPLES)
