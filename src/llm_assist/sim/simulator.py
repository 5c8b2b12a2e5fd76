"""The closed-loop simulator: one scenario, one planner, nuPlan's loop semantics.

Loop (nuplan-devkit's ``simulation.py`` and ``simulation_history_buffer.py``; docs/simulator.md), for a scenario of ``N`` iterations:

* the planner's input buffer starts with the scenario's logged history (ego states and
  observations before iteration 0) and the logged ego state of iteration 0; it keeps the last
  ``buffer_size`` (22) samples;
* for ``i = 0 .. N-2``: the planner plans from the buffer and the lights of iteration ``i``; the
  sample ``(ego_i, trajectory_i, observation_i, lights_i)`` is recorded; if ``i + 1 < N - 1`` the
  controller propagates ``ego_i -> ego_{i+1}`` over ``t_{i+1} - t_i`` and the observation is
  updated to ``i + 1`` (reactive agents see ``ego_i``); both join the buffer;
* the history therefore has ``H = N - 1`` samples, and sample 0 is the logged ego state.

A planner that raises, returns NaN or a trajectory that is too short stops the run: the result
carries the history up to the failing step and the error, and nothing is raised. Runs are
deterministic (nothing random happens in the simulator).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.sim.agents.base import AgentsModel
from llm_assist.sim.agents.idm import IDMAgents
from llm_assist.sim.agents.log_replay import LogReplayAgents
from llm_assist.sim.config import ControllerKind, SimConfig, SimMode, preset
from llm_assist.sim.controller import (
    ControllerError,
    EgoController,
    PerfectTrackingController,
    TwoStageController,
)
from llm_assist.sim.history import SimulationHistory
from llm_assist.sim.observers import SimObserver, SimulationInfo, StepRecord, TimingObserver
from llm_assist.sim.planner import Planner, PlannerError, PlannerInitialization, PlannerInput
from llm_assist.world.scenario import Observation, Scenario, TrafficLights

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """The outcome of one run.

    Attributes:
        history: Every completed sample (all ``H`` of them unless the run stopped early).
        error: Why the run stopped early, or None.
        wall_time_s: Wall time of the whole run.
        timing: Per-step timing (mean / median / max of step, planner and overhead time, ms).
    """

    history: SimulationHistory
    error: str | None = None
    wall_time_s: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True if the run completed."""
        return self.error is None


def make_agents(config: SimConfig) -> AgentsModel:
    """The observation model of a configuration."""
    if config.mode is SimMode.REACTIVE:
        return IDMAgents(config.idm)
    return LogReplayAgents()


def make_controller(config: SimConfig) -> EgoController:
    """The ego controller of a configuration."""
    if config.controller is ControllerKind.PERFECT_TRACKING:
        return PerfectTrackingController()
    return TwoStageController(config.lqr, config.bicycle)


class Simulator:
    """Runs one scenario closed loop with one planner (see the module docstring).

    Args:
        scenario: The scenario.
        planner: A fresh planner (``initialize`` is called here).
        config: Simulation setting (non-reactive challenge by default).
        observers: Extra callbacks, called after the built-in timing and history recording.
    """

    def __init__(self, scenario: Scenario, planner: Planner, config: SimConfig | None = None,
                 observers: Sequence[SimObserver] = ()) -> None:
        self.scenario = scenario
        self.planner = planner
        self.config = config or SimConfig()
        self.observers = list(observers)
        self.agents = make_agents(self.config)
        self.controller = make_controller(self.config)
        self._timing = TimingObserver()

    # ---------------------------------------------------------------------------------- run
    def run(self) -> SimulationResult:
        """Simulate every iteration; never raises for planner, controller or agent failures."""
        s = self.scenario
        mode = self.config.mode.value
        num_steps = max(s.num_iterations - 1, 0)
        info = SimulationInfo(s, self.planner.name, mode, num_steps)
        observers: list[SimObserver] = [self._timing, *self.observers]
        for ob in observers:
            ob.on_simulation_start(info)
        rec = _Recorder(s)
        error: str | None = None
        start = time.perf_counter()
        try:
            self._loop(rec, observers)
        except PlannerError as exc:
            error = f"iteration {rec.count}: {exc}"
        except ControllerError as exc:
            error = f"iteration {rec.count}: controller: {exc}"
        except Exception as exc:  # a failing component stops this run only
            error = f"iteration {rec.count}: {type(exc).__name__}: {exc}"
        wall = time.perf_counter() - start
        timing = self._timing.summary().as_dict()
        history = rec.build(self.planner.name, mode, self.agents, error,
                            {"config": _config_summary(self.config), "timing": timing})
        result = SimulationResult(history, error, wall, timing)
        for ob in observers:
            ob.on_simulation_end(result)
        return result

    def _loop(self, rec: _Recorder, observers: list[SimObserver]) -> None:
        s = self.scenario
        planner = self.planner
        scenario_arg = s if planner.requires_scenario else None
        planner.initialize(
            PlannerInitialization(s.map, s.route_roadblock_ids, s.mission_goal.copy()), scenario_arg
        )
        self.agents.reset(s)
        n_it = s.num_iterations
        if n_it < 2:
            return
        # Input buffer: logged history, then the logged state of iteration 0.
        size = self.config.buffer_size
        lo = s.num_history
        times = s.time_us.copy()
        ego = np.empty((lo + n_it, len(EgoIndex)))
        ego[: lo + 1] = s.ego_states[: lo + 1]
        observations: list[Observation] = [s.tracks.observation(k) for k in range(lo)]
        observations.append(self.agents.observation())
        for i in range(n_it - 1):
            for ob in observers:
                ob.on_step_start(i)
            k = lo + i
            first = max(0, k + 1 - size)
            t_view = times[first : k + 1]
            e_view = ego[first : k + 1]
            t_view.setflags(write=False)
            e_view.setflags(write=False)
            lights = s.traffic_lights.at(k)
            planner_input = PlannerInput(i, t_view, e_view, tuple(observations[first : k + 1]),
                                         lights)
            traj = planner.compute_trajectory(planner_input)
            now_us = int(times[k])
            if int(traj.time_us[0]) > now_us:
                raise PlannerError(f"{planner.name}: trajectory starts at {int(traj.time_us[0])} us, "
                                   f"after the current time {now_us} us")
            ego_i = ego[k].copy()
            step = StepRecord(i, now_us, ego_i, traj, observations[k], lights,
                              planner.last_runtime_s, planner.last_report)
            if i + 1 < n_it - 1:
                ego[k + 1] = self.controller.step(now_us, int(times[k + 1]), ego_i, traj.time_us,
                                                  traj.states)
                self.agents.update(i, i + 1, ego_i)
                observations.append(self.agents.observation())
            rec.add(step)
            for ob in observers:
                ob.on_step_end(step)


class _Recorder:
    """Collects the samples of a run and builds its ``SimulationHistory``."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.count = 0
        self._ego: list[FloatArray] = []
        self._time: list[int] = []
        self._traj: list[FloatArray] = []
        self._traj_t: list[npt.NDArray[np.int64]] = []
        self._runtime: list[float] = []
        self._reports: list[dict[str, Any]] = []

    def add(self, step: StepRecord) -> None:
        self._ego.append(step.ego_state)
        self._time.append(step.time_us)
        self._traj.append(step.trajectory.states)
        self._traj_t.append(step.trajectory.time_us)
        self._runtime.append(step.planner_runtime_s)
        self._reports.append(dict(step.planner_report))
        self.count += 1

    def build(self, planner_name: str, mode: str, agents: AgentsModel, error: str | None,
              metadata: dict[str, Any]) -> SimulationHistory:
        s = self.scenario
        h = self.count
        lo = s.num_history
        width = len(EgoIndex)
        try:
            tracks = agents.tracks(h)
        except Exception:  # the agents failed before recording anything usable
            from llm_assist.world.scenario import Tracks

            tracks = Tracks.empty(h)
        return SimulationHistory(
            scenario_token=s.token,
            scenario_type=s.scenario_type,
            planner_name=planner_name,
            mode=mode,
            time_us=np.array(self._time, dtype=np.int64),
            ego_states=np.array(self._ego, dtype=np.float64).reshape(h, width),
            tracks=tracks,
            traffic_lights=TrafficLights(s.traffic_lights.connector_ids,
                                         s.traffic_lights.status[lo : lo + h].copy()),
            trajectories=tuple(self._traj),
            trajectory_time_us=tuple(self._traj_t),
            planner_runtime_s=np.array(self._runtime, dtype=np.float64),
            planner_reports=tuple(self._reports),
            error=error,
            metadata=metadata,
        )


def _config_summary(config: SimConfig) -> dict[str, Any]:
    return {"mode": config.mode.value, "controller": config.controller.value,
            "buffer_size": config.buffer_size}


def run_simulation(scenario: Scenario, planner: Planner, *, mode: SimMode | str | None = None,
                   config: SimConfig | None = None,
                   observers: Sequence[SimObserver] = ()) -> SimulationResult:
    """Simulate one scenario with one planner.

    Args:
        scenario: The scenario.
        planner: A fresh planner.
        mode: ``"nonreactive"`` / ``"reactive"`` (the challenge preset); ignored if ``config`` is
            given.
        config: Full simulation setting.
        observers: Extra callbacks.
    """
    cfg = config or (preset(mode) if mode is not None else SimConfig())
    return Simulator(scenario, planner, cfg, observers).run()
