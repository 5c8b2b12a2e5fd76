"""Batch IDM policy of PDM-Closed (reference ``proposal/batch_idm_policy.py``): a set of longitudinal policies and one Euler step.

A policy set holds one value per policy for each IDM parameter (``(L,)`` arrays). Proposals index
into it with their ``longitudinal_idx``; the step is vectorised over every proposal at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.idm import idm_acceleration, idm_acceleration_scalar
from llm_assist.planners.pdm.params import IDM_PARAM_NAMES, PDMParams

FloatArray = npt.NDArray[np.float64]

__all__ = ["IDMPolicySet", "idm_step", "idm_step_scalar"]


@dataclass(frozen=True, eq=False)
class IDMPolicySet:
    """``L`` longitudinal IDM policies (parameters zipped per policy).

    Attributes:
        fallback_target_velocity: ``(L,)`` [m/s], used where the lane has no speed limit.
        speed_limit_fraction: ``(L,)`` target speed as a fraction of the limit (or fallback).
        min_gap_to_lead_agent: ``(L,)`` IDM ``s0`` [m].
        headway_time: ``(L,)`` IDM ``T`` [s].
        accel_max: ``(L,)`` IDM ``a`` [m/s^2].
        decel_max: ``(L,)`` IDM ``b`` [m/s^2], positive.
    """

    fallback_target_velocity: FloatArray
    speed_limit_fraction: FloatArray
    min_gap_to_lead_agent: FloatArray
    headway_time: FloatArray
    accel_max: FloatArray
    decel_max: FloatArray

    def __post_init__(self) -> None:
        n = None
        for name in IDM_PARAM_NAMES:
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if n is None:
                n = len(arr)
            if len(arr) != n or n == 0:
                raise ValueError(f"IDMPolicySet.{name}: expected {n} values, got {len(arr)}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"IDMPolicySet.{name}: values must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.accel_max <= 0) or np.any(self.decel_max <= 0):
            raise ValueError("IDMPolicySet: accel_max and decel_max must be > 0")
        if np.any(self.min_gap_to_lead_agent <= 0):
            raise ValueError("IDMPolicySet: min_gap_to_lead_agent must be > 0")

    def __len__(self) -> int:
        return len(self.speed_limit_fraction)

    @staticmethod
    def from_params(params: PDMParams) -> IDMPolicySet:
        """Policies of a parameter record (scalars broadcast, lists zipped)."""
        return IDMPolicySet(**{n: params.policy_array(n) for n in IDM_PARAM_NAMES})

    def target_velocities(self, speed_limit_mps: float | None) -> FloatArray:
        """``(L,)`` target speeds: fraction x lane limit, or fraction x fallback without one."""
        if speed_limit_mps is not None:
            return self.speed_limit_fraction * float(speed_limit_mps)
        return self.speed_limit_fraction * self.fallback_target_velocity

    def column(self, name: str) -> FloatArray:
        """One parameter's ``(L,)`` array by name."""
        if name not in IDM_PARAM_NAMES:
            raise KeyError(f"{name!r} is not an IDM parameter; known: {IDM_PARAM_NAMES}")
        arr: FloatArray = getattr(self, name)
        return arr


def idm_step(
    progress_m: FloatArray,
    velocity_mps: FloatArray,
    lead_progress_m: FloatArray,
    lead_velocity_mps: FloatArray,
    lead_rear_length_m: FloatArray,
    target_velocity_mps: FloatArray,
    min_gap_m: FloatArray,
    headway_s: FloatArray,
    accel_max_mps2: FloatArray,
    decel_max_mps2: FloatArray,
    dt_s: float,
    *,
    exponent: float = 10.0,
    clamp_desired_gap: bool = False,
    clamp_velocity: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """One explicit Euler IDM step for a batch of proposals (all arrays ``(N,)``).

    ``s* = s0 + v T + v (v - v_l) / (2 sqrt(a b))``, ``s = max(x_l - x - l_r, s0)``,
    ``dv = clip(a (1 - (v / v0)^delta - (s* / s)^2), -b, a)``; the progress uses the old speed.

    Args:
        progress_m: Progress along the path.
        velocity_mps: Speed.
        lead_progress_m: Lead progress.
        lead_velocity_mps: Lead speed along the ego heading.
        lead_rear_length_m: Lead rear length subtracted from the gap.
        target_velocity_mps: Desired free-road speed ``v0``.
        min_gap_m: ``s0``.
        headway_s: ``T``.
        accel_max_mps2: ``a``.
        decel_max_mps2: ``b``.
        dt_s: Step [s].
        exponent: ``delta``.
        clamp_desired_gap: Clamp ``s*`` at 0 (fix of quirk 6).
        clamp_velocity: Clamp the new speed at 0 (fix of quirk 7).

    Returns:
        New progress and speed.
    """
    v = velocity_mps
    # v0 = 0 (the reference divides by zero): standing still is the free-road equilibrium.
    dv = idm_acceleration(v, lead_velocity_mps, lead_progress_m - progress_m - lead_rear_length_m,
                          target_velocity_mps, min_gap_m, headway_s, accel_max_mps2,
                          decel_max_mps2, exponent, clamp="total" if clamp_desired_gap else "none",
                          zero_target="stand")
    dv = np.minimum(np.maximum(dv, -decel_max_mps2), accel_max_mps2)
    new_v = v + dt_s * dv
    if clamp_velocity:
        new_v = np.maximum(new_v, 0.0)
    return progress_m + dt_s * v, new_v


def idm_step_scalar(
    progress_m: float,
    velocity_mps: float,
    lead_progress_m: float,
    lead_velocity_mps: float,
    lead_rear_length_m: float,
    target_velocity_mps: float,
    min_gap_m: float,
    headway_s: float,
    accel_max_mps2: float,
    decel_max_mps2: float,
    dt_s: float,
    *,
    exponent: float = 10.0,
    clamp_desired_gap: bool = False,
    clamp_velocity: bool = False,
) -> tuple[float, float]:
    """:func:`idm_step` for one proposal in plain floats (the output extension loop)."""
    v = velocity_mps
    dv = idm_acceleration_scalar(
        v, lead_velocity_mps, lead_progress_m - progress_m - lead_rear_length_m,
        target_velocity_mps, min_gap_m, headway_s, accel_max_mps2, decel_max_mps2, exponent,
        clamp="total" if clamp_desired_gap else "none", zero_target="stand")
    dv = min(max(dv, -decel_max_mps2), accel_max_mps2)
    new_v = v + dt_s * dv
    if clamp_velocity:
        new_v = max(new_v, 0.0)
    return progress_m + dt_s * v, new_v
