"""Tiny hand-built maps and scenarios for unit tests (a few lines each, no data files)."""

from __future__ import annotations

import numpy as np
import shapely

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights, uniform_time_axis

LANE_WIDTH_M = 3.5


def _lane(lane_id: str, rb: str, x0: float, x1: float, y: float, *, index: int = 0,
          connector: bool = False, incoming: tuple[str, ...] = (), outgoing: tuple[str, ...] = (),
          speed: float | None = 15.0, stop_lines: tuple[str, ...] = ()) -> Lane:
    base = Path(np.column_stack([np.arange(x0, x1 + 0.5, 1.0), np.full(int(x1 - x0) + 1, y)]))
    half = LANE_WIDTH_M / 2
    return Lane(lane_id, rb, shapely.box(x0, y - half, x1, y + half), base, base.offset(half),
                base.offset(-half), speed, incoming, outgoing, index, connector, stop_lines,
                "STRAIGHT" if connector else "UNKNOWN")


def straight_road_map() -> Map:
    """Two eastbound lanes (``a0`` left at y=0, ``a1`` right at y=-3.5) on x in [0, 100], a
    signalised connector ``c0`` from ``a0`` into ``b0`` (x in [105, 200])."""
    lanes = [
        _lane("a0", "rb_a", 0, 100, 0.0, outgoing=("c0",)),
        _lane("a1", "rb_a", 0, 100, -3.5, index=1),
        _lane("c0", "rbc_ab", 100, 105, 0.0, connector=True, incoming=("a0",), outgoing=("b0",),
              speed=None, stop_lines=("sl0",)),
        _lane("b0", "rb_b", 105, 200, 0.0, incoming=("c0",), speed=10.0),
    ]
    rbs = [
        Roadblock("rb_a", shapely.box(0, -5.25, 100, 1.75), ("a0", "a1"), outgoing=("rbc_ab",)),
        Roadblock("rbc_ab", shapely.box(100, -1.75, 105, 1.75), ("c0",), ("rb_a",), ("rb_b",),
                  is_connector=True, intersection_id="ix0"),
        Roadblock("rb_b", shapely.box(105, -1.75, 200, 1.75), ("b0",), incoming=("rbc_ab",)),
    ]
    areas = [
        Area("rs_a", Layer.ROAD_SEGMENT, shapely.box(0, -5.25, 100, 1.75)),
        Area("rs_b", Layer.ROAD_SEGMENT, shapely.box(105, -1.75, 200, 1.75)),
        Area("ix0", Layer.INTERSECTION, shapely.box(100, -1.75, 105, 1.75)),
        Area("sl0", Layer.STOP_LINE, shapely.box(99, -1.75, 100, 1.75), "TRAFFIC_LIGHT"),
        Area("cw0", Layer.CROSSWALK, shapely.box(60, -5.25, 64, 1.75)),
    ]
    return Map.build("straight", lanes, rbs, areas)


def simple_scenario(num_iterations: int = 150, num_history: int = 20, speed: float = 5.0,
                    token: str = "tiny-0") -> Scenario:
    """The expert drives ``a0`` east at constant speed; a lead car 30 m ahead at the same speed;
    the connector light is red for the first half, then green."""
    t = num_history + num_iterations
    ego = np.zeros((t, len(EgoIndex)))
    ego[:, EgoIndex.X] = 5.0 + speed * 0.1 * np.arange(t)
    ego[:, EgoIndex.VELOCITY_X] = speed
    states = np.zeros((t, 2, len(AgentIndex)))
    states[:, 0, AgentIndex.X] = ego[:, EgoIndex.X] + 30.0
    states[:, 0, AgentIndex.LENGTH], states[:, 0, AgentIndex.WIDTH] = 4.6, 1.9
    states[:, 0, AgentIndex.VELOCITY_X] = speed
    states[:, 1, AgentIndex.X], states[:, 1, AgentIndex.Y] = 50.0, -3.5
    states[:, 1, AgentIndex.LENGTH], states[:, 1, AgentIndex.WIDTH] = 0.5, 0.5
    valid = np.ones((t, 2), bool)
    valid[:10, 1] = False
    tl = np.full((t, 1), TrafficLightStatus.RED, np.int8)
    tl[t // 2 :] = TrafficLightStatus.GREEN
    return Scenario(
        token=token, scenario_type="following_lane_with_lead", log_name="tiny",
        map=straight_road_map(), route_roadblock_ids=("rb_a", "rbc_ab", "rb_b"),
        mission_goal=ego[-1, :3].copy(), time_us=uniform_time_axis(t, 1_000_000),
        ego_states=ego,
        tracks=Tracks(("lead", "cone"), np.array([ObjectType.VEHICLE, ObjectType.TRAFFIC_CONE],
                                                 np.int8), states, valid),
        traffic_lights=TrafficLights(("c0",), tl), num_history=num_history,
        metadata={"note": "unit-test scenario"},
    )
