"""Emergency brake of PDM-Closed (reference ``utils/pdm_emergency_brake.py``).

The brake replaces the best proposal when its first at-fault collision (or TTC infraction) is at
most 2 s away *and* the ego is at most 5 m/s fast. There is no score threshold. The reference
brake trajectory is a line of box-centre poses along the heading at a "correcting velocity" from
a P(D) controller; for 0.2 < v < 4.05 m/s that velocity is negative and the poses run backwards
(quirk 12), which the downstream tracker turns into hard braking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm.config import BrakeConfig, BrakeInfraction

FloatArray = npt.NDArray[np.float64]

__all__ = ["BrakeDecision", "brake_trajectory", "check_emergency_brake", "correcting_velocity"]


@dataclass(frozen=True, slots=True)
class BrakeDecision:
    """Outcome of the emergency-brake check.

    Attributes:
        triggered: Whether the brake trajectory replaces the best proposal.
        reason: Why it did or did not fire (one sentence).
        time_to_infraction_s: The best proposal's infraction time (inf if none).
        ego_speed_mps: Rear-axle speed used in the check.
    """

    triggered: bool
    reason: str
    time_to_infraction_s: float
    ego_speed_mps: float


def check_emergency_brake(
    collision_time_s: float,
    ttc_time_s: float,
    ego_speed_mps: float,
    cfg: BrakeConfig,
    *,
    enabled: bool = True,
) -> BrakeDecision:
    """Decide on the emergency brake for the best proposal's infraction times."""
    use_ttc = cfg.infraction == BrakeInfraction.TTC
    t = float(ttc_time_s if use_ttc else collision_time_s)
    what = "TTC infraction" if use_ttc else "at-fault collision"
    if not enabled:
        return BrakeDecision(False, "emergency brake disabled by the parameters", t,
                             ego_speed_mps)
    soon = t <= cfg.time_to_infraction_threshold_s
    slow = ego_speed_mps <= cfg.max_ego_speed_mps
    if soon and slow:
        reason = (f"best proposal has an {what} in {t:.1f} s <= "
                  f"{cfg.time_to_infraction_threshold_s:g} s at ego speed {ego_speed_mps:.2f} m/s "
                  f"<= {cfg.max_ego_speed_mps:g} m/s")
    elif not soon:
        reason = f"no {what} of the best proposal within {cfg.time_to_infraction_threshold_s:g} s"
    else:
        reason = (f"best proposal has an {what} in {t:.1f} s but the ego is too fast for the "
                  f"brake ({ego_speed_mps:.2f} m/s > {cfg.max_ego_speed_mps:g} m/s)")
    return BrakeDecision(soon and slow, reason, t, ego_speed_mps)


def correcting_velocity(center_velocity_mps: float, center_accel_mps2: float, cfg: BrakeConfig
                        ) -> float:
    """The reference brake controller's pose-line speed (reference ``utils/pdm_emergency_brake.py``; values checked in tests/planners/pdm/test_brake.py)."""
    v, a = center_velocity_mps, center_accel_mps2
    lo, hi = cfg.min_long_accel_mps2, cfg.max_long_accel_mps2
    if v > 0.2:
        u = 10.0 * (0.0 - v) + 0.0 * (-a)
        return 11.0 / 10.0 * (v + max(min(u, hi), lo))
    u = 4.0 * (0.0 - v) + 1.0 * (-a)
    return max(min(u, hi), lo)


def brake_trajectory(
    ego_state: FloatArray,
    vehicle: VehicleParameters,
    num_poses: int,
    dt: float,
    cfg: BrakeConfig,
    *,
    reverse_poses: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Rear-axle poses ``(num_poses + 1, 3)`` and speeds of the brake trajectory.

    Args:
        ego_state: Current ego state ``(11,)`` (``EgoIndex``).
        vehicle: Ego geometry.
        num_poses: Output steps (80).
        dt: Step [s].
        cfg: Brake limits.
        reverse_poses: Quirk 12: the reference pose line (speeds reported 0, as the
            reference); otherwise a constant-deceleration stop at ``min_long_accel``.
    """
    e = EgoIndex
    x, y, h = (float(ego_state[i]) for i in (e.X, e.Y, e.HEADING))
    t = np.arange(num_poses + 1) * dt
    d = vehicle.rear_axle_to_center_m
    if reverse_poses:
        yaw_rate = float(ego_state[e.ANGULAR_VELOCITY])
        yaw_acc = float(ego_state[e.ANGULAR_ACCELERATION])
        a_center = float(ego_state[e.ACCELERATION_X]) + d * (yaw_rate**2 + yaw_acc)
        v_c = correcting_velocity(float(ego_state[e.VELOCITY_X]), a_center, cfg)
        cx, cy = x + d * math.cos(h), y + d * math.sin(h)
        s = v_c * t
        px = cx + s * math.cos(h) - d * math.cos(h)
        py = cy + s * math.sin(h) - d * math.sin(h)
        speeds = np.zeros_like(t)
    else:
        v0 = max(float(ego_state[e.VELOCITY_X]), 0.0)
        decel = -cfg.min_long_accel_mps2
        t_stop = v0 / decel
        tc = np.minimum(t, t_stop)
        s = v0 * tc - 0.5 * decel * tc**2
        px, py = x + s * math.cos(h), y + s * math.sin(h)
        speeds = np.maximum(v0 - decel * t, 0.0)
    poses = np.column_stack([px, py, np.full_like(t, h)])
    return poses, speeds
