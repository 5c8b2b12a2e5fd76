"""Hand-built scenes for threshold tests: a straight road and constant-motion actors.

Road (x in [0, 300]): eastbound lanes ``e0`` (centre y = 0, left) and ``e1`` (y = -3.5) in
roadblock ``rb_e``, westbound lane ``w0`` (y = 3.5, baseline running west) in ``rb_w``; one road
segment over y in [-5.25, 5.25] (no shoulder); speed limit 15 m/s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S
from llm_assist.metrics import MetricsConfig, ScenarioEvaluation, evaluate_history
from llm_assist.metrics.config import CLOSED_LOOP
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights, uniform_time_axis

H = 149
"""History samples of every scene (the expert has H + 1 states)."""
T0_US = 1_000_000
HALF_LANE_M = 1.75
ROAD_EDGE_Y = -5.25
"""Right edge of the road (and of lane e1)."""


def _lane(lane_id: str, rb: str, y: float, *, westbound: bool = False, index: int = 0,
          speed: float | None = 15.0) -> Lane:
    xs = np.arange(0.0, 301.0, 1.0)
    if westbound:
        xs = xs[::-1]
    base = Path(np.column_stack([xs, np.full(len(xs), y)]))
    return Lane(lane_id, rb, shapely.box(0, y - HALF_LANE_M, 300, y + HALF_LANE_M), base,
                base.offset(HALF_LANE_M), base.offset(-HALF_LANE_M), speed, index=index)


def road_map(speed_limit: float | None = 15.0) -> Map:
    """The straight three-lane road."""
    lanes = [_lane("e0", "rb_e", 0.0, speed=speed_limit),
             _lane("e1", "rb_e", -3.5, index=1, speed=speed_limit),
             _lane("w0", "rb_w", 3.5, westbound=True, speed=speed_limit)]
    rbs = [Roadblock("rb_e", shapely.box(0, -5.25, 300, 1.75), ("e0", "e1")),
           Roadblock("rb_w", shapely.box(0, 1.75, 300, 5.25), ("w0",))]
    areas = [Area("rs", Layer.ROAD_SEGMENT, shapely.box(0, -5.25, 300, 5.25))]
    return Map.build("straight3", lanes, rbs, areas)


def ego_motion(n: int, x0: float, y0: float, speed: float, *, heading: float = 0.0,
               accel: float = 0.0, lateral_accel: float = 0.0, yaw_rate: float = 0.0,
               yaw_accel: float = 0.0) -> np.ndarray:
    """``(n, 11)`` rear-axle states moving along a fixed heading with constant acceleration
    (the kinematic fields are set as given; the pose does not turn unless ``yaw_rate`` /
    ``yaw_accel`` are set, which only rotate the heading)."""
    t = DT_S * np.arange(n)
    s = speed * t + 0.5 * accel * t**2
    states = np.zeros((n, len(EgoIndex)))
    states[:, EgoIndex.X] = x0 + s * np.cos(heading)
    states[:, EgoIndex.Y] = y0 + s * np.sin(heading)
    states[:, EgoIndex.HEADING] = heading + yaw_rate * t + 0.5 * yaw_accel * t**2
    states[:, EgoIndex.VELOCITY_X] = speed + accel * t
    states[:, EgoIndex.ACCELERATION_X] = accel
    states[:, EgoIndex.ACCELERATION_Y] = lateral_accel
    states[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate + yaw_accel * t
    states[:, EgoIndex.ANGULAR_ACCELERATION] = yaw_accel
    return states


@dataclass(frozen=True)
class Actor:
    """One tracked object: ``states (H, 7)`` (box centre, map-frame velocity) and validity."""

    token: str
    type: ObjectType
    states: np.ndarray
    valid: np.ndarray | None = None


def actor(token: str, kind: ObjectType, x0: float, y0: float, speed: float, *,
          heading: float = 0.0, vy: float = 0.0, length: float = 4.6, width: float = 1.9,
          n: int = H) -> Actor:
    """An object moving at constant velocity (speed along ``heading`` plus ``vy`` sideways in
    the map frame; the box heading stays ``heading``)."""
    t = DT_S * np.arange(n)
    st = np.zeros((n, len(AgentIndex)))
    st[:, AgentIndex.X] = x0 + speed * np.cos(heading) * t
    st[:, AgentIndex.Y] = y0 + speed * np.sin(heading) * t + vy * t
    st[:, AgentIndex.HEADING] = heading
    st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH] = length, width
    st[:, AgentIndex.VELOCITY_X] = speed * np.cos(heading)
    st[:, AgentIndex.VELOCITY_Y] = speed * np.sin(heading) + vy
    return Actor(token, kind, st)


def _tracks(actors: Sequence[Actor], n: int) -> Tracks:
    if not actors:
        return Tracks.empty(n)
    states = np.stack([a.states for a in actors], axis=1)
    valid = np.stack([np.ones(n, bool) if a.valid is None else a.valid for a in actors], axis=1)
    types = np.array([a.type for a in actors], np.int8)
    return Tracks(tuple(a.token for a in actors), types, states, valid)


def scene(ego: np.ndarray, actors: Sequence[Actor] = (), *, expert: np.ndarray | None = None,
          map_: Map | None = None, token: str = "hand") -> tuple[SimulationHistory, Scenario]:
    """A history (``ego``: H states) and its scenario (expert: ``expert`` or the ego run
    extrapolated by one sample, i.e. a log replay)."""
    n = len(ego)
    if expert is None:
        nxt = ego[-1].copy()
        nxt[EgoIndex.X] += (ego[-1, EgoIndex.X] - ego[-2, EgoIndex.X])
        nxt[EgoIndex.Y] += (ego[-1, EgoIndex.Y] - ego[-2, EgoIndex.Y])
        expert = np.vstack([ego, nxt])
    m = len(expert)
    padded = [Actor(a.token, a.type, np.vstack([a.states, a.states[-1:]]),
                    None if a.valid is None else np.append(a.valid, a.valid[-1])) for a in actors]
    scenario = Scenario(
        token=token, scenario_type="hand_built", log_name="tests", map=map_ or road_map(),
        route_roadblock_ids=("rb_e",), mission_goal=expert[-1, :3].copy(),
        time_us=uniform_time_axis(m, T0_US), ego_states=expert, tracks=_tracks(padded, m),
        traffic_lights=TrafficLights.empty(m), num_history=0)
    history = SimulationHistory(
        scenario_token=token, scenario_type="hand_built", planner_name="hand", mode="nonreactive",
        time_us=uniform_time_axis(n, T0_US), ego_states=ego, tracks=_tracks(actors, n),
        traffic_lights=TrafficLights.empty(n),
        trajectories=tuple(np.zeros((0, len(EgoIndex))) for _ in range(n)),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in range(n)),
        planner_runtime_s=np.zeros(n))
    return history, scenario


def evaluate(ego: np.ndarray, actors: Sequence[Actor] = (), *, expert: np.ndarray | None = None,
             map_: Map | None = None, config: MetricsConfig = CLOSED_LOOP) -> ScenarioEvaluation:
    """Build a scene and evaluate it."""
    history, scenario = scene(ego, actors, expert=expert, map_=map_)
    return evaluate_history(history, scenario, config)
