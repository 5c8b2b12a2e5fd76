"""Route correction, starting lane, Dijkstra centerline (spec §2) and the observation (§3)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.core.indices import ObjectType, TrafficLightStatus
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.pdm.boxes import box_corners_from_rear_axle
from llm_assist.planners.pdm.config import ObservationConfig, RouteConfig, SamplingConfig
from llm_assist.planners.pdm.drivable import build_drivable_area_map
from llm_assist.planners.pdm.observation import build_forecast, overlapping_tokens
from llm_assist.planners.pdm.route import (
    Route,
    RouteError,
    bfs_roadblocks,
    correct_route,
    discrete_centerline,
    lane_dijkstra,
    remove_route_loops,
    starting_lane,
)
from llm_assist.world.map import Map, Roadblock
from tests.planners.pdm.roads import ego_state, observation, straight_road

ROAD = straight_road()
M = ROAD.map
CFG = RouteConfig()


def _lane_at(x: float, y: float, heading: float = 0.0, route: tuple[str, ...] = ROAD.route
             ) -> str | None:
    r = Route.load(M, route)
    ego = ego_state(x, y, heading)
    center, _ = box_corners_from_rear_axle(ego[:3], 1.461, 2.588, 1.1485)
    dm = build_drivable_area_map(M, float(center[0]), float(center[1]), 50.0)
    lane = starting_lane(M, r, dm, ego, PACIFICA)
    return None if lane is None else lane.id


def test_route_load_dedupes_and_rejects_unknown_ids() -> None:
    r = Route.load(M, ("rb_a", "rbc", "rb_a", "rb_b"))
    assert r.roadblock_ids == ("rb_a", "rbc", "rb_b")
    assert r.lane_ids == ("a0", "a1", "c0", "c1", "b0", "b1")
    with pytest.raises(RouteError, match="rb_q"):
        Route.load(M, ("rb_q",))


def test_correction_prepends_when_the_ego_starts_before_the_route() -> None:
    fixed = correct_route(M, Route.load(M, ("rb_b",)), ego_state(50.0)[:3], CFG)
    assert fixed == ("rb_a", "rbc", "rb_b")


def test_correction_bridges_gaps_and_keeps_a_good_route() -> None:
    assert correct_route(M, Route.load(M, ("rb_a", "rb_b")), ego_state(50.0)[:3], CFG) == (
        "rb_a", "rbc", "rb_b")
    assert correct_route(M, Route.load(M, ROAD.route), ego_state(50.0)[:3], CFG) == ROAD.route


def test_bfs_directions() -> None:
    path, found = bfs_roadblocks(M, "rb_a", ["rb_b"], 30)
    assert found and path == ["rb_a", "rbc", "rb_b"]
    path, found = bfs_roadblocks(M, "rb_b", ["rb_a"], 30, forward=False)
    assert found and path == ["rb_a", "rbc", "rb_b"]  # backward paths read in driving order
    path, found = bfs_roadblocks(M, "rb_a", ["rb_w"], 30)
    assert not found and path[0] == "rb_a"


def test_route_loops_are_cut_at_an_overlapping_connector() -> None:
    sq = shapely.box(0, 0, 10, 10)
    m = Map.build("loop", [], [
        Roadblock("c1", sq, (), (), ("r",), True),
        Roadblock("r", shapely.box(10, 0, 20, 10), (), ("c1",), ("c2",)),
        Roadblock("c2", shapely.box(5, 5, 15, 15), (), ("r",), (), True),
    ])
    assert remove_route_loops(m, ["c1", "r", "c2"], 1.0) == ["c1", "r"]
    assert remove_route_loops(m, ["c1", "r", "c2"], 30.0) == ["c1", "r", "c2"]


def test_starting_lane() -> None:
    assert _lane_at(50.0, -1.75) == "a0"
    assert _lane_at(50.0, -5.25) == "a1"
    assert _lane_at(50.0, 1.75, np.pi) == "a0"  # off-route: the nearest route lane
    assert _lane_at(205.0, -1.75) == "c0"


def test_dijkstra_and_raw_centerline() -> None:
    r = Route.load(M, ROAD.route)
    lanes, found = lane_dijkstra(M, M.lanes["a0"], r.lane_id_set, "rb_b")
    assert found and [lane.id for lane in lanes] == ["a0", "c0", "b0"]
    lanes, found = lane_dijkstra(M, M.lanes["a0"], r.lane_id_set, "rb_w")
    assert not found and [lane.id for lane in lanes] == ["a0", "c0", "b0"]  # deepest reached
    poses, lanes = discrete_centerline(M, r, M.lanes["a1"], 30)
    sizes = [len(M.lanes[i].baseline.xy) for i in ("a1", "c1", "b1")]
    assert poses.shape == (sum(sizes), 3)  # raw vertices: shared joints appear twice
    assert poses[0, 0] == 0.0 and np.allclose(poses[:, 1], -5.25)


def _forecast(objects, lights=None, ignored=frozenset(), ego_x: float = 50.0):
    ego = ego_state(ego_x)
    center, _ = box_corners_from_rear_axle(ego[:3], 1.461, 2.588, 1.1485)
    return build_forecast(observation(objects), center, lights or {},
                          Route.load(M, ROAD.route).lane_ids, M, set(ignored),
                          ObservationConfig(), SamplingConfig())


def test_objects_are_filtered_sorted_and_forecast() -> None:
    fc = _forecast([
        ("far", ObjectType.VEHICLE, [150.0, -1.75, 0.0, 4.6, 1.9, 5.0, 0.0]),
        ("near", ObjectType.VEHICLE, [60.0, -1.75, 0.0, 4.6, 1.9, 5.0, 0.0]),
        ("rev", ObjectType.VEHICLE, [70.0, -5.25, 0.0, 4.6, 1.9, -2.0, 0.0]),
        ("cone", ObjectType.TRAFFIC_CONE, [80.0, -3.3, 0.0, 0.5, 0.5, 3.0, 0.0]),
        ("gone", ObjectType.PEDESTRIAN, [55.0, -8.0, 0.0, 0.5, 0.5, 1.0, 0.0]),
    ], ignored={"gone"})
    assert fc.tokens == ("cone", "near", "rev")  # static first, far dropped, ignored dropped
    np.testing.assert_allclose(fc.dxy, [[0.0, 0.0], [5.0, 0.0], [-2.0, 0.0]], atol=1e-12)
    # Translation only, 0.2 s resolution: index 3 uses the forecast at 0.2 s.
    np.testing.assert_allclose(fc.centers_at(3)[1], [61.0, -1.75])
    np.testing.assert_allclose(fc.corners_at(3) - fc.corners, fc.corners_at(2) - fc.corners)
    assert fc.speeds[0] == 0.0  # static objects never move


def test_object_caps() -> None:
    cfg = ObservationConfig(max_vehicles=2)
    objs = [(f"v{i}", ObjectType.VEHICLE, [50.0 + i, -1.75, 0.0, 4.6, 1.9, 0.0, 0.0])
            for i in range(5)]
    ego = ego_state(45.0)
    fc = build_forecast(observation(objs), ego[:2] + [1.461, 0.0], {}, (), M, set(), cfg,
                        SamplingConfig())
    assert fc.tokens == ("v0", "v1")


def test_red_lights_only_on_route_connectors() -> None:
    road = straight_road(signalised=True)
    route = Route.load(road.map, road.route)
    lights = {"c0": TrafficLightStatus.RED, "c1": TrafficLightStatus.GREEN,
              "zz": TrafficLightStatus.RED}
    fc = build_forecast(observation([]), np.array([50.0, -1.75]), lights, route.lane_ids,
                        road.map, set(), ObservationConfig(), SamplingConfig())
    assert fc.red_light_tokens == ("red_light_c0",)
    # Collided ids: boxes on any contact, a red light only when the footprint is inside it.
    _, inside = box_corners_from_rear_axle(np.array([202.0, -1.75, 0.0]), 1.461, 2.588, 1.1485)
    _, across = box_corners_from_rear_axle(np.array([198.0, -1.75, 0.0]), 1.461, 2.588, 1.1485)
    assert overlapping_tokens(fc, inside) == ["red_light_c0"]
    assert overlapping_tokens(fc, across) == []
