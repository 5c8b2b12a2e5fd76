"""Simulation observers (callbacks): timing, history recording and writing, progress, logging.

The simulator calls every observer at fixed points of its loop, so cross-cutting work stays out of
the loop. Subclass ``SimObserver`` and override the hooks you need; every hook is a no-op by
default. Observers must not change the simulation (they receive read-only data).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import TrafficLightStatus
from llm_assist.sim.history import history_file_name, save_history
from llm_assist.sim.planner import Trajectory
from llm_assist.world.scenario import Observation, Scenario

if TYPE_CHECKING:
    from llm_assist.sim.simulator import SimulationResult

FloatArray = npt.NDArray[np.float64]

logger = logging.getLogger("llm_assist.sim")


@dataclass(frozen=True, slots=True)
class SimulationInfo:
    """What a run is about, handed to ``on_simulation_start``.

    Attributes:
        scenario: The simulated scenario.
        planner_name: Name of the planner.
        mode: ``"nonreactive"`` or ``"reactive"``.
        num_steps: Planner calls the full run makes (H = iterations - 1).
    """

    scenario: Scenario
    planner_name: str
    mode: str
    num_steps: int


@dataclass(frozen=True, slots=True, eq=False)
class StepRecord:
    """One history sample, handed to ``on_step_end``.

    Attributes:
        iteration: Iteration index.
        time_us: Its timestamp.
        ego_state: ``(11,)`` ego state at the iteration (rear axle).
        trajectory: The planner's trajectory.
        observation: Observed objects at the iteration.
        traffic_lights: Light status per connector at the iteration.
        planner_runtime_s: Wall time of the planner call.
        planner_report: The planner's JSON-safe per-step details.
    """

    iteration: int
    time_us: int
    ego_state: FloatArray
    trajectory: Trajectory
    observation: Observation
    traffic_lights: Mapping[str, TrafficLightStatus]
    planner_runtime_s: float
    planner_report: Mapping[str, Any] = field(default_factory=dict)


class SimObserver:
    """Base observer: every hook does nothing."""

    def on_simulation_start(self, info: SimulationInfo) -> None:
        """Before the first planner call."""

    def on_step_start(self, iteration: int) -> None:
        """Before the planner call of an iteration."""

    def on_step_end(self, step: StepRecord) -> None:
        """After the iteration's sample is complete (the ego and agents have been propagated)."""

    def on_simulation_end(self, result: SimulationResult) -> None:
        """After the run (also when it stopped with an error)."""


@dataclass(frozen=True, slots=True)
class TimingSummary:
    """Per-step timing of one run.

    Attributes:
        num_steps: Steps measured.
        step_s: ``(num_steps,)`` wall time of each step.
        planner_s: ``(num_steps,)`` planner time of each step.
    """

    num_steps: int
    step_s: FloatArray
    planner_s: FloatArray

    @property
    def overhead_s(self) -> FloatArray:
        """Time of each step spent outside the planner (controller, agents, bookkeeping)."""
        return np.maximum(self.step_s - self.planner_s, 0.0)

    def as_dict(self) -> dict[str, float]:
        """Mean / median / max of step, planner and overhead times [ms] (JSON-safe)."""
        out: dict[str, float] = {"num_steps": float(self.num_steps)}
        for name, arr in (("step", self.step_s), ("planner", self.planner_s),
                          ("overhead", self.overhead_s)):
            if len(arr):
                out[f"{name}_mean_ms"] = float(np.mean(arr) * 1e3)
                out[f"{name}_median_ms"] = float(np.median(arr) * 1e3)
                out[f"{name}_max_ms"] = float(np.max(arr) * 1e3)
        return out


class TimingObserver(SimObserver):
    """Measures each step's wall time and its planner share."""

    def __init__(self) -> None:
        self._start = 0.0
        self._steps: list[float] = []
        self._planner: list[float] = []

    def on_simulation_start(self, info: SimulationInfo) -> None:
        self._steps, self._planner = [], []

    def on_step_start(self, iteration: int) -> None:
        self._start = time.perf_counter()

    def on_step_end(self, step: StepRecord) -> None:
        self._steps.append(time.perf_counter() - self._start)
        self._planner.append(step.planner_runtime_s)

    def summary(self) -> TimingSummary:
        """The timing so far."""
        return TimingSummary(len(self._steps), np.array(self._steps), np.array(self._planner))


class HistoryWriter(SimObserver):
    """Writes each finished run's history to ``folder/<token>.hist.npz``.

    Args:
        folder: Output folder (created).
        embed_scenario: Also store the scenario inside the file (for ``render`` without the
            scenario file).
    """

    def __init__(self, folder: str | Path, *, embed_scenario: bool = True) -> None:
        self.folder = Path(folder)
        self.embed_scenario = embed_scenario
        self.written: list[Path] = []
        self._scenario: Scenario | None = None

    def on_simulation_start(self, info: SimulationInfo) -> None:
        self._scenario = info.scenario

    def on_simulation_end(self, result: SimulationResult) -> None:
        path = self.folder / history_file_name(result.history.scenario_token)
        scenario = self._scenario if self.embed_scenario else None
        self.written.append(save_history(result.history, path, scenario=scenario))


class LoggingObserver(SimObserver):
    """Logs the start and the outcome of every run (``logging``, logger ``llm_assist.sim``)."""

    def __init__(self, level: int = logging.INFO) -> None:
        self.level = level

    def on_simulation_start(self, info: SimulationInfo) -> None:
        logger.log(self.level, "simulating %s (%s) with %s, %s, %d steps", info.scenario.token,
                   info.scenario.scenario_type, info.planner_name, info.mode, info.num_steps)

    def on_simulation_end(self, result: SimulationResult) -> None:
        if result.error:
            logger.warning("%s: stopped after %d steps: %s", result.history.scenario_token,
                           result.history.num_samples, result.error)
        else:
            logger.log(self.level, "%s: %d steps in %.2f s", result.history.scenario_token,
                       result.history.num_samples, result.wall_time_s)


class ProgressObserver(SimObserver):
    """Advances a ``rich`` progress bar by one per step (one task per run)."""

    def __init__(self, progress: Any) -> None:
        self.progress = progress
        self._task: Any = None

    def on_simulation_start(self, info: SimulationInfo) -> None:
        self._task = self.progress.add_task(info.scenario.token, total=info.num_steps)

    def on_step_end(self, step: StepRecord) -> None:
        if self._task is not None:
            self.progress.advance(self._task)

    def on_simulation_end(self, result: SimulationResult) -> None:
        if self._task is not None:
            self.progress.remove_task(self._task)
            self._task = None
