"""Simulation configuration: frozen, validated dataclasses with the two nuPlan challenge presets.

``CLOSED_LOOP_NONREACTIVE`` and ``CLOSED_LOOP_REACTIVE`` are nuPlan's ``closed_loop_*_agents``
settings (devkit ``script/config/simulation/*.yaml``; docs/simulator.md). Override single
fields with ``dataclasses.replace``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from llm_assist.core.indices import ObjectType
from llm_assist.sim.controller import BicycleConfig, LQRConfig
from llm_assist.sim.planner import BUFFER_SIZE


class SimMode(StrEnum):
    """How the other road users behave."""

    NONREACTIVE = "nonreactive"  # log replay of every tracked object (CLS-NR)
    REACTIVE = "reactive"  # IDM agents for the vehicles of the first frame (CLS-R)

    @classmethod
    def parse(cls, name: str) -> SimMode:
        """Parse ``reactive`` / ``nonreactive`` (also ``non-reactive``, ``nr``, ``r``)."""
        key = name.strip().lower().replace("-", "").replace("_", "")
        aliases = {"nr": "nonreactive", "r": "reactive", "closedloopnonreactiveagents": "nonreactive",
                   "closedloopreactiveagents": "reactive"}
        key = aliases.get(key, key)
        try:
            return cls(key)
        except ValueError:
            raise ValueError(f"unknown simulation mode {name!r} (reactive | nonreactive)") from None


class ControllerKind(StrEnum):
    """Which ego controller propagates the ego."""

    TWO_STAGE = "two_stage"  # LQR tracker + kinematic bicycle (nuPlan closed loop)
    PERFECT_TRACKING = "perfect_tracking"  # the ego lands on the planned trajectory

    @classmethod
    def parse(cls, name: str) -> ControllerKind:
        """Parse ``two_stage`` / ``perfect_tracking``."""
        try:
            return cls(name)
        except ValueError:
            raise ValueError(f"unknown controller {name!r} "
                             f"({' | '.join(c.value for c in cls)})") from None


@dataclass(frozen=True, slots=True)
class IDMAgentsConfig:
    """Reactive agents (nuPlan ``idm_agents_observation.yaml``).

    Attributes:
        target_velocity_mps: Desired speed until a segment with a speed limit is seen.
        min_gap_to_lead_agent_m: IDM jam distance s0.
        headway_time_s: IDM time headway T.
        accel_max_mps2: IDM maximum acceleration.
        decel_max_mps2: IDM comfortable deceleration (positive).
        acceleration_exponent: IDM free-road exponent.
        minimum_path_length_m: Route extension keeps at least this + T · v0 of path ahead.
        radius_m: Agents farther than this from the ego centre are removed for good.
        max_route_length: Route segments kept per agent (nuPlan's deque length).
        open_loop_types: Object types replayed from the log (and seen by the agents as obstacles).
    """

    target_velocity_mps: float = 10.0
    min_gap_to_lead_agent_m: float = 1.0
    headway_time_s: float = 1.5
    accel_max_mps2: float = 1.0
    decel_max_mps2: float = 2.0
    acceleration_exponent: float = 4.0
    minimum_path_length_m: float = 20.0
    radius_m: float = 100.0
    max_route_length: int = 5
    open_loop_types: frozenset[ObjectType] = field(
        default_factory=lambda: frozenset({
            ObjectType.PEDESTRIAN, ObjectType.BARRIER, ObjectType.CZONE_SIGN,
            ObjectType.TRAFFIC_CONE, ObjectType.GENERIC_OBJECT,
        })
    )

    def __post_init__(self) -> None:
        for name in ("target_velocity_mps", "accel_max_mps2", "decel_max_mps2", "radius_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IDMAgentsConfig.{name} must be > 0")
        for name in ("min_gap_to_lead_agent_m", "headway_time_s", "minimum_path_length_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"IDMAgentsConfig.{name} must be >= 0")
        if self.max_route_length < 1:
            raise ValueError("IDMAgentsConfig.max_route_length must be >= 1")
        if ObjectType.VEHICLE in self.open_loop_types:
            raise ValueError("IDMAgentsConfig.open_loop_types cannot contain VEHICLE")


@dataclass(frozen=True, slots=True)
class SimConfig:
    """One closed-loop simulation setting.

    Attributes:
        mode: Non-reactive (log replay) or reactive (IDM agents) observations.
        controller: The ego controller.
        lqr: LQR tracker parameters (two-stage controller).
        bicycle: Motion model parameters (two-stage controller).
        idm: Reactive agent parameters (reactive mode).
        buffer_size: Samples in the planner's input buffer (22 = 2.1 s at 0.1 s).
    """

    mode: SimMode = SimMode.NONREACTIVE
    controller: ControllerKind = ControllerKind.TWO_STAGE
    lqr: LQRConfig = field(default_factory=LQRConfig)
    bicycle: BicycleConfig = field(default_factory=BicycleConfig)
    idm: IDMAgentsConfig = field(default_factory=IDMAgentsConfig)
    buffer_size: int = BUFFER_SIZE

    def __post_init__(self) -> None:
        if not isinstance(self.mode, SimMode):
            raise ValueError(f"SimConfig.mode must be a SimMode, got {self.mode!r}")
        if not isinstance(self.controller, ControllerKind):
            raise ValueError(f"SimConfig.controller must be a ControllerKind, got {self.controller!r}")
        if self.buffer_size < 1:
            raise ValueError("SimConfig.buffer_size must be >= 1")


CLOSED_LOOP_NONREACTIVE = SimConfig(mode=SimMode.NONREACTIVE)
"""nuPlan's ``closed_loop_nonreactive_agents`` (CLS-NR)."""

CLOSED_LOOP_REACTIVE = SimConfig(mode=SimMode.REACTIVE)
"""nuPlan's ``closed_loop_reactive_agents`` (CLS-R)."""


def preset(mode: SimMode | str) -> SimConfig:
    """The challenge preset for a mode."""
    m = mode if isinstance(mode, SimMode) else SimMode.parse(mode)
    return CLOSED_LOOP_REACTIVE if m is SimMode.REACTIVE else CLOSED_LOOP_NONREACTIVE
