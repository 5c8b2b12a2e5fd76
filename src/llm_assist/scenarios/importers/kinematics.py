"""Kinematically consistent expert ego states from logged poses.

Logs give the ego pose (often at the box centre) and sometimes a velocity; our scenarios need
full ``EgoIndex`` rows at the rear axle. Derivatives come from Savitzky-Golay filters of the
positions and headings (differentiation of raw 10 Hz samples amplifies noise into accelerations
that would fail comfort metrics on the log itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import EgoIndex
from llm_assist.core.vehicle import PACIFICA, VehicleParameters, translate_along_heading

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class EgoKinematicsConfig:
    """How derivatives are estimated.

    Attributes:
        window: Savitzky-Golay window length [samples] (odd; shortened for short logs).
        polyorder: Savitzky-Golay polynomial order.
        min_speed_for_steering_mps: Below this speed the steering angle is held at 0 (it is
            undefined at standstill).
        max_steering_rad: Steering angles are clipped to +-this (nuPlan's bicycle model: pi/3).
    """

    window: int = 9
    polyorder: int = 3
    min_speed_for_steering_mps: float = 0.5
    max_steering_rad: float = float(np.pi / 3)

    def __post_init__(self) -> None:
        if self.window < 3 or self.polyorder < 1 or self.polyorder >= self.window:
            raise ValueError("EgoKinematicsConfig: need window >= 3 and 1 <= polyorder < window")


DEFAULT_EGO_KINEMATICS = EgoKinematicsConfig()


def _derivative(values: FloatArray, dt_s: float, deriv: int, cfg: EgoKinematicsConfig) -> FloatArray:
    n = len(values)
    window = min(cfg.window, n if n % 2 == 1 else n - 1)
    if window <= cfg.polyorder:
        out = values
        for _ in range(deriv):
            out = np.gradient(out, dt_s, axis=0) if n > 1 else np.zeros_like(out)
        return np.asarray(out, dtype=np.float64)
    return np.asarray(
        savgol_filter(values, window, cfg.polyorder, deriv=deriv, delta=dt_s, axis=0, mode="interp"),
        dtype=np.float64,
    )


def ego_states_from_poses(
    time_s: npt.ArrayLike,
    xy: npt.ArrayLike,
    heading: npt.ArrayLike,
    vehicle: VehicleParameters,
    *,
    at_center: bool = True,
    config: EgoKinematicsConfig = DEFAULT_EGO_KINEMATICS,
) -> FloatArray:
    """Expert ego states ``(T, 11)`` (``EgoIndex``, rear axle, body frame) from logged poses.

    Args:
        time_s: ``(T,)`` sample times [s], strictly increasing, about uniform.
        xy: ``(T, 2)`` logged positions [m].
        heading: ``(T,)`` logged headings [rad].
        vehicle: Ego geometry (for the centre -> rear axle shift and the wheel base).
        at_center: The positions are box centres (ScenarioNet, CommonRoad); False for rear-axle
            positions (nuPlan).
        config: Derivative estimation settings.

    Returns:
        Rows with the logged rear-axle pose, body-frame velocity and acceleration of the rear
        axle, yaw rate and yaw acceleration, and the bicycle-model steering angle
        ``atan(wheel_base * yaw_rate / v)`` (clipped) with its rate.
    """
    t = np.asarray(time_s, dtype=np.float64)
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h = np.unwrap(np.asarray(heading, dtype=np.float64))
    if not (len(t) == len(p) == len(h)) or len(t) == 0:
        raise ValueError("time_s, xy and heading must have the same length T >= 1")
    poses = np.column_stack([p, h])
    if at_center:
        poses = translate_along_heading(poses, -vehicle.rear_axle_to_center_m)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    v_map = _derivative(poses[:, :2], dt, 1, config)
    a_map = _derivative(poses[:, :2], dt, 2, config)
    yaw_rate = _derivative(h, dt, 1, config)
    yaw_acc = _derivative(h, dt, 2, config)
    c, s = np.cos(h), np.sin(h)
    vx = c * v_map[:, 0] + s * v_map[:, 1]
    vy = -s * v_map[:, 0] + c * v_map[:, 1]
    ax = c * a_map[:, 0] + s * a_map[:, 1]
    ay = -s * a_map[:, 0] + c * a_map[:, 1]
    moving = np.abs(vx) >= config.min_speed_for_steering_mps
    safe_v = np.where(moving, vx, 1.0)
    steering = np.where(moving, np.arctan(vehicle.wheel_base_m * yaw_rate / safe_v), 0.0)
    steering = np.clip(steering, -config.max_steering_rad, config.max_steering_rad)
    steering_rate = np.gradient(steering, dt) if len(t) > 1 else np.zeros_like(steering)

    out = np.zeros((len(t), len(EgoIndex)))
    out[:, EgoIndex.X] = poses[:, 0]
    out[:, EgoIndex.Y] = poses[:, 1]
    out[:, EgoIndex.HEADING] = wrap_angle(h)
    out[:, EgoIndex.VELOCITY_X] = vx
    out[:, EgoIndex.VELOCITY_Y] = vy
    out[:, EgoIndex.ACCELERATION_X] = ax
    out[:, EgoIndex.ACCELERATION_Y] = ay
    out[:, EgoIndex.STEERING_ANGLE] = steering
    out[:, EgoIndex.STEERING_RATE] = steering_rate
    out[:, EgoIndex.ANGULAR_VELOCITY] = yaw_rate
    out[:, EgoIndex.ANGULAR_ACCELERATION] = yaw_acc
    return out


def vehicle_from_logged_box(length_m: float, width_m: float, template: VehicleParameters = PACIFICA,
                            name: str = "logged") -> VehicleParameters:
    """The ego vehicle of a log: the logged box with ``template``'s axle proportions.

    nuPlan's ego is the vehicle that drove the log (the Pacifica); a nuScenes log was driven by
    a 4.08 m x 1.73 m car, and scoring its replay with a bigger box pushes the box into kerbs
    and cones the real car passed. The longer side is taken as the length (ScenarioNet's
    nuScenes export swaps the ego's length and width).
    """
    length, width = max(length_m, width_m), min(length_m, width_m)
    f = length / template.length_m
    return VehicleParameters(
        width_m=width, front_length_m=template.front_length_m * f,
        rear_length_m=template.rear_length_m * f, wheel_base_m=template.wheel_base_m * f,
        cog_position_from_rear_axle_m=template.cog_position_from_rear_axle_m * f,
        height_m=template.height_m, name=name)
