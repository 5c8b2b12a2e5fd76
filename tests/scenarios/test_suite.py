"""The built-in suite: determinism, files, and what every expert log must satisfy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex
from llm_assist.core.units import NUM_HISTORY_SAMPLES, NUM_ITERATIONS
from llm_assist.scenarios import (
    ALL_TYPES,
    HARD_TYPES,
    SCENARIO_TYPES,
    generate_scenario,
    generate_suite,
    scenario_token,
    suite_plan,
)
from llm_assist.scenarios.builtin import situations
from llm_assist.world.files import load_scenario, save_scenario, scenario_equal, scenario_to_bytes
from llm_assist.world.map import Layer
from tests.scenarios import checks

VAL14 = {
    "starting_left_turn", "starting_right_turn",
    "starting_straight_traffic_light_intersection_traversal", "stopping_with_lead",
    "high_lateral_acceleration", "high_magnitude_speed", "low_magnitude_speed",
    "traversing_pickup_dropoff", "waiting_for_pedestrian_to_cross", "behind_long_vehicle",
    "stationary_in_traffic", "near_multiple_vehicles", "changing_lane", "following_lane_with_lead",
}
PER_TYPE = 3


@pytest.fixture(scope="module")
def sampled() -> list:
    """3 scenarios of every type (Val14 and hard), generated once for this module."""
    return generate_suite(per_type=PER_TYPE, seed=0)


def test_type_lists() -> None:
    assert set(SCENARIO_TYPES) == VAL14
    assert len(HARD_TYPES) >= 6
    assert not set(HARD_TYPES) & VAL14
    assert len(suite_plan(20)) == 20 * (14 + len(HARD_TYPES))
    assert len(suite_plan(20, hard=False)) == 280
    assert len(suite_plan(2, hard_per_type=5)) == 28 + 5 * len(HARD_TYPES)
    with pytest.raises(ValueError, match="unknown scenario type"):
        suite_plan(1, types=["no_such_type"])
    with pytest.raises(ValueError, match="unknown built-in scenario type"):
        generate_scenario("no_such_type")


def test_identity_and_layout(sampled: list) -> None:
    assert len(sampled) == PER_TYPE * len(ALL_TYPES)
    tokens = [s.token for s in sampled]
    assert len(set(tokens)) == len(tokens)
    for k, s in enumerate(sampled):
        name, index = ALL_TYPES[k // PER_TYPE], k % PER_TYPE
        assert s.scenario_type == name
        assert s.token == scenario_token(name, 0, index) == f"{name}-0-{index:03d}"
        assert s.log_name == "builtin"
        assert s.num_samples == NUM_HISTORY_SAMPLES + NUM_ITERATIONS == 170
        assert s.num_history == 20
        assert np.all(np.diff(s.time_us) == 100_000)
        md = s.metadata
        assert md["seed"] == 0 and md["index"] == index and md["hard"] == (name in HARD_TYPES)
        assert isinstance(md["generator"], str) and isinstance(md["description"], str)
        np.testing.assert_array_equal(s.mission_goal, s.ego_states[-1, :3])
        assert s.route_roadblock_ids
        assert set(s.traffic_lights.connector_ids) <= set(s.map.traffic_light_connectors)


def test_expert_is_collision_free(sampled: list) -> None:
    bad = {s.token: checks.collisions(s)[:3] for s in sampled if checks.collisions(s)}
    assert not bad, bad
    # And it keeps a real margin, not just no overlap.
    assert min(checks.min_clearance(s) for s in sampled) > 0.2


def test_expert_stays_on_the_drivable_area(sampled: list) -> None:
    worst = {s.token: checks.max_off_drivable(s) for s in sampled}
    assert max(worst.values()) < 0.1, {k: v for k, v in worst.items() if v >= 0.1}


def test_expert_obeys_speed_limits_and_red_lights(sampled: list) -> None:
    over = {s.token: checks.speed_excess(s) for s in sampled}
    assert max(over.values()) < 0.2, {k: v for k, v in over.items() if v >= 0.2}
    red = {s.token: checks.red_light_violations(s) for s in sampled}
    assert not any(red.values()), {k: v for k, v in red.items() if v}


def test_expert_kinematics_are_consistent(sampled: list) -> None:
    for s in sampled:
        r = checks.kinematic_residuals(s)
        assert r["speed_m"] < 0.01, (s.token, r)
        assert r["heading_rad"] < 2e-3, (s.token, r)
        assert r["accel_mps"] < 1e-9, (s.token, r)
        assert r["lateral_mps2"] < 1e-9 and r["yaw_rate_radps"] < 1e-9, (s.token, r)
        assert r["side_slip_mps"] == 0.0
        e = s.expert_iterations
        assert np.all(e[:, EgoIndex.VELOCITY_X] >= 0.0)
        # A careful driver: comfortable accelerations (nuPlan's comfort bounds).
        assert e[:, EgoIndex.ACCELERATION_X].max() < 2.4, s.token
        assert e[:, EgoIndex.ACCELERATION_X].min() > -4.05, s.token
        assert np.abs(e[:, EgoIndex.ACCELERATION_Y]).max() < 4.89, s.token


def test_route_follows_the_expert(sampled: list) -> None:
    for s in sampled:
        route = [s.map.roadblocks[r] for r in s.route_roadblock_ids]
        start = s.initial_ego_state[:2]
        dist0 = min(rb.polygon.distance(_pt(start)) for rb in route)
        assert dist0 < 0.5, s.token
        end = s.ego_states[-1, :2]
        assert min(rb.polygon.distance(_pt(end)) for rb in route) < 0.5, s.token
        # Consecutive route entries are connected in the roadblock graph.
        for a, b in itertools.pairwise(route):
            assert b.id in a.outgoing, (s.token, a.id, b.id)


def _pt(xy: np.ndarray):
    import shapely

    return shapely.Point(float(xy[0]), float(xy[1]))


@pytest.mark.parametrize("name", ALL_TYPES)
def test_defining_situation_occurs(sampled: list, name: str) -> None:
    scenarios = [s for s in sampled if s.scenario_type == name]
    assert len(scenarios) == PER_TYPE
    pred = situations.PREDICATES[name]
    assert all(pred(s) for s in scenarios), [s.token for s in scenarios if not pred(s)]


def test_situations_are_specific(sampled: list) -> None:
    """Predicates are not trivially true: each holds for few scenarios of unrelated types."""
    by_type = {n: [s for s in sampled if s.scenario_type == n] for n in ALL_TYPES}
    strict = ["stationary_in_traffic", "high_magnitude_speed", "low_magnitude_speed",
              "behind_long_vehicle", "waiting_for_pedestrian_to_cross",
              "hard_cones_intruding_lane", "hard_stopped_vehicle_blocking_lane",
              "hard_cross_traffic_running_red", "hard_pedestrian_stepping_out"]
    for name in strict:
        others = [s for n, ss in by_type.items() if n != name for s in ss]
        hits = sum(situations.PREDICATES[name](s) for s in others)
        assert hits <= 0.1 * len(others), (name, hits)


def test_type_specific_contents(sampled: list) -> None:
    for s in sampled:
        t = s.scenario_type
        if t == "traversing_pickup_dropoff":
            assert s.map.areas[Layer.CARPARK_AREA]
        if t == "behind_long_vehicle":
            assert (s.tracks.states[..., 3][s.tracks.valid] >= 8.0).any()
        if t == "changing_lane":
            assert situations.changing_lane(s)
        if t in ("starting_straight_traffic_light_intersection_traversal",
                 "hard_cross_traffic_running_red"):
            assert s.traffic_lights.connector_ids and s.map.areas[Layer.INTERSECTION]


def test_hard_scenarios_defeat_default_pdm_paths(sampled: list) -> None:
    """The static obstacles block PDM's centerline and both default +-1 m offsets, yet the
    expert passes them (collision-free, checked above) with a larger lateral offset."""
    for s in sampled:
        if s.scenario_type == "hard_cones_intruding_lane":
            assert situations.cones_block_default_paths(s)
            path, _ = situations.pdm_centerline(s)
            lat = np.abs(path.frenet(s.ego_states[:, :2])[:, 1])
            assert lat.max() > 1.5, s.token
        if s.scenario_type == "hard_stopped_vehicle_blocking_lane":
            assert situations.stopped_vehicle_blocks_default_paths(s)


def test_deterministic_and_byte_identical(tmp_path) -> None:
    for name in ("starting_left_turn", "hard_cones_intruding_lane", "near_multiple_vehicles"):
        a = generate_scenario(name, 1, seed=7)
        b = generate_scenario(name, 1, seed=7)
        assert scenario_to_bytes(a) == scenario_to_bytes(b)
        pa = save_scenario(a, tmp_path / "a")
        pb = save_scenario(b, tmp_path / "b")
        assert pa.read_bytes() == pb.read_bytes()
        c = generate_scenario(name, 1, seed=8)
        assert scenario_to_bytes(c) != scenario_to_bytes(a)
        assert c.token != a.token


def test_files_reload_to_equal_objects(sampled: list, tmp_path) -> None:
    for s in sampled[::7]:
        back = load_scenario(save_scenario(s, tmp_path))
        assert scenario_equal(s, back)
        assert back.metadata == s.metadata


def test_workers_give_the_same_suite() -> None:
    types = ["following_lane_with_lead", "hard_stopped_vehicle_blocking_lane"]
    one = generate_suite(per_type=2, seed=3, types=types, workers=1)
    two = generate_suite(per_type=2, seed=3, types=types, workers=2)
    assert [scenario_to_bytes(s) for s in one] == [scenario_to_bytes(s) for s in two]
