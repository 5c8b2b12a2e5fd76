"""``PDMClosedConfig``: every constant of PDM-Closed in one frozen, validated record, plus presets.

The values are those of tuplan_garage's ``pdm_closed_planner.yaml`` and the constants hard-coded
in its modules (tuplan_garage ``planning/simulation/planner/pdm_planner/``; docs/pdm_closed.md). Each reference quirk that changes behaviour is a
named boolean in :class:`PDMQuirks` (quirk flags: docs/pdm_closed.md); :data:`FAITHFUL` keeps them all and reproduces the
reference, :data:`FIXED` turns the harmful ones off. The LLM-facing knobs (lateral offsets and
IDM parameters) are not here but in :class:`~llm_assist.planners.pdm.params.PDMParams`; the
config carries the default set.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from llm_assist.core.checks import check_non_negative, check_positive
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.planners.pdm.params import PDMParams
from llm_assist.sim.controller import BicycleConfig

__all__ = [
    "FAITHFUL",
    "FIXED",
    "PRESETS",
    "BicycleConfig",
    "BrakeConfig",
    "BrakeInfraction",
    "ComfortBounds",
    "IDMConfig",
    "ObservationConfig",
    "PDMClosedConfig",
    "PDMQuirks",
    "RouteConfig",
    "SamplingConfig",
    "ScorerConfig",
    "TrackerConfig",
]


def _check(cond: bool, owner: str, name: str, value: Any, rule: str) -> None:
    if not cond:
        raise ValueError(f"{owner}.{name} must be {rule}, got {value!r}")


@dataclass(frozen=True, slots=True)
class SamplingConfig:
    """Time grid of proposals, output and forecast (the reference's planner YAML defaults).

    Attributes:
        dt_s: Interval of proposals and output trajectory (both must be equal in the reference).
        proposal_num_poses: Proposal horizon in steps (40 = 4 s, 41 states with t = 0).
        trajectory_num_poses: Output horizon in steps (80 = 8 s, 81 states).
        forecast_stride: Forecast resolution in steps (2 = 0.2 s; odd indices reuse the previous
            even map, quirk 17).
        ttc_horizon_steps: Extra forecast needed by the TTC projection (``int(1 / dt)`` = 10).
    """

    dt_s: float = 0.1
    proposal_num_poses: int = 40
    trajectory_num_poses: int = 80
    forecast_stride: int = 2
    ttc_horizon_steps: int = 10

    def __post_init__(self) -> None:
        check_positive(self, "dt_s", "proposal_num_poses", "trajectory_num_poses", "forecast_stride")
        for n in ("proposal_num_poses", "trajectory_num_poses", "forecast_stride",
                  "ttc_horizon_steps"):
            _check(isinstance(getattr(self, n), int), "SamplingConfig", n, getattr(self, n),
                   "an int")
        _check(self.trajectory_num_poses >= self.proposal_num_poses, "SamplingConfig",
               "trajectory_num_poses", self.trajectory_num_poses, ">= proposal_num_poses")
        _check(self.proposal_num_poses >= 3, "SamplingConfig", "proposal_num_poses",
               self.proposal_num_poses, ">= 3 (the profile fits need 2 accelerations)")

    @property
    def dt_us(self) -> int:
        """The interval in microseconds (``int(dt * 1e6)`` as the reference)."""
        return int(self.dt_s * 1e6)

    @property
    def forecast_num_samples(self) -> int:
        """Forecast horizon in steps: ``max(proposal + 1 s, trajectory)`` (80)."""
        return max(self.proposal_num_poses + self.ttc_horizon_steps, self.trajectory_num_poses)

    @property
    def num_forecast_maps(self) -> int:
        """Number of forecast occupancy maps (41 at 0, 0.2, ..., 8.0 s)."""
        return self.forecast_num_samples // self.forecast_stride + 1


@dataclass(frozen=True, slots=True)
class ObservationConfig:
    """Object filtering (reference ``observation/pdm_object_manager.py``).

    Attributes:
        map_radius_m: Objects farther than this from the ego centre are dropped; also the
            half-size of the drivable-map square patch (the drivable-area map). 0 disables the object filter.
        max_vehicles: Nearest vehicles kept.
        max_pedestrians: Nearest pedestrians kept.
        max_bicycles: Nearest bicycles kept.
        max_static_objects: Nearest static objects kept.
    """

    map_radius_m: float = 50.0
    max_vehicles: int = 50
    max_pedestrians: int = 25
    max_bicycles: int = 10
    max_static_objects: int = 50

    def __post_init__(self) -> None:
        check_non_negative(self, "map_radius_m", "max_vehicles", "max_pedestrians", "max_bicycles",
                           "max_static_objects")


@dataclass(frozen=True, slots=True)
class RouteConfig:
    """Route correction and centerline search (reference ``utils/route_utils.py``, ``abstract_pdm_planner.py``).

    Attributes:
        candidate_patch_half_size_m: Square patch around the rear axle for roadblock candidates.
        heading_error_thresh_rad: Candidate lanes must point within this of the ego heading.
        displacement_thresh_m: Candidate lanes must have a baseline vertex this close.
        search_depth_backward: Backward BFS depth when the ego starts off-route.
        search_depth_forward: Forward BFS depth (off-route start and gap filling).
        centerline_search_depth: Roadblocks ahead used as the Dijkstra window.
        loop_overlap_area_m2: Connector overlap that marks a route loop.
    """

    candidate_patch_half_size_m: float = 1.0
    heading_error_thresh_rad: float = math.pi / 4
    displacement_thresh_m: float = 3.0
    search_depth_backward: int = 15
    search_depth_forward: int = 30
    centerline_search_depth: int = 30
    loop_overlap_area_m2: float = 1.0

    def __post_init__(self) -> None:
        check_positive(self, "candidate_patch_half_size_m", "heading_error_thresh_rad",
                       "displacement_thresh_m", "search_depth_backward", "search_depth_forward",
                       "centerline_search_depth")
        check_non_negative(self, "loop_overlap_area_m2")


@dataclass(frozen=True, slots=True)
class IDMConfig:
    """IDM constants that are not LLM parameters (reference ``proposal/batch_idm_policy.py``, ``proposal/pdm_generator.py``, leading-agent search).

    Attributes:
        acceleration_exponent: IDM delta (10, hard-coded in the reference; nuPlan's IDM uses 4).
        leading_agent_update_rate: Lead agents are searched every this many steps.
    """

    acceleration_exponent: float = 10.0
    leading_agent_update_rate: int = 2

    def __post_init__(self) -> None:
        check_positive(self, "acceleration_exponent", "leading_agent_update_rate")


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    """Batch LQR tracker (reference ``simulation/batch_lqr_utils.py``, ``simulation/batch_lqr.py``; nuPlan's ``lqr_tracker.yaml``).

    Attributes:
        q_longitudinal: Velocity-error weight.
        r_longitudinal: Acceleration weight.
        q_lateral: Weights of (lateral error, heading error, steering angle).
        r_lateral: Steering-rate weight.
        tracking_horizon: Look-ahead in steps (10 = 1 s).
        jerk_penalty: Regulariser of the velocity fit.
        curvature_rate_penalty: Regulariser of the curvature fit.
        initial_curvature_penalty: Small weight on the initial curvature (conditioning).
        stopping_proportional_gain: Gain of the stopping P controller.
        stopping_velocity_mps: Below this (reference and ego) the stopping controller acts.
    """

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    initial_curvature_penalty: float = 1e-10
    stopping_proportional_gain: float = 0.5
    stopping_velocity_mps: float = 0.2

    def __post_init__(self) -> None:
        check_positive(self, "q_longitudinal", "r_longitudinal", "r_lateral", "jerk_penalty",
                       "curvature_rate_penalty", "initial_curvature_penalty",
                       "stopping_proportional_gain", "stopping_velocity_mps")
        _check(isinstance(self.tracking_horizon, int) and self.tracking_horizon > 1,
               "TrackerConfig", "tracking_horizon", self.tracking_horizon, "an int > 1")
        _check(len(self.q_lateral) == 3
               and all(math.isfinite(q) and q >= 0 for q in self.q_lateral),
               "TrackerConfig", "q_lateral", self.q_lateral, "three finite weights >= 0")


@dataclass(frozen=True, slots=True)
class ComfortBounds:
    """nuPlan's comfort bounds (reference ``scoring/pdm_comfort_metrics.py``), all strict.

    Attributes:
        max_lon_accel_mps2: Upper longitudinal acceleration bound.
        min_lon_accel_mps2: Lower longitudinal acceleration bound.
        max_abs_lat_accel_mps2: Lateral acceleration bound.
        max_abs_jerk_mps3: Jerk-magnitude bound.
        max_abs_lon_jerk_mps3: Longitudinal jerk bound.
        max_abs_yaw_accel_radps2: Yaw-acceleration bound.
        max_abs_yaw_rate_radps: Yaw-rate bound.
    """

    max_lon_accel_mps2: float = 2.40
    min_lon_accel_mps2: float = -4.05
    max_abs_lat_accel_mps2: float = 4.89
    max_abs_jerk_mps3: float = 8.37
    max_abs_lon_jerk_mps3: float = 4.13
    max_abs_yaw_accel_radps2: float = 1.93
    max_abs_yaw_rate_radps: float = 0.95

    def __post_init__(self) -> None:
        check_positive(self, "max_lon_accel_mps2", "max_abs_lat_accel_mps2", "max_abs_jerk_mps3",
                       "max_abs_lon_jerk_mps3", "max_abs_yaw_accel_radps2", "max_abs_yaw_rate_radps")
        _check(math.isfinite(self.min_lon_accel_mps2) and self.min_lon_accel_mps2 < 0,
               "ComfortBounds", "min_lon_accel_mps2", self.min_lon_accel_mps2, "finite and < 0")


@dataclass(frozen=True, slots=True)
class ScorerConfig:
    """PDM scorer constants (reference ``scoring/pdm_scorer.py``).

    Attributes:
        weight_progress: Weight of the normalised progress.
        weight_ttc: Weight of the TTC score.
        weight_comfort: Weight of the comfort score.
        direction_compliance_threshold_m: Oncoming travel below this scores 1.0.
        direction_violation_threshold_m: Oncoming travel below this scores 0.5 (else 0).
        ttc_stopped_speed_mps: TTC ignores steps where the ego is slower than this.
        progress_distance_threshold_m: Normalisation guard of the progress metric.
        collision_stopped_speed_mps: Ego at most this fast counts as stopped (collision type).
        track_stopped_speed_mps: Agents at most this fast count as stopped.
        agent_ahead_tolerance_rad: Bearing below this is "ahead" (30 deg).
        agent_behind_tolerance_rad: Bearing above this is "behind" (150 deg).
        ttc_future_steps: Projection offsets of the TTC check in steps (0, 0.3, 0.6, 0.9 s).
        static_collision_score: No-collision score of an at-fault hit of a static object.
        comfort: The comfort bounds.
    """

    weight_progress: float = 5.0
    weight_ttc: float = 5.0
    weight_comfort: float = 2.0
    direction_compliance_threshold_m: float = 2.0
    direction_violation_threshold_m: float = 6.0
    ttc_stopped_speed_mps: float = 5e-3
    progress_distance_threshold_m: float = 0.1
    collision_stopped_speed_mps: float = 5e-2
    track_stopped_speed_mps: float = 5e-2
    agent_ahead_tolerance_rad: float = math.radians(30.0)
    agent_behind_tolerance_rad: float = math.radians(150.0)
    ttc_future_steps: tuple[int, ...] = (0, 3, 6, 9)
    static_collision_score: float = 0.5
    comfort: ComfortBounds = field(default_factory=ComfortBounds)

    def __post_init__(self) -> None:
        check_non_negative(self, "weight_progress", "weight_ttc", "weight_comfort",
                           "ttc_stopped_speed_mps", "progress_distance_threshold_m",
                           "collision_stopped_speed_mps", "track_stopped_speed_mps",
                           "static_collision_score")
        _check(self.weight_progress + self.weight_ttc + self.weight_comfort > 0, "ScorerConfig",
               "weights", (self.weight_progress, self.weight_ttc, self.weight_comfort),
               "not all zero")
        _check(0 < self.direction_compliance_threshold_m <= self.direction_violation_threshold_m,
               "ScorerConfig", "direction thresholds",
               (self.direction_compliance_threshold_m, self.direction_violation_threshold_m),
               "0 < compliance <= violation")
        _check(0 < self.agent_ahead_tolerance_rad < self.agent_behind_tolerance_rad <= math.pi,
               "ScorerConfig", "bearing tolerances",
               (self.agent_ahead_tolerance_rad, self.agent_behind_tolerance_rad),
               "0 < ahead < behind <= pi")
        _check(len(self.ttc_future_steps) > 0
               and all(isinstance(s, int) and s >= 0 for s in self.ttc_future_steps),
               "ScorerConfig", "ttc_future_steps", self.ttc_future_steps,
               "a non-empty tuple of ints >= 0")

    @property
    def weights(self) -> tuple[float, float, float]:
        """(progress, ttc, comfort) weights."""
        return (self.weight_progress, self.weight_ttc, self.weight_comfort)


class BrakeInfraction(StrEnum):
    """Which infraction time triggers the emergency brake."""

    COLLISION = "collision"
    TTC = "ttc"


@dataclass(frozen=True, slots=True)
class BrakeConfig:
    """Emergency brake (reference ``utils/pdm_emergency_brake.py``).

    Attributes:
        time_to_infraction_threshold_s: Brake if the best proposal's infraction is this close.
        max_ego_speed_mps: ... and the ego is at most this fast (low-speed only, quirk 12).
        max_long_accel_mps2: Upper clip of the brake controller.
        min_long_accel_mps2: Lower clip of the brake controller.
        infraction: ``collision`` (at-fault collision time) or ``ttc``.
    """

    time_to_infraction_threshold_s: float = 2.0
    max_ego_speed_mps: float = 5.0
    max_long_accel_mps2: float = 2.40
    min_long_accel_mps2: float = -4.05
    infraction: BrakeInfraction = BrakeInfraction.COLLISION

    def __post_init__(self) -> None:
        check_non_negative(self, "time_to_infraction_threshold_s", "max_ego_speed_mps",
                           "max_long_accel_mps2")
        _check(math.isfinite(self.min_long_accel_mps2) and self.min_long_accel_mps2 < 0,
               "BrakeConfig", "min_long_accel_mps2", self.min_long_accel_mps2, "finite and < 0")
        object.__setattr__(self, "infraction", BrakeInfraction(self.infraction))


@dataclass(frozen=True, slots=True)
class PDMQuirks:
    """Reference behaviours that a faithful re-implementation keeps (quirk flags: docs/pdm_closed.md).

    ``True`` reproduces tuplan_garage; ``False`` is the fix. Quirks not listed here are kept
    unconditionally because they are harmless or are conventions (argmax ties to the lowest index,
    translation-only forecasts, Dijkstra start distance 1, BFS without visited set, 0.2 s
    forecast resolution, lane-polygon drivable map, "oncoming" = off the route lanes).

    Attributes:
        first_step_lead_zero: Quirk 1. The lead at t = 1 is copied from the never-filled index 0
            (all zeros), so every proposal brakes near ``-decel_max`` for the first 0.1 s. Fix:
            search the lead at t = 1 as well.
        lead_buffer_leak: Quirks 2-3. One lead 3-vector is shared by the proposals of a path at a
            step, so unwritten fields (velocity for a red light or free road, rear length for an
            agent) keep the previous proposal's values. Fix: reset per proposal (red light and
            free road get velocity 0, agents rear length 0).
        paths_fixed_after_first_iteration: Quirk 4. Centerline and offset paths are built at
            iteration 0 only (offsets are still rebuilt from that centerline when the LLM changes
            them). Fix: rebuild them from the current starting lane every step.
        idm_unclamped_desired_gap: Quirk 6. ``s*`` may be negative and its square still brakes.
            Fix: clamp ``s*`` at 0.
        idm_allow_reverse: Quirk 7. The IDM speed is not clamped at 0 (small reversals). Fix:
            clamp it at 0.
        zero_output_velocities: Quirk 8. The output states carry poses only (velocities and
            accelerations 0). Fix (default in both presets, it does not change any pose): fill
            ``velocity_x`` / ``acceleration_x`` from the IDM rollout.
        yaw_default_window: Quirk 10. The yaw-rate and yaw-acceleration filters use SciPy's window
            of 5 instead of the whole horizon. Fix: use the horizon window as intended.
        reference_jerk_band: Not in the spec's list, found in the reference source: the jerk
            regulariser of the velocity fit is built with an assignment that overwrites its +1
            band, so it penalises ``a_i`` instead of ``a_{i+1} - a_i`` (all rows but the last).
            Fix: the first-difference matrix nuPlan's own tracker uses.
        progress_clip_negative: Quirk 11 (the 2024 fix, kept in both presets). Raw progress is
            clipped at 0; ``False`` gives the paper-era behaviour.
        brake_reverse_poses: Quirk 12. The brake trajectory is a pose line at a P-controller
            "correcting velocity" that is negative for 0.2 < v < 4.05 m/s, i.e. runs backwards.
            Fix: poses of a constant-deceleration stop at ``min_long_accel``.
        persistent_ignore_lists: Quirk 15. Objects (and red lights) the ego once overlapped are
            ignored for the rest of the scenario. Fix: only those it overlaps now are ignored.
    """

    first_step_lead_zero: bool = True
    lead_buffer_leak: bool = True
    paths_fixed_after_first_iteration: bool = True
    idm_unclamped_desired_gap: bool = True
    idm_allow_reverse: bool = True
    zero_output_velocities: bool = False
    yaw_default_window: bool = True
    reference_jerk_band: bool = True
    progress_clip_negative: bool = True
    brake_reverse_poses: bool = True
    persistent_ignore_lists: bool = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            _check(isinstance(v, bool), "PDMQuirks", f.name, v, "a bool")


@dataclass(frozen=True, slots=True)
class PDMClosedConfig:
    """Complete configuration of PDM-Closed.

    Attributes:
        name: Preset name (informative).
        sampling: Time grids.
        observation: Object filtering.
        route: Route correction and centerline search.
        idm: IDM constants.
        tracker: Batch LQR tracker.
        bicycle: Kinematic bicycle model.
        scorer: Scorer constants and weights.
        brake: Emergency brake.
        quirks: Reference quirks (see :class:`PDMQuirks`).
        vehicle: Ego vehicle geometry.
        params: Default LLM-facing parameters (the reference YAML values).
    """

    name: str = "faithful"
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    idm: IDMConfig = field(default_factory=IDMConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    bicycle: BicycleConfig = field(default_factory=BicycleConfig)
    scorer: ScorerConfig = field(default_factory=ScorerConfig)
    brake: BrakeConfig = field(default_factory=BrakeConfig)
    quirks: PDMQuirks = field(default_factory=PDMQuirks)
    vehicle: VehicleParameters = PACIFICA
    params: PDMParams = field(default_factory=PDMParams)

    def __post_init__(self) -> None:
        expected = {
            "sampling": SamplingConfig, "observation": ObservationConfig, "route": RouteConfig,
            "idm": IDMConfig, "tracker": TrackerConfig, "bicycle": BicycleConfig,
            "scorer": ScorerConfig, "brake": BrakeConfig, "quirks": PDMQuirks,
            "vehicle": VehicleParameters, "params": PDMParams,
        }
        for name, cls in expected.items():
            v = getattr(self, name)
            _check(isinstance(v, cls), "PDMClosedConfig", name, type(v).__name__,
                   f"a {cls.__name__}")
        sc = self.sampling
        _check(max(self.scorer.ttc_future_steps) <= sc.forecast_num_samples - sc.proposal_num_poses,
               "PDMClosedConfig", "scorer.ttc_future_steps", self.scorer.ttc_future_steps,
               "within the forecast horizon")

    def replace(self, **changes: Any) -> PDMClosedConfig:
        """A copy with top-level fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_quirks(self, **flags: bool) -> PDMClosedConfig:
        """A copy with some quirk flags changed (unknown names raise ``ValueError``)."""
        names = {f.name for f in dataclasses.fields(PDMQuirks)}
        unknown = sorted(set(flags) - names)
        if unknown:
            raise ValueError(f"unknown PDM quirk flag(s) {unknown}; known: {sorted(names)}")
        return dataclasses.replace(self, quirks=dataclasses.replace(self.quirks, **flags))

    @staticmethod
    def from_mapping(data: Mapping[str, Any]) -> PDMClosedConfig:
        """Build a config from a nested mapping (e.g. parsed YAML/JSON), starting from a preset.

        ``{"preset": "fixed", "quirks": {...}, "scorer": {...}, "params": {...}}``; unknown keys
        raise ``ValueError`` naming them.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"PDM config must be a mapping, got {type(data).__name__}")
        data = dict(data)
        preset = data.pop("preset", "faithful")
        if preset not in PRESETS:
            raise ValueError(f"unknown PDM preset {preset!r}; known: {sorted(PRESETS)}")
        base = PRESETS[preset]
        changes: dict[str, Any] = {}
        for key, value in data.items():
            if key == "params":
                changes[key] = PDMParams.from_mapping(value, base=base.params)
            elif key == "name":
                changes[key] = str(value)
            elif key in _GROUPS:
                changes[key] = _replace_group(getattr(base, key), value, key)
            else:
                raise ValueError(f"unknown PDM config key {key!r}; known: "
                                 f"{sorted([*_GROUPS, 'params', 'preset', 'name'])}")
        return dataclasses.replace(base, **changes)


_GROUPS = ("sampling", "observation", "route", "idm", "tracker", "bicycle", "scorer", "brake",
           "quirks")


def _replace_group(group: Any, values: Any, where: str) -> Any:
    if not isinstance(values, Mapping):
        raise ValueError(f"PDM config {where!r} must be a mapping, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(group)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in PDM config {where!r}; known: "
                         f"{sorted(names)}")
    fixed: dict[str, Any] = {}
    for k, v in values.items():
        current = getattr(group, k)
        if isinstance(current, tuple) and isinstance(v, Iterable) and not isinstance(v, str):
            v = tuple(v)
        if dataclasses.is_dataclass(current) and isinstance(v, Mapping):
            v = _replace_group(current, v, f"{where}.{k}")
        fixed[k] = v
    try:
        return dataclasses.replace(group, **fixed)
    except TypeError as exc:
        raise ValueError(f"PDM config {where!r}: {exc}") from None


FAITHFUL = PDMClosedConfig()
"""Reproduces tuplan_garage's PDM-Closed (commit b51d5d0), quirks included."""

FIXED = PDMClosedConfig(
    name="fixed",
    quirks=PDMQuirks(
        first_step_lead_zero=False,
        lead_buffer_leak=False,
        paths_fixed_after_first_iteration=False,
        idm_unclamped_desired_gap=False,
        idm_allow_reverse=False,
        zero_output_velocities=False,
        yaw_default_window=False,
        reference_jerk_band=False,
        progress_clip_negative=True,
        brake_reverse_poses=False,
        persistent_ignore_lists=False,
    ),
)
"""The reference with its harmful quirks fixed (see :class:`PDMQuirks`)."""

WIDE_OFFSETS = dataclasses.replace(
    FAITHFUL, name="wide_offsets",
    params=dataclasses.replace(FAITHFUL.params, lateral_offsets=(-3.0, -2.0, -1.0, 1.0, 2.0, 3.0)))
"""The faithful planner with paths at +-1, +-2 and +-3 m: the best fixed parameter set on the
distillation's training seeds (docs/llm_assist.md), a parameter change beside the reference."""

PRESETS: Mapping[str, PDMClosedConfig] = {"faithful": FAITHFUL, "fixed": FIXED,
                                          "wide_offsets": WIDE_OFFSETS}
"""Named presets."""
