"""The PDM scorer (spec §6): aggregation, comfort, direction, ego areas, collisions, TTC."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, ObjectType
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.pdm.boxes import box_corners_from_rear_axle
from llm_assist.planners.pdm.comfort import _savgol_matrix, comfort_checks
from llm_assist.planners.pdm.config import (
    ComfortBounds,
    ObservationConfig,
    SamplingConfig,
    ScorerConfig,
)
from llm_assist.planners.pdm.drivable import build_drivable_area_map
from llm_assist.planners.pdm.observation import build_forecast
from llm_assist.planners.pdm.paths import PDMPath
from llm_assist.planners.pdm.route import Route, lane_discrete_path
from llm_assist.planners.pdm.scorer import (
    EgoAreaIndex,
    aggregate_scores,
    driving_direction_scores,
    ego_areas,
    score,
)
from tests.planners.pdm.roads import observation, straight_road

CFG = ScorerConfig()
ROAD = straight_road()
ROUTE = Route.load(ROAD.map, ROAD.route)
CENTERLINE = PDMPath(np.concatenate([lane_discrete_path(ROAD.map.lanes[i])
                                     for i in ("a0", "c0", "b0")]))


def test_aggregation_multiplies_and_normalises_progress() -> None:
    multi = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0], [1.0, 0.5, 1.0]])
    total, progress = aggregate_scores(multi, np.array([10.0, 10.0, 20.0]),
                                       np.array([1.0, 0.0, 1.0]), np.array([1.0, 1.0, 0.0]), CFG)
    # M = [1, 0.5, 0]; P = progress * M = [10, 5, 0] -> normalised [1, 0.5, 0].
    np.testing.assert_allclose(progress, [1.0, 0.5, 0.0])
    np.testing.assert_allclose(total, [1.0, 0.5 * (5 * 0.5 + 0 + 2) / 12, 0.0])


def test_progress_guard_when_no_proposal_moves() -> None:
    multi = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    total, progress = aggregate_scores(multi, np.array([0.05, 0.0]), np.ones(2), np.ones(2), CFG)
    np.testing.assert_array_equal(progress, [1.0, 0.0])
    np.testing.assert_allclose(total, [1.0, 0.0])
    assert int(np.argmax(np.array([0.5, 0.7, 0.7]))) == 1  # ties: the lowest index wins


def test_savgol_window_41_is_a_global_quadratic_fit() -> None:
    """§12: window 41, poly 2, 'interp' on 41 samples = the global quadratic fit (and its
    derivative)."""
    t = np.arange(41) * 0.1
    y = np.random.default_rng(0).normal(size=41)
    fit = np.polyfit(t, y, 2)
    np.testing.assert_allclose(y @ _savgol_matrix(41, 41, 2, 0, 1.0).T, np.polyval(fit, t),
                               atol=1e-12)
    np.testing.assert_allclose(y @ _savgol_matrix(41, 41, 2, 1, 0.1).T,
                               np.polyval(np.polyder(fit), t), atol=1e-10)


def _states(n: int, speed: float = 10.0, accel: float = 0.0, y: float = -1.75,
            x0: float = 20.0) -> np.ndarray:
    t = np.arange(41) * 0.1
    s = np.zeros((n, 41, 11))
    s[..., EgoIndex.X] = x0 + speed * t + 0.5 * accel * t**2
    s[..., EgoIndex.Y] = y
    s[..., EgoIndex.VELOCITY_X] = speed + accel * t
    s[..., EgoIndex.ACCELERATION_X] = accel
    return s


def test_comfort_checks() -> None:
    ok = comfort_checks(_states(1, accel=-2.0), 0.1, ComfortBounds())
    assert ok.all()
    hard = comfort_checks(_states(1, accel=-4.5), 0.1, ComfortBounds())
    assert not hard[0, 0] and hard[0, 1:].all()  # only the longitudinal acceleration
    s = _states(1)
    s[0, 20:, EgoIndex.HEADING] = 0.5  # a heading step: yaw rate over 0.95 rad/s
    assert not comfort_checks(s, 0.1, ComfortBounds())[0, 5]


def test_driving_direction_sums_contiguous_oncoming_runs() -> None:
    centers = np.zeros((3, 41, 2))
    centers[:, :, 0] = np.arange(41) * 0.1  # 0.1 m per step
    oncoming = np.zeros((3, 41), bool)
    oncoming[0, 1:15] = True  # 1.4 m -> 1.0
    oncoming[1, 1:35] = True  # 3.4 m -> 0.5
    oncoming[2, 1:21] = True
    oncoming[2, 22:41] = True  # two runs of 2.0 m and 1.9 m -> 0.5 (not summed)
    np.testing.assert_array_equal(driving_direction_scores(centers, oncoming, CFG), [1, .5, .5])
    centers[2, :, 0] = np.arange(41) * 0.4  # 8 m, 7.6 m -> 0
    assert driving_direction_scores(centers, oncoming, CFG)[2] == 0.0


def _areas(y: float, heading: float = 0.0) -> np.ndarray:
    poses = np.array([[[30.0, y, heading]]])
    center, corners = box_corners_from_rear_axle(poses, PACIFICA.rear_axle_to_center_m,
                                                 PACIFICA.half_length_m, PACIFICA.half_width_m)
    dm = build_drivable_area_map(ROAD.map, 30.0, y, 50.0)
    return ego_areas(corners, center, dm, dm.on_route_mask(ROUTE.lane_id_set))[0, 0]


def test_ego_areas() -> None:
    a = EgoAreaIndex
    lane = _areas(-1.75)
    assert not lane[a.MULTIPLE_LANES] and not lane[a.NON_DRIVABLE_AREA]
    assert not lane[a.ONCOMING_TRAFFIC]
    straddle = _areas(-3.5)
    assert straddle[a.MULTIPLE_LANES] and not straddle[a.NON_DRIVABLE_AREA]
    assert _areas(-7.5)[a.NON_DRIVABLE_AREA]  # right corners beyond the road edge
    west = _areas(1.75, np.pi)
    assert west[a.ONCOMING_TRAFFIC] and not west[a.NON_DRIVABLE_AREA]


def _score(states: np.ndarray, objects: list[tuple[str, ObjectType, list[float]]]):
    obs = observation(objects)
    fc = build_forecast(obs, states[0, 0, :2] + [1.461, 0.0], {}, ROUTE.lane_ids, ROAD.map,
                        set(), ObservationConfig(), SamplingConfig())
    ego = states[0, 0]
    dm = build_drivable_area_map(ROAD.map, float(ego[0]) + 1.461, float(ego[1]), 50.0)
    return score(states, fc, frozenset(), dm, ROUTE.lane_id_set, CENTERLINE, ROAD.map, PACIFICA,
                 CFG, 0.1)


def test_collision_with_stopped_car_and_cone() -> None:
    states = _states(2)
    stopped = ("car", ObjectType.VEHICLE, [60.0, -1.75, 0.0, 4.6, 1.9, 0.0, 0.0])
    cone = ("cone", ObjectType.TRAFFIC_CONE, [60.0, -1.75, 0.0, 0.5, 0.5, 0.0, 0.0])
    s_car = _score(states, [stopped])
    # Front bumper at x = 24.049 + 10 t reaches the car's rear (57.7) at t = 3.37 s -> index 34.
    assert s_car.no_collision.tolist() == [0.0, 0.0]
    assert s_car.collision_time_s[0] == pytest.approx(3.4)
    assert s_car.total[0] == 0.0
    s_cone = _score(states, [cone])
    assert s_cone.no_collision.tolist() == [0.5, 0.5]
    assert s_cone.ttc.tolist() == [0.0, 0.0]  # projected overlap ahead within 0.9 s


def test_not_at_fault_collisions() -> None:
    still = _states(1, speed=0.0)
    rear_ender = ("car", ObjectType.VEHICLE, [14.0, -1.75, 0.0, 4.6, 1.9, 8.0, 0.0])
    s = _score(still, [rear_ender])  # stopped ego
    assert s.no_collision[0] == 1.0 and np.isinf(s.collision_time_s[0])
    moving = _states(1, speed=2.0)
    s = _score(moving, [rear_ender])  # active rear collision
    assert s.no_collision[0] == 1.0
    # A car from the right driving into the ego's side while the ego stays in its lane: lateral,
    # not at fault (the bearing is ~65 deg, the front bumper is clear).
    slow = _states(1, speed=1.0)
    side = ("side", ObjectType.VEHICLE, [21.5, -5.5, np.pi / 2, 4.6, 1.9, 0.0, 1.0])
    s = _score(slow, [side])
    assert s.no_collision[0] == 1.0
    # The same contact while the ego straddles two lanes is at fault.
    s = _score(_states(1, speed=1.0, y=-3.5),
               [("side", ObjectType.VEHICLE, [21.5, -7.25, np.pi / 2, 4.6, 1.9, 0.0, 1.0])])
    assert s.no_collision[0] == 0.0 and s.collision_time_s[0] < 1.0


def test_free_road_scores_one() -> None:
    s = _score(_states(3), [])
    np.testing.assert_allclose(s.total, 1.0)
    assert s.progress_raw_m[0] == pytest.approx(40.0)
    assert s.best_index == 0
