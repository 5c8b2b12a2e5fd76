"""Hand-built scenes on both sides of every scored metric's thresholds."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, ObjectType
from llm_assist.core.vehicle import PACIFICA
from llm_assist.metrics.collisions import CollisionType
from tests.metrics.scenes import ROAD_EDGE_Y, H, actor, ego_motion, evaluate, road_map

FRONT_M = PACIFICA.front_length_m  # rear axle -> front bumper
REAR_M = PACIFICA.rear_length_m
CENTER_M = PACIFICA.rear_axle_to_center_m
HALF_W = PACIFICA.half_width_m


# ------------------------------------------------------------------------------------ TTC
@pytest.mark.parametrize(("final_gap_m", "min_ttc_s", "score"), [(4.25, 0.9, 0.0), (4.75, 1.0, 1.0)])
def test_ttc_bound_095(final_gap_m: float, min_ttc_s: float, score: float) -> None:
    """Ego at 10 m/s closes on a 5 m/s lead: the projected contact at the last sample is at
    0.9 s (fails, <= 0.95) or 1.0 s (passes)."""
    ego = ego_motion(H, 10.0, 0.0, 10.0)
    front_end = ego[-1, EgoIndex.X] + FRONT_M
    lead_center_end = front_end + final_gap_m + 2.3
    lead = actor("lead", ObjectType.VEHICLE, lead_center_end - 5.0 * 0.1 * (H - 1), 0.0, 5.0)
    ev = evaluate(ego, [lead])
    res = ev.metrics["time_to_collision_within_bound"]
    assert res.statistic("min_time_to_collision").value == pytest.approx(min_ttc_s, abs=1e-9)
    assert res.score == score
    assert ev.metrics["no_ego_at_fault_collisions"].score == 1.0
    assert res.time_series is not None and np.argmin(res.time_series.values) == H - 1


@pytest.mark.parametrize(("ego_speed", "score"), [(0.004, 1.0), (0.006, 0.0)])
def test_ttc_skipped_when_ego_stopped(ego_speed: float, score: float) -> None:
    """A car coming head-on towards a waiting ego: TTC is not computed at ego speed <= 5 mm/s."""
    ego = ego_motion(H, 50.0, 0.0, ego_speed)
    oncoming = actor("oncoming", ObjectType.VEHICLE, 50.0 + FRONT_M + 2.3 + 2.0, 0.0, 0.0,
                     heading=np.pi)
    oncoming.states[:, 5] = -3.0  # reported velocity towards the ego, box standing still
    ev = evaluate(ego, [oncoming])
    assert ev.metrics["time_to_collision_within_bound"].score == score


# ------------------------------------------------------------------------------- drivable
@pytest.mark.parametrize(("outside_m", "score"), [(0.29, 1.0), (0.31, 0.0)])
def test_drivable_corner_distance(outside_m: float, score: float) -> None:
    """The right corners ride ``outside_m`` beyond the road edge (no shoulder)."""
    y = ROAD_EDGE_Y - outside_m + HALF_W
    ev = evaluate(ego_motion(H, 10.0, y, 8.0))
    res = ev.metrics["drivable_area_compliance"]
    assert res.score == score
    corners = res.additional[0]
    assert corners.name == "corners_in_drivable_area" and corners.statistics[0].value == 0.0


def test_drivable_inside_is_clean() -> None:
    res = evaluate(ego_motion(H, 10.0, -3.5, 8.0)).metrics["drivable_area_compliance"]
    assert res.score == 1.0 and res.additional[0].statistics[0].value == 1.0


# ------------------------------------------------------------------------------ direction
@pytest.mark.parametrize(("backwards_m", "score"),
                         [(1.9, 1.0), (2.1, 0.5), (5.9, 0.5), (6.1, 0.0)])
def test_driving_direction_thresholds(backwards_m: float, score: float) -> None:
    """The ego drives east in the westbound lane: 1.1 s of travel (11 samples) = backwards_m."""
    speed = backwards_m / 1.1
    ego = ego_motion(H, 20.0, 3.5, speed)
    expert = ego_motion(H + 1, 20.0, 0.0, 10.0)
    res = evaluate(ego, expert=expert).metrics["driving_direction_compliance"]
    assert res.score == score
    worst = res.statistics[1]
    assert worst.name == "min_progress_along_driving_direction_in_1_second_interval"
    assert worst.value == pytest.approx(-backwards_m, abs=1e-9)


def test_driving_direction_forward_is_compliant() -> None:
    res = evaluate(ego_motion(H, 20.0, 0.0, 10.0)).metrics["driving_direction_compliance"]
    assert res.score == 1.0 and res.statistics[1].value == pytest.approx(0.0, abs=1e-12)


# ------------------------------------------------------------------------------ collisions
def _collision(ev):  # type: ignore[no-untyped-def]
    assert len(ev.internals.collisions) == 1, ev.internals.collisions
    return ev.internals.collisions[0]


def test_active_front_vehicle_at_fault() -> None:
    ego = ego_motion(H, 20.0, 0.0, 10.0)
    lead = actor("lead", ObjectType.VEHICLE, 20.0 + FRONT_M + 20.0 + 2.3, 0.0, 5.0)
    ev = evaluate(ego, [lead])
    c = _collision(ev)
    assert (c.collision_type, c.at_fault) == (CollisionType.ACTIVE_FRONT_COLLISION, True)
    assert c.ego_delta_v_mps == pytest.approx(0.5 * 5.0)
    assert ev.metrics["no_ego_at_fault_collisions"].score == 0.0
    assert ev.metrics["time_to_collision_within_bound"].statistic("min_time_to_collision").value == 0
    assert ev.score == 0.0


def test_active_rear_not_at_fault() -> None:
    ego = ego_motion(H, 40.0, 0.0, 5.0)
    follower = actor("follower", ObjectType.VEHICLE, 40.0 - REAR_M - 20.0 - 2.3, 0.0, 10.0)
    ev = evaluate(ego, [follower])
    c = _collision(ev)
    assert (c.collision_type, c.at_fault) == (CollisionType.ACTIVE_REAR_COLLISION, False)
    assert ev.metrics["no_ego_at_fault_collisions"].score == 1.0


def test_stopped_ego_not_at_fault() -> None:
    ego = ego_motion(H, 60.0, 0.0, 0.0)
    follower = actor("follower", ObjectType.VEHICLE, 60.0 - REAR_M - 20.0 - 2.3, 0.0, 5.0)
    c = _collision(evaluate(ego, [follower]))
    assert (c.collision_type, c.at_fault) == (CollisionType.STOPPED_EGO_COLLISION, False)


@pytest.mark.parametrize(("objects", "score"), [
    ((ObjectType.VEHICLE,), 0.0),
    ((ObjectType.TRAFFIC_CONE,), 0.5),
    ((ObjectType.TRAFFIC_CONE, ObjectType.BARRIER), 0.0),
])
def test_stopped_track_at_fault(objects: tuple[ObjectType, ...], score: float) -> None:
    """Driving into standing objects: one static object halves the score, two zero it, a
    stopped vehicle zeroes it."""
    ego = ego_motion(H, 20.0, 0.0, 10.0)
    actors = [actor(f"obj{i}", kind, 60.0 + 40.0 * i, 0.5 * i, 0.0, length=1.0, width=1.0)
              for i, kind in enumerate(objects)]
    ev = evaluate(ego, actors)
    assert [c.collision_type for c in ev.internals.collisions] == [
        CollisionType.STOPPED_TRACK_COLLISION] * len(objects)
    assert all(c.at_fault for c in ev.internals.collisions)
    assert ev.metrics["no_ego_at_fault_collisions"].score == score


def test_lateral_in_own_lane_not_at_fault() -> None:
    """A car from the right lane drifts into the ego's side; the ego stays inside its lane."""
    ego = ego_motion(H, 20.0, 0.0, 10.0)
    car = actor("side", ObjectType.VEHICLE, 20.0 + CENTER_M, -3.5, 10.0, vy=0.5)
    ev = evaluate(ego, [car])
    c = _collision(ev)
    assert (c.collision_type, c.at_fault) == (CollisionType.ACTIVE_LATERAL_COLLISION, False)
    assert ev.metrics["no_ego_at_fault_collisions"].score == 1.0


def test_lateral_while_straddling_lanes_at_fault() -> None:
    """Same side contact while the ego straddles e0 / e1: at fault."""
    ego = ego_motion(H, 20.0, -1.0, 10.0)
    car = actor("side", ObjectType.VEHICLE, 20.0 + CENTER_M, -4.0, 10.0, vy=0.5)
    ev = evaluate(ego, [car])
    c = _collision(ev)
    assert (c.collision_type, c.at_fault) == (CollisionType.ACTIVE_LATERAL_COLLISION, True)
    assert not ev.internals.in_common_or_connected_route[c.index]
    assert ev.metrics["no_ego_at_fault_collisions"].score == 0.0


@pytest.mark.parametrize("kind", [ObjectType.BICYCLE, ObjectType.PEDESTRIAN])
def test_vru_front_collision_at_fault(kind: ObjectType) -> None:
    ego = ego_motion(H, 20.0, 0.0, 10.0)
    if kind == ObjectType.BICYCLE:
        vru = actor("vru", kind, 20.0 + FRONT_M + 30.0 + 1.0, 0.0, 4.0, length=2.0, width=0.7)
    else:  # crossing the road, in front of the ego when it arrives
        vru = actor("vru", kind, 100.0, -7.5, 1.0, heading=np.pi / 2, length=0.5, width=0.5)
    ev = evaluate(ego, [vru])
    c = _collision(ev)
    assert (c.collision_type, c.at_fault, c.object_type) == (
        CollisionType.ACTIVE_FRONT_COLLISION, True, kind)
    stats = ev.metrics["no_ego_at_fault_collisions"].statistics_by_name()
    assert stats["number_of_at_fault_collisions_with_VRUs"] == 1
    assert ev.metrics["no_ego_at_fault_collisions"].score == 0.0


def test_each_track_collides_once() -> None:
    """A parked car the ego pushes against for many samples counts once."""
    ego = ego_motion(H, 20.0, 0.0, 0.5)
    car = actor("parked", ObjectType.VEHICLE, 20.0 + FRONT_M + 2.3 + 0.2, 0.0, 0.0)
    ev = evaluate(ego, [car])
    assert len(ev.internals.collisions) == 1


# --------------------------------------------------------------------------------- comfort
@pytest.mark.parametrize(("metric", "kwargs", "ok"), [
    ("ego_lon_acceleration", {"accel": 2.35}, True),
    ("ego_lon_acceleration", {"accel": 2.45}, False),
    ("ego_lon_acceleration", {"accel": -4.0}, True),
    ("ego_lon_acceleration", {"accel": -4.1}, False),
    ("ego_lat_acceleration", {"lateral_accel": 4.85}, True),
    ("ego_lat_acceleration", {"lateral_accel": 4.93}, False),
    ("ego_yaw_rate", {"yaw_rate": 0.9}, True),
    ("ego_yaw_rate", {"yaw_rate": 1.0}, False),
    ("ego_yaw_acceleration", {"yaw_accel": 1.9}, True),
    ("ego_yaw_acceleration", {"yaw_accel": 1.96}, False),
])
def test_comfort_bounds(metric: str, kwargs: dict[str, float], ok: bool) -> None:
    ego = ego_motion(H, 5.0, -3.5, 15.0, **kwargs)
    ev = evaluate(ego)
    flag = ev.metrics[metric].statistics[-1]
    assert flag.name == f"abs_{metric}_within_bounds" and flag.value is ok
    if not ok:
        assert ev.metrics["ego_is_comfortable"].score == 0.0


@pytest.mark.parametrize(("metric", "jerk", "ok"), [
    ("ego_lon_jerk", 4.10, True), ("ego_lon_jerk", 4.20, False),
    ("ego_jerk", 8.30, True), ("ego_jerk", 8.45, False),
])
def test_jerk_bounds(metric: str, jerk: float, ok: bool) -> None:
    """Acceleration ramps at ``jerk`` between 4 s and 11 s (flat before and after, so the
    filters' edge effects stay away from the bound)."""
    ego = ego_motion(H, 5.0, -3.5, 15.0)
    t = 0.1 * np.arange(H)
    ego[:, EgoIndex.ACCELERATION_X] = 0.5 + jerk * np.clip(t - 4.0, 0.0, 7.0)
    ev = evaluate(ego)
    assert ev.metrics[metric].statistics[-1].value is ok


def test_comfortable_cruise() -> None:
    ev = evaluate(ego_motion(H, 5.0, -3.5, 12.0, accel=0.3))
    assert ev.metrics["ego_is_comfortable"].score == 1.0


# ---------------------------------------------------------------------------------- speed
@pytest.mark.parametrize(("speed", "limit"), [(15.0, 15.0), (16.0, 15.0), (17.5, 15.0),
                                              (30.0, None), (30.0, 0.0)])
def test_speed_limit_score(speed: float, limit: float | None) -> None:
    ego = ego_motion(H, 5.0, -3.5, speed)
    res = evaluate(ego, map_=road_map(limit)).metrics["speed_limit_compliance"]
    if not limit or speed <= limit:
        assert res.score == 1.0 and [s.name for s in res.statistics] == ["speed_limit_compliance"]
    else:
        over = speed - limit
        expected = max(0.0, 1.0 - over * H * 0.1 / (2.23 * (H - 1) * 0.1))
        assert res.score == pytest.approx(expected, abs=1e-9)
        assert res.statistic("max_violation_of_speed_limit_compliance").value == pytest.approx(over)


# ------------------------------------------------------------------------------- progress
@pytest.mark.parametrize(("ratio", "making_progress"), [(0.19, 0.0), (0.21, 1.0)])
def test_progress_ratio_threshold(ratio: float, making_progress: float) -> None:
    expert = ego_motion(H + 1, 5.0, 0.0, 10.0)  # 149 increments of 1 m
    ego_speed = ratio * 149.0 / (0.1 * (H - 1))
    ev = evaluate(ego_motion(H, 5.0, 0.0, ego_speed), expert=expert)
    assert ev.metrics["ego_progress_along_expert_route"].score == pytest.approx(ratio, abs=1e-9)
    assert ev.metrics["ego_is_making_progress"].score == making_progress
    assert (ev.score == 0.0) is (making_progress == 0.0)


@pytest.mark.parametrize(("ego_travel_m", "ratio"), [(-1.9, 1.0), (-2.1, 0.0), (0.3, 1.0)])
def test_progress_floor(ego_travel_m: float, ratio: float) -> None:
    """The expert creeps 1.5 m (below the 2 m floor): any ego progress >= -2 m scores 1."""
    expert = ego_motion(H + 1, 50.0, 0.0, 1.5 / (0.1 * H))
    ego = ego_motion(H, 50.0, 0.0, ego_travel_m / (0.1 * (H - 1)))
    ego[:, EgoIndex.VELOCITY_X] = abs(ego[:, EgoIndex.VELOCITY_X])
    ev = evaluate(ego, expert=expert)
    assert ev.metrics["ego_progress_along_expert_route"].score == ratio
