"""Metric parameters: nuPlan's closed-loop configuration as a validated frozen dataclass.

Every threshold of the nuPlan closed-loop metric set lives here with its unit. The defaults are
the values of nuplan-devkit's Hydra YAML for the ``closed_loop_{nonreactive,reactive}_agents``
challenges (identical for both). Reference quirks that a user might want to switch off are named
flags; the defaults reproduce the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import StrEnum
from types import MappingProxyType
from typing import Any

from llm_assist.core.jsonio import dumps, to_json_data


class PercentileRule(StrEnum):
    """How P90 statistics pick an order statistic (``closest_observation``)."""

    NUMPY_1_23 = "numpy_1_23"  # the devkit's pinned numpy: ties at g = 0 go to the even index
    NUMPY_2 = "numpy_2"  # numpy >= 2.0.1: ties at g = 0 go to the odd index


@dataclass(frozen=True, slots=True)
class ComfortBounds:
    """Strict bounds of ``ego_is_comfortable``'s six signals (all samples must satisfy them).

    Attributes:
        min_lon_accel_mps2: Lower bound of the longitudinal (centre) acceleration.
        max_lon_accel_mps2: Upper bound of the longitudinal acceleration.
        max_abs_lat_accel_mps2: Bound of |lateral acceleration|.
        max_abs_yaw_rate_radps: Bound of |yaw rate|.
        max_abs_yaw_accel_radps2: Bound of |yaw acceleration|.
        max_abs_lon_jerk_mps3: Bound of |longitudinal jerk|.
        max_abs_mag_jerk_mps3: Bound of |d/dt of the acceleration magnitude|.
    """

    min_lon_accel_mps2: float = -4.05
    max_lon_accel_mps2: float = 2.40
    max_abs_lat_accel_mps2: float = 4.89
    max_abs_yaw_rate_radps: float = 0.95
    max_abs_yaw_accel_radps2: float = 1.93
    max_abs_lon_jerk_mps3: float = 4.13
    max_abs_mag_jerk_mps3: float = 8.37

    def __post_init__(self) -> None:
        for f in fields(self):
            if not math.isfinite(getattr(self, f.name)):
                raise ValueError(f"ComfortBounds.{f.name} must be finite")
        if self.min_lon_accel_mps2 >= self.max_lon_accel_mps2:
            raise ValueError("ComfortBounds: min_lon_accel_mps2 must be < max_lon_accel_mps2")


DEFAULT_WEIGHTS = MappingProxyType({
    "ego_progress_along_expert_route": 5.0,
    "time_to_collision_within_bound": 5.0,
    "speed_limit_compliance": 4.0,
    "ego_is_comfortable": 2.0,
})
DEFAULT_MULTIPLIERS = (
    "no_ego_at_fault_collisions",
    "drivable_area_compliance",
    "ego_is_making_progress",
    "driving_direction_compliance",
)


@dataclass(frozen=True, slots=True)
class MetricsConfig:
    """Parameters of the nuPlan closed-loop metric set and score.

    Attributes:
        comfort: Bounds of the comfort signals.
        stopped_speed_threshold_mps: Ego / track speed at or below which it counts as stopped
            in collision classification.
        max_collisions_vru: At-fault VRU collisions tolerated (score max(0, 1 - n/(m+1))).
        max_collisions_vehicle: At-fault vehicle collisions tolerated.
        max_collisions_object: At-fault static-object collisions tolerated.
        drivable_max_violation_m: A corner this far (or farther) from the drivable area fails.
        direction_compliance_m: Backwards progress within the horizon below this scores 1.
        direction_violation_m: ... below this scores 0.5, otherwise 0.
        direction_time_horizon_s: Horizon of the backwards-progress window (the devkit's YAML
            gives the int 1; its value is printed into a time-series unit).
        progress_threshold_m: Progress floor of ``ego_progress_along_expert_route`` (the docs
            say 0.1 m; code and YAML use 2 m).
        min_progress_ratio: ``ego_is_making_progress`` needs a ratio at least this high.
        ttc_time_step_s: Projection step of the time-to-collision search.
        ttc_time_horizon_s: Projection horizon (exclusive: 3.0 s is never tested).
        ttc_least_min_s: TTC must be strictly above this at every sample.
        ttc_stopped_speed_mps: TTC is not computed at ego speeds at or below this.
        max_overspeed_mps: Overspeed normaliser of ``speed_limit_compliance``.
        max_lane_change_fail_rate: Reported by ``ego_lane_change`` only.
        p90_rule: Order-statistic rule of P90 statistics.
        yaw_window_length: Savitzky-Golay window of the yaw-rate / yaw-acceleration signals
            (the devkit passes 15 to a function that ignores it, so 5 is effective).
        corners_seed_index: The history index at which nuPlan's corner route extraction seeds
            its candidate set from a fresh map search (a devkit quirk: 1 rather than 0).
        weights: Weights of the weighted metrics.
        multipliers: Names of the multiplier metrics.
    """

    comfort: ComfortBounds = field(default_factory=ComfortBounds)
    stopped_speed_threshold_mps: float = 5e-2
    max_collisions_vru: int = 0
    max_collisions_vehicle: int = 0
    max_collisions_object: int = 1
    drivable_max_violation_m: float = 0.3
    direction_compliance_m: float = 2.0
    direction_violation_m: float = 6.0
    direction_time_horizon_s: float = 1
    progress_threshold_m: float = 2.0
    min_progress_ratio: float = 0.2
    ttc_time_step_s: float = 0.1
    ttc_time_horizon_s: float = 3.0
    ttc_least_min_s: float = 0.95
    ttc_stopped_speed_mps: float = 5e-3
    max_overspeed_mps: float = 2.23
    max_lane_change_fail_rate: float = 0.3
    p90_rule: PercentileRule = PercentileRule.NUMPY_1_23
    yaw_window_length: int = 5
    corners_seed_index: int = 1
    weights: MappingProxyType[str, float] = field(default_factory=lambda: DEFAULT_WEIGHTS)
    multipliers: tuple[str, ...] = DEFAULT_MULTIPLIERS

    def __post_init__(self) -> None:
        positive = ("drivable_max_violation_m", "direction_time_horizon_s", "ttc_time_step_s",
                    "ttc_time_horizon_s")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MetricsConfig.{name} must be finite and > 0, got {value}")
        non_negative = ("stopped_speed_threshold_mps", "direction_compliance_m",
                        "progress_threshold_m", "min_progress_ratio", "ttc_least_min_s",
                        "ttc_stopped_speed_mps", "max_overspeed_mps", "max_lane_change_fail_rate")
        for name in non_negative:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"MetricsConfig.{name} must be finite and >= 0, got {value}")
        if self.direction_violation_m < self.direction_compliance_m:
            raise ValueError("MetricsConfig: direction_violation_m must be >= direction_compliance_m")
        if self.ttc_time_step_s >= self.ttc_time_horizon_s:
            raise ValueError("MetricsConfig: ttc_time_step_s must be < ttc_time_horizon_s")
        for name in ("max_collisions_vru", "max_collisions_vehicle", "max_collisions_object"):
            if getattr(self, name) < 0:
                raise ValueError(f"MetricsConfig.{name} must be >= 0")
        if self.yaw_window_length < 4:
            raise ValueError("MetricsConfig.yaw_window_length must be >= 4 (cubic fit)")
        if self.corners_seed_index not in (0, 1):
            raise ValueError("MetricsConfig.corners_seed_index must be 0 or 1")
        if not isinstance(self.weights, MappingProxyType):
            object.__setattr__(self, "weights", MappingProxyType(dict(self.weights)))
        for name, w in self.weights.items():
            if not (math.isfinite(w) and w >= 0):
                raise ValueError(f"MetricsConfig.weights[{name!r}] must be finite and >= 0")
        overlap = set(self.weights) & set(self.multipliers)
        if overlap:
            raise ValueError(f"MetricsConfig: metrics both weighted and multiplier: {sorted(overlap)}")

    def __hash__(self) -> int:
        return hash(dumps(to_json_data(self.to_dict()), sort_keys=True))

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every parameter."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, ComfortBounds):
                v = {g.name: getattr(v, g.name) for g in fields(v)}
            elif isinstance(v, MappingProxyType):
                v = dict(v)
            elif isinstance(v, tuple):
                v = list(v)
            elif isinstance(v, StrEnum):
                v = str(v)
            out[f.name] = v
        return out


CLOSED_LOOP = MetricsConfig()
"""nuPlan's closed-loop challenge (CLS-NR and CLS-R use the same metric parameters)."""

PRESETS: dict[str, MetricsConfig] = {"closed_loop": CLOSED_LOOP}
"""Named configurations."""
