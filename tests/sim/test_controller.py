"""Behaviour of the two-stage controller on hand-built references, and one LQR step by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex
from llm_assist.sim.controller import (
    BicycleConfig,
    ControllerError,
    KinematicBicycle,
    LQRConfig,
    LQRTracker,
    PerfectTrackingController,
    TwoStageController,
    fit_velocity_curvature,
)

T0 = 1_650_000_000_000_000
DT_US = 100_000
WHEEL_BASE = 3.089


def arc_reference(radius: float, speed: float, n: int = 400, t0: int = T0) -> tuple[np.ndarray, ...]:
    """Rear-axle states on a circle (left turn for radius > 0, straight line for inf)."""
    s = speed * 0.1 * np.arange(n)
    st = np.zeros((n, 11))
    if math.isinf(radius):
        st[:, EgoIndex.X] = s
    else:
        phi = s / radius
        st[:, EgoIndex.X] = radius * np.sin(phi)
        st[:, EgoIndex.Y] = radius * (1 - np.cos(phi))
        st[:, EgoIndex.HEADING] = (phi + np.pi) % (2 * np.pi) - np.pi
        st[:, EgoIndex.STEERING_ANGLE] = math.atan(WHEEL_BASE / radius)
    st[:, EgoIndex.VELOCITY_X] = speed
    return t0 + DT_US * np.arange(n, dtype=np.int64), st


def closed_loop(t: np.ndarray, ref: np.ndarray, ego: np.ndarray, steps: int,
                ctl: TwoStageController | None = None) -> np.ndarray:
    """Track ``ref`` with an 8 s window (81 states) from each step."""
    ctl = ctl or TwoStageController()
    out = [ego]
    for i in range(steps):
        ego = ctl.step(int(t[i]), int(t[i + 1]), ego, t[i : i + 81], ref[i : i + 81])
        out.append(ego)
    return np.stack(out)


def test_straight_reference_is_tracked_exactly() -> None:
    t, ref = arc_reference(math.inf, 10.0)
    states = closed_loop(t, ref, ref[0].copy(), 200)
    assert np.max(np.abs(states[:, :2] - ref[:201, :2])) < 1e-9
    assert np.max(np.abs(states[:, EgoIndex.STEERING_ANGLE])) < 1e-12


def test_straight_offset_converges() -> None:
    t, ref = arc_reference(math.inf, 10.0)
    ego = ref[0].copy()
    ego[EgoIndex.Y] = 1.0
    states = closed_loop(t, ref, ego, 300)
    lateral = states[:, EgoIndex.Y]
    assert abs(lateral[-1]) < 0.02  # recovered after 30 s
    assert np.max(np.abs(lateral)) <= 1.0 + 0.3  # overshoot bounded


def test_curve_is_tracked() -> None:
    radius = 50.0
    t, ref = arc_reference(radius, 10.0)
    states = closed_loop(t, ref, ref[0].copy(), 300)
    radial = np.hypot(states[:, EgoIndex.X], states[:, EgoIndex.Y] - radius) - radius
    assert np.max(np.abs(radial)) < 0.2  # the chord-fitted reference pulls it 14 cm out
    assert abs(radial[-1]) < 0.05  # and it slowly settles back
    expected = math.atan(WHEEL_BASE / radius)
    assert abs(states[-1, EgoIndex.STEERING_ANGLE] - expected) < 5e-3


def test_curve_from_logged_start_drifts_then_recovers() -> None:
    """nuPlan's logged start (steering 0) on a curve drifts outside before the LQR catches up."""
    radius = 40.0
    t, ref = arc_reference(radius, 10.0)
    ego = ref[0].copy()
    ego[EgoIndex.STEERING_ANGLE] = 0.0
    states = closed_loop(t, ref, ego, 300)
    radial = np.hypot(states[:, EgoIndex.X], states[:, EgoIndex.Y] - radius) - radius
    assert 0.3 < np.max(radial) < 1.5
    assert abs(radial[-1]) < 0.05


def test_steering_limit_holds() -> None:
    """A reference tighter than the car can turn: the angle is clipped at pi/3 while the stored
    rate is the unclipped one."""
    t, ref = arc_reference(1.2, 2.0)
    ego = ref[0].copy()
    ego[EgoIndex.STEERING_ANGLE] = 1.04
    states = closed_loop(t, ref, ego, 50)
    limit = math.pi / 3
    assert np.max(np.abs(states[:, EgoIndex.STEERING_ANGLE])) <= limit + 1e-15
    assert np.any(np.isclose(states[:, EgoIndex.STEERING_ANGLE], limit))


def test_acceleration_follows_first_order_lag() -> None:
    """The applied acceleration moves from the current one towards the command by dt/(dt+0.2)."""
    model = KinematicBicycle()
    ego = np.zeros(11)
    ego[EgoIndex.VELOCITY_X] = 5.0
    ego[EgoIndex.ACCELERATION_X] = 0.5
    out = model.propagate(ego, 3.0, 0.0, 0.1)
    assert out[EgoIndex.ACCELERATION_X] == pytest.approx(0.5 + 0.1 / 0.3 * 2.5)
    assert out[EgoIndex.VELOCITY_X] == pytest.approx(5.0 + 0.1 * out[EgoIndex.ACCELERATION_X])
    assert out[EgoIndex.VELOCITY_Y] == 0.0 and out[EgoIndex.ACCELERATION_Y] == 0.0
    # Position uses the input speed and heading (forward Euler).
    assert out[EgoIndex.X] == pytest.approx(0.5)


def test_tracked_acceleration_stays_between_state_and_command() -> None:
    t, ref = arc_reference(math.inf, 10.0)
    ego = ref[0].copy()
    ego[EgoIndex.VELOCITY_X] = 4.0  # 6 m/s slow: command -(10/11)(4 - 10) = +5.45
    ctl = TwoStageController()
    prev = ego[EgoIndex.ACCELERATION_X]
    for i in range(30):
        new = ctl.step(int(t[i]), int(t[i + 1]), ego, t[i : i + 81], ref[i : i + 81])
        assert ctl.last_command is not None
        cmd = ctl.last_command.accel_mps2
        lo, hi = sorted((prev, cmd))
        assert lo - 1e-12 <= new[EgoIndex.ACCELERATION_X] <= hi + 1e-12
        ego, prev = new, new[EgoIndex.ACCELERATION_X]
    assert ego[EgoIndex.VELOCITY_X] > 9.0


def test_one_lqr_step_matches_hand_computation() -> None:
    """Straight reference at 10 m/s, ego 0.5 m to the left at 10 m/s, no heading error.

    With constant speed v and zero curvature each step is A = I + N, N = [[0, p, 0], [0, 0, q],
    [0, 0, 0]] (p = v dt, q = v dt / L), so over 10 steps B = [120 p q dt, 45 q dt, 10 dt] and
    the error with zero input is [e0, 0, 0]: u = -b0 e0 / (b0² + 10 b1² + 1) (weights 1, 10, 0).
    """
    v, dt, e0 = 10.0, 0.1, 0.5
    t, ref = arc_reference(math.inf, v)
    ego = ref[0].copy()
    ego[EgoIndex.Y] = e0
    p, q = v * dt, v * dt / WHEEL_BASE
    b0, b1 = 120 * p * q * dt, 45 * q * dt
    expected_rate = -b0 * e0 / (b0 * b0 + 10 * b1 * b1 + 1)
    cmd = LQRTracker().track(int(t[0]), ego, t[:81], ref[:81])
    assert not cmd.stopping_branch
    assert cmd.accel_mps2 == pytest.approx(0.0, abs=1e-9)
    assert cmd.steering_rate_radps == pytest.approx(expected_rate, rel=1e-9)
    assert cmd.steering_rate_radps == pytest.approx(-0.052, abs=5e-4)  # the devkit's own case
    # Longitudinal LQR: -(10/11)(v0 - v_ref).
    ego[EgoIndex.VELOCITY_X] = 13.0
    cmd = LQRTracker().track(int(t[0]), ego, t[:81], ref[:81])
    assert cmd.accel_mps2 == pytest.approx(-10 / 11 * 3.0, rel=1e-9)


def test_profile_fit_recovers_speed_and_curvature() -> None:
    _, ref = arc_reference(50.0, 8.0, n=81)
    v, k = fit_velocity_curvature(ref[:, :3], 0.1, LQRConfig())
    # The fit projects each chord on the heading of its first pose: chord · cos(dphi / 2).
    half = 0.8 / 100.0
    np.testing.assert_allclose(v, 2 * 50.0 * math.sin(half) * math.cos(half) / 0.1, rtol=1e-9)
    np.testing.assert_allclose(k, 1 / 50.0, rtol=1e-3)


def test_stopping_branch_below_threshold() -> None:
    t, ref = arc_reference(math.inf, 0.0)
    ego = ref[0].copy()
    ego[EgoIndex.VELOCITY_X] = 0.1
    cmd = LQRTracker().track(int(t[0]), ego, t[:81], ref[:81])
    assert cmd.stopping_branch
    assert cmd.accel_mps2 == pytest.approx(-0.5 * 0.1)
    assert cmd.steering_rate_radps == 0.0


def test_trajectory_must_cover_now() -> None:
    t, ref = arc_reference(math.inf, 10.0)
    with pytest.raises(ControllerError, match="trajectory covers"):
        TwoStageController().step(int(t[0]) - 50_000, int(t[1]), ref[0], t[:81], ref[:81])
    with pytest.raises(ControllerError, match="not after"):
        TwoStageController().step(int(t[1]), int(t[1]), ref[0], t[:81], ref[:81])


def test_perfect_tracking_lands_on_the_trajectory() -> None:
    t, ref = arc_reference(30.0, 5.0)
    out = PerfectTrackingController().step(int(t[0]), int(t[0]) + 50_000, ref[0], t[:81], ref[:81])
    mid = (ref[0] + ref[1]) / 2
    np.testing.assert_allclose(out[:2], mid[:2], atol=1e-12)


@pytest.mark.parametrize("bad", [dict(tracking_horizon=0), dict(discretization_time_s=0.0),
                                 dict(q_lateral=(1.0, 2.0)), dict(jerk_penalty=0.0)])
def test_lqr_config_validation(bad: dict) -> None:
    with pytest.raises(ValueError):
        LQRConfig(**bad)


def test_bicycle_config_validation() -> None:
    with pytest.raises(ValueError):
        BicycleConfig(max_steering_angle_rad=2.0)
