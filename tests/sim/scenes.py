"""Hand-built scenarios on the tiny straight-road map for the simulator tests."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights, uniform_time_axis
from tests.support.tiny import straight_road_map

T0_US = 1_650_000_000_000_000


def road_scenario(
    *,
    ego_x: float = 60.0,
    ego_y: float = -3.5,
    ego_speed: float = 0.0,
    vehicles: Sequence[tuple[str, float, float, float]] = (),
    objects: Sequence[tuple[str, ObjectType, float, float]] = (),
    light: Sequence[TrafficLightStatus] | TrafficLightStatus = TrafficLightStatus.GREEN,
    num_iterations: int = 150,
    num_history: int = 20,
    token: str = "road",
) -> Scenario:
    """The expert drives east at a constant speed from ``(ego_x, ego_y)`` (iteration 0).

    Args:
        vehicles: ``(token, x, y, speed)`` of vehicles logged driving east at constant speed.
        objects: ``(token, type, x, y)`` of standing objects (0.6 m boxes).
        light: Status of connector ``c0`` per iteration (or one status for all).
    """
    t = num_history + num_iterations
    time_s = 0.1 * (np.arange(t) - num_history)
    ego = np.zeros((t, len(EgoIndex)))
    ego[:, EgoIndex.X] = ego_x + ego_speed * time_s
    ego[:, EgoIndex.Y] = ego_y
    ego[:, EgoIndex.VELOCITY_X] = ego_speed
    n = len(vehicles) + len(objects)
    states = np.zeros((t, n, len(AgentIndex)))
    types = []
    tokens = []
    for j, (tok, x, y, v) in enumerate(vehicles):
        states[:, j, AgentIndex.X] = x + v * time_s
        states[:, j, AgentIndex.Y] = y
        states[:, j, AgentIndex.LENGTH], states[:, j, AgentIndex.WIDTH] = 4.6, 1.9
        states[:, j, AgentIndex.VELOCITY_X] = v
        tokens.append(tok)
        types.append(ObjectType.VEHICLE)
    for j, (tok, kind, x, y) in enumerate(objects, start=len(vehicles)):
        states[:, j, AgentIndex.X], states[:, j, AgentIndex.Y] = x, y
        states[:, j, AgentIndex.LENGTH] = states[:, j, AgentIndex.WIDTH] = 0.6
        tokens.append(tok)
        types.append(kind)
    if isinstance(light, TrafficLightStatus):
        status = np.full((t, 1), light, np.int8)
    else:
        status = np.full((t, 1), light[-1], np.int8)
        status[num_history : num_history + len(light), 0] = np.array(light, np.int8)
        status[:num_history, 0] = light[0]
    return Scenario(
        token=token, scenario_type="unit_test", log_name="tests", map=straight_road_map(),
        route_roadblock_ids=("rb_a", "rbc_ab", "rb_b"), mission_goal=ego[-1, :3].copy(),
        time_us=uniform_time_axis(t, T0_US), ego_states=ego,
        tracks=Tracks(tuple(tokens), np.array(types, np.int8), states, np.ones((t, n), bool)),
        traffic_lights=TrafficLights(("c0",), status), num_history=num_history,
    )
