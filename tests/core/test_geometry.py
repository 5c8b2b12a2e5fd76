from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from llm_assist.core.geometry import (
    box_corners,
    box_polygons,
    poses_to_local,
    principal_angle,
    relative_angle,
    to_global,
    to_local,
    wrap_angle,
)
from llm_assist.core.indices import BoxCorner, ObjectType, TrafficLightStatus
from llm_assist.core.vehicle import PACIFICA, VehicleParameters

finite = st.floats(-1e4, 1e4, allow_nan=False)


def test_pacifica_constants() -> None:
    assert PACIFICA.length_m == pytest.approx(5.176)
    assert PACIFICA.half_width_m == pytest.approx(1.1485)
    assert PACIFICA.rear_axle_to_center_m == pytest.approx(1.461)


def test_rear_axle_center_round_trip() -> None:
    pose = np.array([[10.0, -2.0, np.pi / 2]])
    center = PACIFICA.rear_axle_to_center(pose)
    np.testing.assert_allclose(center, [[10.0, -2.0 + 1.461, np.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(PACIFICA.center_to_rear_axle(center), pose, atol=1e-12)


def test_vehicle_rejects_bad_geometry() -> None:
    with pytest.raises(ValueError, match="wheel_base_m"):
        VehicleParameters(wheel_base_m=float("nan"))


def test_box_corner_order_fl_rl_rr_fr() -> None:
    c = box_corners(np.array([0.0, 0.0, 0.0]), 4.0, 2.0)
    assert c.shape == (4, 2)
    np.testing.assert_allclose(c[BoxCorner.FRONT_LEFT], [2, 1])
    np.testing.assert_allclose(c[BoxCorner.REAR_LEFT], [-2, 1])
    np.testing.assert_allclose(c[BoxCorner.REAR_RIGHT], [-2, -1])
    np.testing.assert_allclose(c[BoxCorner.FRONT_RIGHT], [2, -1])
    rotated = box_corners(np.array([1.0, 1.0, np.pi / 2]), 4.0, 2.0)
    np.testing.assert_allclose(rotated[BoxCorner.FRONT_LEFT], [0, 3], atol=1e-12)


def test_box_polygons_vectorised() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.3]])
    polys = box_polygons(poses, np.array([4.0, 5.0]), np.array([2.0, 2.0]))
    assert polys.shape == (2,)
    np.testing.assert_allclose([p.area for p in polys], [8.0, 10.0])


@given(st.floats(-50, 50, allow_nan=False))
def test_angle_wraps(a: float) -> None:
    w, p = float(wrap_angle(a)), float(principal_angle(a))
    assert -np.pi <= w <= np.pi and -np.pi <= p < np.pi
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9)
    assert np.sin(p) == pytest.approx(np.sin(a), abs=1e-9)


@given(finite, finite, st.floats(-np.pi, np.pi), finite, finite)
def test_local_global_round_trip(x: float, y: float, h: float, px: float, py: float) -> None:
    origin = np.array([x, y, h])
    local = to_local(np.array([px, py]), origin)
    np.testing.assert_allclose(to_global(local, origin), [px, py], atol=1e-6)


def test_pose_to_local_heading() -> None:
    out = poses_to_local(np.array([[1.0, 1.0, np.pi]]), np.array([1.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(out, [[1.0, 0.0, np.pi / 2]], atol=1e-12)


def test_relative_angle_ahead_and_behind() -> None:
    pose = np.array([0.0, 0.0, 0.0])
    ang = relative_angle(pose, np.array([[10.0, 1.0], [-10.0, 0.0]]))
    assert ang[0] < np.deg2rad(30) and ang[1] > np.deg2rad(150)


def test_enum_parsing() -> None:
    assert ObjectType.parse("traffic_cone") is ObjectType.TRAFFIC_CONE
    assert ObjectType.parse("CYCLIST") is ObjectType.BICYCLE
    assert ObjectType.VEHICLE.is_agent and not ObjectType.BARRIER.is_agent
    assert TrafficLightStatus.parse("red") is TrafficLightStatus.RED
    with pytest.raises(ValueError, match="unknown object type"):
        ObjectType.parse("spaceship")
