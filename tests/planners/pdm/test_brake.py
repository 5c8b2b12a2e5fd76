"""Emergency brake (spec §7, test vectors §12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.pdm.brake import (
    brake_trajectory,
    check_emergency_brake,
    correcting_velocity,
)
from llm_assist.planners.pdm.config import BrakeConfig, BrakeInfraction


@pytest.mark.parametrize(("v", "expected"), [
    (0.5, -3.905), (1.0, -3.355), (2.0, -2.255), (3.0, -1.155), (4.0, -0.055), (4.5, 0.495),
    (5.0, 1.045),
])
def test_correcting_velocity_values(v: float, expected: float) -> None:
    assert correcting_velocity(v, 0.0, BrakeConfig()) == pytest.approx(expected, abs=1e-12)


def test_low_speed_branch_uses_the_pd_controller() -> None:
    # v <= 0.2: u = 4 (0 - v) + 1 (-a), clipped to [-4.05, 2.40].
    assert correcting_velocity(0.1, 0.5, BrakeConfig()) == pytest.approx(-0.9)
    assert correcting_velocity(0.0, -5.0, BrakeConfig()) == pytest.approx(2.40)


def test_condition_needs_an_infraction_within_2s_and_low_speed() -> None:
    cfg = BrakeConfig()
    assert check_emergency_brake(2.0, math.inf, 5.0, cfg).triggered
    assert not check_emergency_brake(2.1, math.inf, 1.0, cfg).triggered
    slow_enough = check_emergency_brake(0.5, math.inf, 5.01, cfg)
    assert not slow_enough.triggered and "too fast" in slow_enough.reason
    assert not check_emergency_brake(math.inf, 0.0, 1.0, cfg).triggered  # collision mode
    ttc_cfg = BrakeConfig(infraction=BrakeInfraction.TTC)
    assert check_emergency_brake(math.inf, 0.3, 1.0, ttc_cfg).triggered
    off = check_emergency_brake(0.0, 0.0, 0.0, cfg, enabled=False)
    assert not off.triggered and "disabled" in off.reason


def _ego(v: float) -> np.ndarray:
    s = np.zeros(11)
    s[EgoIndex.X], s[EgoIndex.Y], s[EgoIndex.HEADING] = 10.0, 5.0, 0.5
    s[EgoIndex.VELOCITY_X] = v
    return s


def test_reference_brake_poses_run_backwards_between_02_and_405() -> None:
    poses, speed = brake_trajectory(_ego(2.0), PACIFICA, 80, 0.1, BrakeConfig())
    assert poses.shape == (81, 3) and np.all(speed == 0.0)
    np.testing.assert_allclose(poses[0], [10.0, 5.0, 0.5], atol=1e-12)  # rear axle of the centre
    step = poses[1, :2] - poses[0, :2]
    assert np.dot(step, [math.cos(0.5), math.sin(0.5)]) == pytest.approx(-2.255 * 0.1)


def test_fixed_brake_stops_forward_at_min_accel() -> None:
    poses, speed = brake_trajectory(_ego(4.05), PACIFICA, 80, 0.1, BrakeConfig(),
                                    reverse_poses=False)
    travel = np.hypot(*(poses[-1, :2] - poses[0, :2]))
    assert travel == pytest.approx(4.05**2 / (2 * 4.05))
    assert speed[0] == pytest.approx(4.05) and speed[10] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(speed) <= 0)
