"""From UNC waypoints (every 2 s) to a smooth, kinematically plausible 8 s trajectory at 0.1 s.

The ego's current rear-axle position and velocity anchor a clamped cubic spline in time through
the waypoints (x(t) and y(t) separately; first derivative at t = 0 equals the current velocity
vector, natural end condition). Sampled at 0.1 s, the spline gives positions, speed and heading
(the direction of motion; held while nearly stopped). The result is rejected, with a reason,
when it needs more than the configured speed, longitudinal or lateral acceleration, or
curvature; the caller treats that as a failed candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline

from llm_assist.core.geometry import wrap_angle, wrap_angle_scalar
from llm_assist.core.indices import EgoIndex
from llm_assist.core.units import DT_US
from llm_assist.sim.planner import Trajectory

__all__ = ["FitLimits", "constant_velocity_trajectory", "waypoints_to_trajectory"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FitLimits:
    """Plausibility bounds of a fitted trajectory.

    Attributes:
        horizon_s: Output length (8 s).
        dt_s: Output interval (0.1 s).
        max_speed_mps: Highest speed.
        max_accel_mps2: Highest |longitudinal acceleration|.
        max_lateral_accel_mps2: Highest |lateral acceleration| (speed x yaw rate).
        max_curvature_1pm: Highest curvature where the speed exceeds 1 m/s (a Pacifica turns
            at about 0.2 1/m).
        heading_hold_speed_mps: Below this speed the heading is held, not re-estimated.
    """

    horizon_s: float = 8.0
    dt_s: float = 0.1
    max_speed_mps: float = 40.0
    max_accel_mps2: float = 6.0
    max_lateral_accel_mps2: float = 6.0
    max_curvature_1pm: float = 0.25
    heading_hold_speed_mps: float = 0.3

    def __post_init__(self) -> None:
        for name in ("horizon_s", "dt_s", "max_speed_mps", "max_accel_mps2",
                     "max_lateral_accel_mps2", "max_curvature_1pm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"FitLimits.{name} must be > 0, got {v}")


def _unwrap_headings(vel: FloatArray, h0: float, hold_speed: float) -> FloatArray:
    speed = np.hypot(vel[:, 0], vel[:, 1])
    raw = np.arctan2(vel[:, 1], vel[:, 0])
    out = np.empty(len(vel))
    prev = h0
    for k in range(len(vel)):  # 81 samples; the hold rule is sequential by nature
        if speed[k] >= hold_speed:
            prev = prev + wrap_angle_scalar(raw[k] - prev)
        out[k] = prev
    return out


def waypoints_to_trajectory(ego_state: npt.ArrayLike, t0_us: int, waypoints_xy: npt.ArrayLike,
                            interval_s: float = 2.0,
                            limits: FitLimits | None = None) -> Trajectory | str:
    """Fit the trajectory through global waypoints.

    Args:
        ego_state: Current ego state ``(11,)`` (rear axle, body-frame velocity).
        t0_us: Current time.
        waypoints_xy: ``(K, 2)`` global rear-axle positions at ``interval_s, 2*interval_s, ...``.
        interval_s: Time between waypoints.
        limits: Plausibility bounds.

    Returns:
        The trajectory (``horizon_s / dt_s + 1`` states), or a string saying why it is not
        plausible.
    """
    lim = limits or FitLimits()
    ego = np.asarray(ego_state, dtype=np.float64)
    wps = np.asarray(waypoints_xy, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(wps)) or len(wps) == 0:
        return "waypoints must be finite"
    h0 = float(ego[EgoIndex.HEADING])
    c, s = math.cos(h0), math.sin(h0)
    vx, vy = float(ego[EgoIndex.VELOCITY_X]), float(ego[EgoIndex.VELOCITY_Y])
    v0 = np.array([c * vx - s * vy, s * vx + c * vy])
    knots_t = interval_s * np.arange(len(wps) + 1)
    if knots_t[-1] < lim.horizon_s - 1e-9:
        return f"waypoints cover {knots_t[-1]:.1f} s, need {lim.horizon_s:.1f} s"
    pts = np.vstack([ego[[EgoIndex.X, EgoIndex.Y]], wps])
    spline = CubicSpline(knots_t, pts, axis=0, bc_type=((1, v0), (2, np.zeros(2))))
    n = round(lim.horizon_s / lim.dt_s) + 1
    t = lim.dt_s * np.arange(n)
    pos = spline(t)
    vel = spline(t, 1)
    acc = spline(t, 2)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    heading = _unwrap_headings(vel, h0, lim.heading_hold_speed_mps)
    # Signed longitudinal acceleration and yaw rate from the spline's derivatives.
    with np.errstate(invalid="ignore", divide="ignore"):
        a_lon = np.where(speed > 1e-6, (vel * acc).sum(1) / speed, 0.0)
        cross = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
        yaw_rate = np.where(speed > lim.heading_hold_speed_mps, cross / speed**2, 0.0)
    moving = speed > 1.0
    kappa = np.abs(yaw_rate[moving]) / speed[moving] if moving.any() else np.zeros(1)
    checks = (
        (float(speed.max()), lim.max_speed_mps, "speed", "m/s"),
        (float(np.abs(a_lon).max()), lim.max_accel_mps2, "longitudinal acceleration", "m/s^2"),
        (float(np.abs(speed * yaw_rate).max()), lim.max_lateral_accel_mps2,
         "lateral acceleration", "m/s^2"),
        (float(kappa.max()), lim.max_curvature_1pm, "curvature", "1/m"),
    )
    for value, bound, what, unit in checks:
        if not value <= bound:
            return f"implausible trajectory: {what} {value:.2f} {unit} exceeds {bound:.2f}"
    states = np.zeros((n, len(EgoIndex)))
    states[:, EgoIndex.X] = pos[:, 0]
    states[:, EgoIndex.Y] = pos[:, 1]
    states[:, EgoIndex.HEADING] = wrap_angle(heading)
    states[:, EgoIndex.VELOCITY_X] = speed
    states[:, EgoIndex.ACCELERATION_X] = a_lon
    states[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    dt_us = round(lim.dt_s * 1e6)
    return Trajectory(t0_us + dt_us * np.arange(n, dtype=np.int64), states)


def constant_velocity_trajectory(ego_state: npt.ArrayLike, t0_us: int,
                                 horizon_s: float = 8.0) -> Trajectory:
    """A straight line along the current heading at the current speed (LLM-only fallback)."""
    ego = np.asarray(ego_state, dtype=np.float64)
    n = round(horizon_s / 0.1) + 1
    t = 0.1 * np.arange(n)
    v = float(math.hypot(ego[EgoIndex.VELOCITY_X], ego[EgoIndex.VELOCITY_Y]))
    h = float(ego[EgoIndex.HEADING])
    states = np.zeros((n, len(EgoIndex)))
    states[:, EgoIndex.X] = ego[EgoIndex.X] + v * t * math.cos(h)
    states[:, EgoIndex.Y] = ego[EgoIndex.Y] + v * t * math.sin(h)
    states[:, EgoIndex.HEADING] = h
    states[:, EgoIndex.VELOCITY_X] = v
    return Trajectory(t0_us + DT_US * np.arange(n, dtype=np.int64), states)
