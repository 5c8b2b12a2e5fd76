"""Ego controllers: nuPlan's two-stage controller (LQR tracker + kinematic bicycle) and perfect
tracking.

The two-stage controller reproduces nuplan-devkit's ``two_stage_controller`` exactly (devkit
``two_stage_controller.py``; docs/simulator.md): the tracker turns ``(t_i, ego state, planned trajectory)`` into a command
(rear-axle acceleration, tire steering rate), the motion model propagates the ego over
``t_{i+1} - t_i`` with it. Time arithmetic is done as the reference does it, in float seconds of the
absolute timestamps, so results match the reference to ~1e-12 rather than ~1e-6.

Two implementation shortcuts keep one step around 0.1 ms without changing the result beyond
rounding: the velocity fit's normal matrix ``AᵀA + λRᵀR`` does not depend on the poses
(``cos² + sin² = 1``), so its pseudo-inverse is cached per profile length; the curvature fit's
normal matrix is assembled from cumulative sums instead of dense products.

All states are ``EgoIndex`` rows (rear axle, body-frame velocity and acceleration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from llm_assist.core.checks import check_non_negative, check_positive, check_range
from llm_assist.core.geometry import principal_angle, principal_angle_scalar
from llm_assist.core.indices import EgoIndex

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class ControllerError(ValueError):
    """The controller cannot track the given trajectory (e.g. it does not cover the current time)."""


# ------------------------------------------------------------------------------------- configs
@dataclass(frozen=True, slots=True)
class LQRConfig:
    """LQR tracker parameters (nuPlan ``lqr_tracker.yaml``; defaults are the challenge's).

    Attributes:
        q_longitudinal: Weight on the speed error.
        r_longitudinal: Weight on the acceleration.
        q_lateral: Weights on (lateral error, heading error, steering angle).
        r_lateral: Weight on the steering rate.
        discretization_time_s: Step of the resampled reference and of the LQR models.
        tracking_horizon: Steps of the look-ahead (10 = 1 s).
        jerk_penalty: Regulariser of the acceleration profile fit.
        curvature_rate_penalty: Regulariser of the curvature profile fit.
        initial_curvature_penalty: Regulariser of the initial curvature (tiny on purpose).
        stopping_proportional_gain: Gain of the P controller used below the stopping speed.
        stopping_velocity_mps: Both the reference and the ego at or below this: stopping branch.
        wheel_base_m: Wheel base of the lateral model.
    """

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    discretization_time_s: float = 0.1
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    initial_curvature_penalty: float = 1e-10
    stopping_proportional_gain: float = 0.5
    stopping_velocity_mps: float = 0.2
    wheel_base_m: float = 3.089

    def __post_init__(self) -> None:
        check_range("LQRConfig", "tracking_horizon", self.tracking_horizon, lo=1)
        check_positive(self, "discretization_time_s", "q_longitudinal", "r_longitudinal",
                       "r_lateral", "jerk_penalty", "curvature_rate_penalty",
                       "initial_curvature_penalty", "wheel_base_m")
        if round(self.discretization_time_s * 1e6) <= 0:
            raise ValueError("LQRConfig.discretization_time_s is below one microsecond")
        if len(self.q_lateral) != 3:
            raise ValueError("LQRConfig.q_lateral must be three non-negative weights")
        for i, q in enumerate(self.q_lateral):
            check_range("LQRConfig", f"q_lateral[{i}]", q, lo=0.0)
        check_non_negative(self, "stopping_proportional_gain", "stopping_velocity_mps")


@dataclass(frozen=True, slots=True)
class BicycleConfig:
    """Kinematic bicycle motion model parameters (nuPlan ``kinematic_bicycle_model.yaml``),
    for the simulator's ego and PDM-Closed's proposal simulation alike.

    Attributes:
        max_steering_angle_rad: Tire angle limit (applied after the rate is stored).
        accel_time_constant_s: First-order lag of the acceleration command.
        steering_angle_time_constant_s: First-order lag of the steering command.
        wheel_base_m: Rear to front axle (the simulator's; PDM-Closed takes the wheel base of
            the vehicle it plans for).
    """

    max_steering_angle_rad: float = math.pi / 3.0
    accel_time_constant_s: float = 0.2
    steering_angle_time_constant_s: float = 0.05
    wheel_base_m: float = 3.089

    def __post_init__(self) -> None:
        check_range("BicycleConfig", "max_steering_angle_rad", self.max_steering_angle_rad,
                    lo=0.0, hi=math.pi / 2, lo_open=True, hi_open=True)
        check_non_negative(self, "accel_time_constant_s", "steering_angle_time_constant_s")
        check_positive(self, "wheel_base_m")


# ------------------------------------------------------------------------- trajectory sampling
def interpolate_poses(
    time_us: IntArray, poses: FloatArray, query_us: npt.ArrayLike
) -> FloatArray:
    """Rear-axle poses ``(Q, 3)`` of a trajectory at query times (nuPlan's
    ``InterpolatedTrajectory``): x, y linear in time, heading linear on unwrapped angles, then
    wrapped to [-pi, pi).

    Args:
        time_us: ``(K,)`` strictly increasing timestamps.
        poses: ``(K, >=3)`` states whose first three columns are x, y, heading.
        query_us: Query timestamps inside ``[time_us[0], time_us[-1]]``.

    Raises:
        ControllerError: if a query time lies outside the trajectory.
    """
    q = np.asarray(query_us, dtype=np.float64).reshape(-1)
    t = time_us.astype(np.float64)
    if q.size and (q.min() < t[0] or q.max() > t[-1]):
        raise ControllerError(
            f"trajectory covers [{int(time_us[0])}, {int(time_us[-1])}] us, queried "
            f"[{int(q.min())}, {int(q.max())}] us"
        )
    x = np.interp(q, t, poses[:, 0])
    y = np.interp(q, t, poses[:, 1])
    h = np.interp(q, t, np.unwrap(poses[:, 2]))
    return np.column_stack([x, y, principal_angle(h)])


def interpolate_states(time_us: IntArray, states: FloatArray, query_us: int) -> FloatArray:
    """A full ``(11,)`` state of a trajectory at one time: every column linear in time, the
    heading on unwrapped angles (used by perfect tracking)."""
    t = time_us.astype(np.float64)
    q = float(query_us)
    if q < t[0] or q > t[-1]:
        raise ControllerError(
            f"trajectory covers [{int(time_us[0])}, {int(time_us[-1])}] us, queried {query_us} us"
        )
    out = np.array([np.interp(q, t, states[:, k]) for k in range(states.shape[1])])
    h = float(np.interp(q, t, np.unwrap(states[:, EgoIndex.HEADING])))
    out[EgoIndex.HEADING] = principal_angle_scalar(h)
    return out


# ----------------------------------------------------------------------------------- profiles
def fit_velocity_curvature(poses: FloatArray, dt: float, config: LQRConfig) -> tuple[
    FloatArray, FloatArray
]:
    """Velocity and curvature profiles ``(M,)`` from ``M + 1`` poses ``dt`` apart (nuPlan's
    ``get_velocity_curvature_profiles_with_derivatives_from_poses``).

    The reference solves regularised least squares for ``[v0, a_0..a_{M-2}]`` and
    ``[k0, k'_0..k'_{M-2}]`` with dense pseudo-inverses. Both problems are solved here for the
    profiles themselves (an invertible change of variables, so the same minimiser): the velocity
    objective ``sum |dp_k - u_k dt v_k|² + (lambda / dt²) sum (v_{j+2} - 2 v_{j+1} + v_j)²`` has a
    pentadiagonal normal matrix, the curvature objective ``sum (v_k dt k_k - dh_k)² + eps k_0² +
    (rho / dt²) sum (k_j - k_{j-1})²`` a tridiagonal one. Results agree with the reference to
    ~1e-12.
    """
    num = len(poses) - 1
    if num < 1:
        raise ControllerError("the tracker needs a reference of at least two poses")
    dxy = np.diff(poses[:, :2], axis=0)
    dh = principal_angle(np.diff(poses[:, 2]))
    heading = poses[:-1, 2]
    # Velocity: pentadiagonal normal equations in the profile itself (|u_k| = 1).
    proj = np.cos(heading) * dxy[:, 0] + np.sin(heading) * dxy[:, 1]
    velocity = _solve_velocity(proj, dt, config.jerk_penalty)
    # Curvature: tridiagonal normal equations in the profile itself.
    smooth = config.curvature_rate_penalty / (dt * dt)
    diag = (velocity * dt) ** 2
    if num > 1:
        diag[1:-1] += 2.0 * smooth
        diag[0] += smooth
        diag[-1] += smooth
    diag[0] += config.initial_curvature_penalty
    off = np.full(num - 1, -smooth)
    rhs = velocity * dt * dh
    curvature = _solve_tridiagonal(diag, off, rhs)
    return velocity, curvature


@lru_cache(maxsize=32)
def _velocity_factor(num: int, dt: float, jerk_penalty: float) -> FloatArray:
    """Cholesky factor (LAPACK band storage) of the velocity fit's normal matrix
    ``dt² I + (lambda / dt²) DᵀD`` (D: second differences); it does not depend on the poses."""
    w = jerk_penalty / (dt * dt)
    ab = np.zeros((3, num))
    ab[2] = 6.0 * w + dt * dt
    ab[1, 1:] = -4.0 * w
    ab[0, 2:] = w
    if num == 3:
        ab[2, :] = (w + dt * dt, 4.0 * w + dt * dt, w + dt * dt)
        ab[1, 1:] = -2.0 * w
    else:
        ab[2, [0, -1]] = w + dt * dt
        ab[2, [1, -2]] = 5.0 * w + dt * dt
        ab[1, [1, -1]] = -2.0 * w
    factor, info = lapack.dpbtrf(ab)
    if info != 0:
        raise ControllerError(f"velocity fit matrix is not positive definite (dpbtrf info {info})")
    factor.setflags(write=False)
    return np.asarray(factor, dtype=np.float64)


def _solve_velocity(proj: FloatArray, dt: float, jerk_penalty: float) -> FloatArray:
    """Velocity profile minimising the data term plus the jerk penalty (banded solve)."""
    num = len(proj)
    if num < 3:  # no second differences: plain per-step speeds
        return proj / dt
    x, info = lapack.dpbtrs(_velocity_factor(num, dt, jerk_penalty), (dt * proj)[:, None])
    if info != 0:
        raise ControllerError(f"velocity fit failed (dpbtrs info {info})")
    return np.asarray(x[:, 0], dtype=np.float64)


def _solve_tridiagonal(diag: FloatArray, off: FloatArray, rhs: FloatArray) -> FloatArray:
    """Solve a symmetric positive definite tridiagonal system (LAPACK ``dptsv``)."""
    *_, x, info = lapack.dptsv(diag, off, rhs)
    if info != 0:  # not positive definite: fall back to a dense least-squares solve
        full = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
        return np.asarray(np.linalg.lstsq(full, rhs, rcond=None)[0], dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


# ------------------------------------------------------------------------------------ tracker
@dataclass(frozen=True, slots=True)
class TrackerCommand:
    """One tracker output and its intermediate values (for tests and debugging).

    Attributes:
        accel_mps2: Desired rear-axle longitudinal acceleration.
        steering_rate_radps: Desired tire steering rate.
        stopping_branch: True if the P controller was used (steering rate 0).
        initial_velocity_mps: Ego longitudinal speed at the current time.
        lateral_state: (lateral error [m], heading error [rad], steering angle [rad]).
        reference_velocity_mps: Fitted speed at the current time + horizon.
        curvature_profile: ``(horizon,)`` fitted curvature at the current time + k·dt [1/m].
    """

    accel_mps2: float
    steering_rate_radps: float
    stopping_branch: bool
    initial_velocity_mps: float
    lateral_state: tuple[float, float, float]
    reference_velocity_mps: float
    curvature_profile: FloatArray = field(repr=False)


class LQRTracker:
    """nuPlan's ``LQRTracker``: decoupled one-step longitudinal and lateral LQR on profiles fitted
    to the planned trajectory."""

    def __init__(self, config: LQRConfig | None = None) -> None:
        self.config = config or LQRConfig()
        self._dt_us = round(self.config.discretization_time_s * 1e6)

    def track(
        self, now_us: int, ego_state: FloatArray, traj_time_us: IntArray, traj_states: FloatArray
    ) -> TrackerCommand:
        """The command for the step starting at ``now_us``.

        Args:
            now_us: Current timestamp (must lie inside the trajectory).
            ego_state: ``(11,)`` current ego state.
            traj_time_us: ``(K,)`` trajectory timestamps.
            traj_states: ``(K, >=3)`` trajectory states (x, y, heading used).
        """
        cfg = self.config
        dt = cfg.discretization_time_s
        t = traj_time_us
        start_us, end_us = int(t[0]), int(t[-1])
        if not start_us <= now_us <= end_us:
            raise ControllerError(f"trajectory covers [{start_us}, {end_us}] us, queried {now_us} us")
        x, y = traj_states[:, 0], traj_states[:, 1]
        h = traj_states[:, 2]
        if (np.abs(np.diff(h)) > math.pi).any():  # np.unwrap is the identity otherwise
            h = np.unwrap(h)
        # Reference at now (an exact node gives the node itself, as interpolation does).
        k = int(np.searchsorted(t, now_us))
        if t[k] == now_us:
            ref_x, ref_y, h_ref = float(x[k]), float(y[k]), principal_angle_scalar(float(h[k]))
        else:
            tf = t.astype(np.float64)
            ref_x = float(np.interp(now_us, tf, x))
            ref_y = float(np.interp(now_us, tf, y))
            h_ref = principal_angle_scalar(float(np.interp(now_us, tf, h)))
        dx = float(ego_state[EgoIndex.X]) - ref_x
        dy = float(ego_state[EgoIndex.Y]) - ref_y
        lateral_error = -dx * math.sin(h_ref) + dy * math.cos(h_ref)
        heading_error = principal_angle_scalar(float(ego_state[EgoIndex.HEADING]) - h_ref)
        v0 = float(ego_state[EgoIndex.VELOCITY_X])
        steering = float(ego_state[EgoIndex.STEERING_ANGLE])

        # Reference resampled every dt from the trajectory start (integer microseconds).
        grid_us = np.arange(start_us, end_us, self._dt_us, dtype=np.int64)
        if grid_us[-1] + self._dt_us <= end_us:
            grid_us = np.append(grid_us, grid_us[-1] + self._dt_us)
        poses = np.empty((len(grid_us), 3))
        if len(grid_us) == len(t) and np.array_equal(grid_us, t):  # already on the grid
            poses[:, 0], poses[:, 1], poses[:, 2] = x, y, h
        else:
            tf, gf = t.astype(np.float64), grid_us.astype(np.float64)
            poses[:, 0] = np.interp(gf, tf, x)
            poses[:, 1] = np.interp(gf, tf, y)
            poses[:, 2] = np.interp(gf, tf, h)
        poses[:, 2] = principal_angle(poses[:, 2])
        velocity, curvature = fit_velocity_curvature(poses, dt, cfg)
        grid_s = grid_us[:-1] / 1e6
        now_s = now_us * 1e-6
        horizon = cfg.tracking_horizon
        v_ref = float(np.interp(now_s + horizon * dt, grid_s, velocity))
        profile_times = [now_s + k * dt for k in range(horizon)]
        kappa = np.interp(profile_times, grid_s, curvature)

        lateral_state = (lateral_error, heading_error, steering)
        stop_v = cfg.stopping_velocity_mps
        if v_ref <= stop_v and v0 <= stop_v:
            accel = -cfg.stopping_proportional_gain * (v0 - v_ref)
            return TrackerCommand(accel, 0.0, True, v0, lateral_state, v_ref, kappa)

        b_lon = horizon * dt
        accel = -(b_lon * cfg.q_longitudinal * (v0 - v_ref)) / (
            b_lon * cfg.q_longitudinal * b_lon + cfg.r_longitudinal
        )
        speeds = (v0 + np.concatenate([[0.0], np.cumsum(np.full(horizon, accel) * dt)]))[:horizon]
        rate = self._lateral(lateral_state, speeds, kappa)
        return TrackerCommand(accel, rate, False, v0, lateral_state, v_ref, kappa)

    def _lateral(
        self, state: tuple[float, float, float], speeds: FloatArray, kappa: FloatArray
    ) -> float:
        """Steering rate of the one-step lateral LQR over the horizon (constant input)."""
        cfg = self.config
        dt, wb = cfg.discretization_time_s, cfg.wheel_base_m
        # A = [[1, a01, a02], [0, 1, a12], [0, 0, 1]] (unit upper triangular), B, g 3-vectors.
        a01 = a02 = a12 = 0.0
        b0 = b1 = b2 = 0.0
        g0 = g1 = g2 = 0.0
        for v, k in zip(speeds.tolist(), kappa.tolist(), strict=True):
            p, q = v * dt, v * dt / wb  # A_k = I + p e0 e1ᵀ + q e1 e2ᵀ
            a01, a02, a12 = a01 + p, a02 + p * a12, a12 + q
            b0, b1, b2 = b0 + p * b1, b1 + q * b2, b2 + dt
            g0, g1 = g0 + p * g1, g1 + q * g2 - v * k * dt
        x0, x1, x2 = state
        e0 = x0 + a01 * x1 + a02 * x2 + g0
        e1 = principal_angle_scalar(x1 + a12 * x2 + g1)
        e2 = principal_angle_scalar(x2 + g2)
        q0, q1, q2 = cfg.q_lateral
        num = b0 * q0 * e0 + b1 * q1 * e1 + b2 * q2 * e2
        den = b0 * q0 * b0 + b1 * q1 * b1 + b2 * q2 * b2 + cfg.r_lateral
        return -num / den


# ------------------------------------------------------------------------------- motion model
class KinematicBicycle:
    """nuPlan's ``KinematicBicycleModel`` (rear-axle reference, first-order command lags,
    forward Euler)."""

    def __init__(self, config: BicycleConfig | None = None) -> None:
        self.config = config or BicycleConfig()

    def propagate(
        self, state: FloatArray, accel_cmd: float, steering_rate_cmd: float, dt_s: float
    ) -> FloatArray:
        """The state after ``dt_s`` seconds under the command (see the module docstring)."""
        cfg = self.config
        x, y, h = float(state[EgoIndex.X]), float(state[EgoIndex.Y]), float(state[EgoIndex.HEADING])
        vx = float(state[EgoIndex.VELOCITY_X])
        ax = float(state[EgoIndex.ACCELERATION_X])
        delta = float(state[EgoIndex.STEERING_ANGLE])
        yaw_rate_prev = float(state[EgoIndex.ANGULAR_VELOCITY])

        accel = dt_s / (dt_s + cfg.accel_time_constant_s) * (accel_cmd - ax) + ax
        ideal_delta = dt_s * steering_rate_cmd + delta
        new_delta = dt_s / (dt_s + cfg.steering_angle_time_constant_s) * (ideal_delta - delta) + delta
        steering_rate = (new_delta - delta) / dt_s

        yaw_dot = vx * math.tan(delta) / cfg.wheel_base_m
        out = np.zeros(len(EgoIndex))
        out[EgoIndex.X] = x + vx * math.cos(h) * dt_s
        out[EgoIndex.Y] = y + vx * math.sin(h) * dt_s
        out[EgoIndex.HEADING] = principal_angle_scalar(h + yaw_dot * dt_s)
        out[EgoIndex.VELOCITY_X] = vx + accel * dt_s
        limit = cfg.max_steering_angle_rad
        out[EgoIndex.STEERING_ANGLE] = min(max(delta + steering_rate * dt_s, -limit), limit)
        yaw_rate = out[EgoIndex.VELOCITY_X] * math.tan(out[EgoIndex.STEERING_ANGLE]) / cfg.wheel_base_m
        out[EgoIndex.ACCELERATION_X] = accel
        out[EgoIndex.STEERING_RATE] = steering_rate
        out[EgoIndex.ANGULAR_VELOCITY] = yaw_rate
        out[EgoIndex.ANGULAR_ACCELERATION] = (yaw_rate - yaw_rate_prev) / dt_s
        return out


# --------------------------------------------------------------------------------- controllers
class EgoController(Protocol):
    """Propagates the ego from one iteration to the next along a planned trajectory."""

    def step(
        self,
        now_us: int,
        next_us: int,
        ego_state: FloatArray,
        traj_time_us: IntArray,
        traj_states: FloatArray,
    ) -> FloatArray:
        """The ``(11,)`` ego state at ``next_us``."""
        ...


class TwoStageController:
    """LQR tracker + kinematic bicycle model: nuPlan's closed-loop ``two_stage_controller``."""

    def __init__(self, lqr: LQRConfig | None = None, bicycle: BicycleConfig | None = None) -> None:
        self.tracker = LQRTracker(lqr)
        self.motion_model = KinematicBicycle(bicycle)
        self.last_command: TrackerCommand | None = None

    def step(
        self,
        now_us: int,
        next_us: int,
        ego_state: FloatArray,
        traj_time_us: IntArray,
        traj_states: FloatArray,
    ) -> FloatArray:
        """Track the trajectory for one step (``dt = (next_us - now_us) · 1e-6`` s)."""
        if next_us <= now_us:
            raise ControllerError(f"next time {next_us} us is not after the current {now_us} us")
        command = self.tracker.track(now_us, ego_state, traj_time_us, traj_states)
        self.last_command = command
        dt_s = (next_us - now_us) * 1e-6
        return self.motion_model.propagate(
            ego_state, command.accel_mps2, command.steering_rate_radps, dt_s
        )


class PerfectTrackingController:
    """The ego lands exactly on the planned trajectory at the next time (nuPlan's
    ``PerfectTrackingController``); the lateral velocity and acceleration are zeroed as the
    bicycle model would."""

    def step(
        self,
        now_us: int,
        next_us: int,
        ego_state: FloatArray,
        traj_time_us: IntArray,
        traj_states: FloatArray,
    ) -> FloatArray:
        """The trajectory's state at ``next_us``."""
        del now_us, ego_state
        return interpolate_states(traj_time_us, traj_states, next_us)
