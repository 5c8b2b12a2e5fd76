"""Ego vehicle parameters and the rear-axle / box-centre conventions (nuPlan's Pacifica)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import SE2Index

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class VehicleParameters:
    """Rigid vehicle geometry; every ego pose in the stack is a rear-axle pose.

    Attributes:
        width_m: Body width.
        front_length_m: Rear axle to front bumper.
        rear_length_m: Rear axle to rear bumper.
        wheel_base_m: Rear axle to front axle.
        cog_position_from_rear_axle_m: Centre of gravity ahead of the rear axle (unused by PDM).
        height_m: Body height (unused).
        name: Human-readable identifier.
    """

    width_m: float = 2.297
    front_length_m: float = 4.049
    rear_length_m: float = 1.127
    wheel_base_m: float = 3.089
    cog_position_from_rear_axle_m: float = 1.67
    height_m: float = 1.777
    name: str = "pacifica"

    def __post_init__(self) -> None:
        for field in ("width_m", "front_length_m", "rear_length_m", "wheel_base_m"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"VehicleParameters.{field} must be finite and > 0, got {value}")

    @property
    def length_m(self) -> float:
        """Bumper-to-bumper length."""
        return self.front_length_m + self.rear_length_m

    @property
    def half_length_m(self) -> float:
        """Half of the body length."""
        return self.length_m / 2.0

    @property
    def half_width_m(self) -> float:
        """Half of the body width."""
        return self.width_m / 2.0

    @property
    def rear_axle_to_center_m(self) -> float:
        """Distance from the rear axle forward to the box centre (1.461 m for the Pacifica)."""
        return self.half_length_m - self.rear_length_m

    def rear_axle_to_center(self, poses: FloatArray) -> FloatArray:
        """Box-centre poses ``(..., 3)`` from rear-axle poses ``(..., 3)``."""
        return translate_along_heading(poses, self.rear_axle_to_center_m)

    def center_to_rear_axle(self, poses: FloatArray) -> FloatArray:
        """Rear-axle poses ``(..., 3)`` from box-centre poses ``(..., 3)``."""
        return translate_along_heading(poses, -self.rear_axle_to_center_m)


PACIFICA = VehicleParameters()
"""nuPlan's ego vehicle (Chrysler Pacifica)."""


def translate_along_heading(poses: FloatArray, distance_m: float | FloatArray) -> FloatArray:
    """Move poses ``(..., 3)`` forward along their own heading by ``distance_m``."""
    poses = np.asarray(poses, dtype=np.float64)
    out = poses.copy()
    h = poses[..., SE2Index.HEADING]
    out[..., SE2Index.X] += distance_m * np.cos(h)
    out[..., SE2Index.Y] += distance_m * np.sin(h)
    return out
