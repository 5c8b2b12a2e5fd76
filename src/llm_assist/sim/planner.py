"""The planner interface the simulator calls (nuPlan's vocabulary, frozen records).

Planners implement ``compute_planner_trajectory``; the simulator always calls the final
``compute_trajectory``, which times the call and checks the output. A planner sees only the past
(the input buffer) unless it declares ``requires_scenario = True`` (an oracle such as log replay),
in which case ``initialize`` receives the scenario.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex, TrafficLightStatus
from llm_assist.core.units import DT_US
from llm_assist.world.map import Map
from llm_assist.world.scenario import Observation, Scenario

FloatArray = npt.NDArray[np.float64]

BUFFER_SIZE = 22
"""Samples in the planner's input buffer (nuPlan: 21 past + current at 0.1 s)."""

MIN_HORIZON_S = 8.0
"""A planned trajectory must cover at least this much time ahead of the current state."""


@dataclass(frozen=True, slots=True)
class PlannerInitialization:
    """Once per scenario.

    Attributes:
        map: The semantic map.
        route_roadblock_ids: Mission route, ordered roadblock / roadblock-connector ids.
        mission_goal: Goal rear-axle pose ``(3,)``.
    """

    map: Map
    route_roadblock_ids: tuple[str, ...]
    mission_goal: FloatArray


@dataclass(frozen=True, slots=True)
class PlannerInput:
    """Every step.

    Attributes:
        iteration: Closed-loop iteration index (0 at the scenario start).
        time_us: ``(K,)`` timestamps of the buffer, oldest first; the last is now.
        ego_states: ``(K, 11)`` ego states (``EgoIndex``, rear axle), oldest first.
        observations: ``K`` observations aligned with ``time_us``.
        traffic_lights: Current status per lane connector id.
    """

    iteration: int
    time_us: npt.NDArray[np.int64]
    ego_states: FloatArray
    observations: tuple[Observation, ...]
    traffic_lights: Mapping[str, TrafficLightStatus] = field(default_factory=dict)

    @property
    def ego_state(self) -> FloatArray:
        """The current ego state ``(11,)``."""
        return self.ego_states[-1]

    @property
    def observation(self) -> Observation:
        """The current observation."""
        return self.observations[-1]

    @property
    def now_us(self) -> int:
        """The current timestamp."""
        return int(self.time_us[-1])


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A planned ego trajectory.

    Attributes:
        time_us: ``(K,)`` int64 timestamps, strictly increasing; ``time_us[0]`` is now.
        states: ``(K, 11)`` rear-axle ego states (``EgoIndex``); at least x, y and heading must be
            meaningful, the remaining columns may be zero.
    """

    time_us: npt.NDArray[np.int64]
    states: FloatArray

    @staticmethod
    def from_poses(t0_us: int, poses: npt.ArrayLike, *, dt_us: int = DT_US) -> Trajectory:
        """A trajectory from rear-axle poses ``(K, 3)`` at a fixed interval from ``t0_us``."""
        p = np.asarray(poses, dtype=np.float64)
        states = np.zeros((len(p), len(EgoIndex)))
        states[:, :3] = p
        return Trajectory(t0_us + dt_us * np.arange(len(p), dtype=np.int64), states)

    @property
    def duration_s(self) -> float:
        """Time covered [s]."""
        return float(self.time_us[-1] - self.time_us[0]) / 1e6 if len(self.time_us) else 0.0

    def problems(self, now_us: int, *, min_horizon_s: float = MIN_HORIZON_S) -> list[str]:
        """Why this trajectory is unusable (empty list if it is fine)."""
        out = []
        if self.states.ndim != 2 or self.states.shape[1] != len(EgoIndex):
            return [f"states must have shape (K, {len(EgoIndex)}), got {self.states.shape}"]
        if len(self.time_us) != len(self.states) or len(self.time_us) < 2:
            return ["trajectory needs at least 2 states with one timestamp each"]
        if not np.all(np.isfinite(self.states)):
            out.append("trajectory contains NaN or inf")
        if np.any(np.diff(self.time_us) <= 0):
            out.append("trajectory timestamps are not strictly increasing")
        end_s = (int(self.time_us[-1]) - now_us) / 1e6
        if end_s < min_horizon_s - 1e-6:
            out.append(f"trajectory covers {end_s:.2f} s ahead, needs {min_horizon_s:.1f} s")
        return out


class PlannerError(RuntimeError):
    """A planner failed or returned an unusable trajectory."""


class Planner(ABC):
    """Base class of every planner.

    Subclasses set ``name`` and implement ``initialize`` and ``compute_planner_trajectory``.
    """

    name: ClassVar[str] = "planner"
    requires_scenario: ClassVar[bool] = False
    """Oracles (log replay) set this; ``initialize`` then receives the scenario."""

    def __init__(self) -> None:
        self.last_runtime_s: float = 0.0
        self.last_report: dict[str, Any] = {}

    @abstractmethod
    def initialize(
        self, initialization: PlannerInitialization, scenario: Scenario | None = None
    ) -> None:
        """Called once before the first step; ``scenario`` is None unless an oracle."""

    @abstractmethod
    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """Plan from the current input."""

    def report(self) -> dict[str, Any]:
        """JSON-safe details of the last step (scores, LLM calls, ...); empty by default."""
        return {}

    def compute_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """Time ``compute_planner_trajectory`` and check its output (final: do not override).

        Raises:
            PlannerError: if the planner raised or its trajectory is unusable.
        """
        start = time.perf_counter()
        try:
            traj = self.compute_planner_trajectory(planner_input)
        except Exception as exc:
            self.last_runtime_s = time.perf_counter() - start
            raise PlannerError(f"{self.name} raised {type(exc).__name__}: {exc}") from exc
        self.last_runtime_s = time.perf_counter() - start
        if not isinstance(traj, Trajectory):
            raise PlannerError(f"{self.name} returned {type(traj).__name__}, not a Trajectory")
        problems = traj.problems(planner_input.now_us)
        if problems:
            raise PlannerError(f"{self.name}: " + "; ".join(problems))
        self.last_report = self.report()
        return traj
