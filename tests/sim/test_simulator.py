"""The simulation loop: nuPlan's semantics, the input buffer, error handling, observers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, ObjectType
from llm_assist.planners.baselines import ConstantVelocityPlanner, LogReplayPlanner
from llm_assist.sim.config import ControllerKind, SimConfig, SimMode
from llm_assist.sim.observers import SimObserver, SimulationInfo, StepRecord
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.sim.simulator import SimulationResult, Simulator, run_simulation
from llm_assist.world.scenario import Scenario
from tests.sim.scenes import road_scenario


class Recording(ConstantVelocityPlanner):
    """Constant velocity, remembering every input."""

    name = "recording"

    def __init__(self) -> None:
        super().__init__()
        self.inputs: list[PlannerInput] = []
        self.init: PlannerInitialization | None = None
        self.scenario_seen: Scenario | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        self.init = initialization
        self.scenario_seen = scenario

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        self.inputs.append(planner_input)
        return super().compute_planner_trajectory(planner_input)


class Failing(ConstantVelocityPlanner):
    """Fails at a given iteration in a given way."""

    name = "failing"

    def __init__(self, at: int, how: str) -> None:
        super().__init__()
        self.at, self.how = at, how

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        traj = super().compute_planner_trajectory(planner_input)
        if planner_input.iteration < self.at:
            return traj
        if self.how == "raise":
            raise ZeroDivisionError("boom")
        states = traj.states.copy()
        if self.how == "nan":
            states[5, EgoIndex.X] = math.nan
            return Trajectory(traj.time_us, states)
        if self.how == "short":
            return Trajectory(traj.time_us[:20], states[:20])
        if self.how == "late":
            return Trajectory(traj.time_us + 50_000, states)
        return "not a trajectory"  # type: ignore[return-value]


def test_loop_semantics_and_buffer() -> None:
    scenario = road_scenario(ego_speed=5.0, num_iterations=30, num_history=20)
    planner = Recording()
    result = run_simulation(scenario, planner)
    assert result.ok
    h = result.history
    n = scenario.num_iterations
    assert h.num_samples == n - 1 == len(planner.inputs)  # H = N - 1
    assert [p.iteration for p in planner.inputs] == list(range(n - 1))
    np.testing.assert_array_equal(h.time_us, scenario.time_us[20 : 20 + n - 1])
    np.testing.assert_array_equal(h.ego_states[0], scenario.initial_ego_state)  # logged start
    # Buffer: the 20 logged history samples plus the current one, then the last 22.
    first, second, late = planner.inputs[0], planner.inputs[1], planner.inputs[10]
    assert len(first.time_us) == 21 and len(second.time_us) == 22 and len(late.time_us) == 22
    np.testing.assert_array_equal(first.ego_states, scenario.ego_states[:21])
    assert first.now_us == scenario.time_us[20]
    assert late.now_us == scenario.time_us[30]
    np.testing.assert_array_equal(late.ego_states[-1], h.ego_states[10])
    assert len(late.observations) == 22
    assert not late.ego_states.flags.writeable
    # Initialisation: route and goal, no scenario for a non-oracle.
    assert planner.init is not None and planner.init.route_roadblock_ids == scenario.route_roadblock_ids
    assert planner.scenario_seen is None
    # Timing, reports, trajectories per sample.
    assert len(h.trajectories) == len(h.planner_runtime_s) == h.num_samples
    assert result.timing["num_steps"] == h.num_samples


def test_oracle_receives_the_scenario_and_replays_the_log() -> None:
    scenario = road_scenario(ego_speed=8.0, num_iterations=60)
    result = run_simulation(scenario, LogReplayPlanner())
    assert result.ok
    err = np.hypot(*(result.history.ego_states[:, :2] - scenario.expert_iterations[:59, :2]).T)
    assert np.max(err) < 1e-6  # a straight constant-speed log is replayed exactly


def test_perfect_tracking_follows_log_replay_exactly() -> None:
    scenario = road_scenario(ego_speed=8.0, num_iterations=40)
    cfg = SimConfig(controller=ControllerKind.PERFECT_TRACKING)
    h = run_simulation(scenario, LogReplayPlanner(), config=cfg).history
    np.testing.assert_allclose(h.ego_states[:, :3], scenario.expert_iterations[:39, :3], atol=1e-9)


@pytest.mark.parametrize(("how", "message"), [
    ("raise", "raised ZeroDivisionError: boom"),
    ("nan", "NaN"),
    ("short", "needs 8.0 s"),
    ("late", "after the current time"),
    ("type", "not a Trajectory"),
])
def test_planner_failures_stop_the_run_with_a_clear_error(how: str, message: str) -> None:
    scenario = road_scenario(ego_speed=5.0, num_iterations=40)
    result = run_simulation(scenario, Failing(at=7, how=how))
    assert not result.ok
    assert result.error is not None and message in result.error
    assert result.error.startswith("iteration 7")
    assert result.history.num_samples == 7  # the samples before the failure are kept
    assert result.history.error == result.error


def test_non_reactive_observations_are_the_log() -> None:
    scenario = road_scenario(vehicles=[("car", 20.0, 0.0, 10.0)],
                             objects=[("bike", ObjectType.BICYCLE, 10.0, -3.5)],
                             num_iterations=20)
    h = run_simulation(scenario, ConstantVelocityPlanner()).history
    assert set(h.tracks.tokens) == {"car", "bike"}
    car = h.tracks.tokens.index("car")
    np.testing.assert_array_equal(h.tracks.states[:, car],
                                  scenario.tracks.states[20:39, scenario.tracks.tokens.index("car")])


def test_reactive_observations_drop_bicycles() -> None:
    scenario = road_scenario(vehicles=[("car", 20.0, 0.0, 10.0)],
                             objects=[("bike", ObjectType.BICYCLE, 10.0, -3.5)],
                             num_iterations=20)
    h = run_simulation(scenario, ConstantVelocityPlanner(), mode="reactive").history
    assert h.tracks.tokens == ("car",)
    assert h.mode == "reactive"


def test_observers_are_called_in_order() -> None:
    calls: list[str] = []

    class Spy(SimObserver):
        def on_simulation_start(self, info: SimulationInfo) -> None:
            calls.append(f"start:{info.num_steps}")

        def on_step_start(self, iteration: int) -> None:
            calls.append(f"s{iteration}")

        def on_step_end(self, step: StepRecord) -> None:
            calls.append(f"e{step.iteration}")

        def on_simulation_end(self, result: SimulationResult) -> None:
            calls.append(f"end:{result.ok}")

    scenario = road_scenario(num_iterations=4)
    Simulator(scenario, ConstantVelocityPlanner(), observers=[Spy()]).run()
    assert calls == ["start:3", "s0", "e0", "s1", "e1", "s2", "e2", "end:True"]


def test_runs_are_deterministic() -> None:
    scenario = road_scenario(ego_speed=6.0, vehicles=[("car", 30.0, 0.0, 9.0)], num_iterations=50)
    a = run_simulation(scenario, LogReplayPlanner(), mode=SimMode.REACTIVE).history
    b = run_simulation(scenario, LogReplayPlanner(), mode=SimMode.REACTIVE).history
    assert np.array_equal(a.ego_states, b.ego_states)
    assert np.array_equal(a.tracks.states, b.tracks.states)


def test_a_failing_agent_model_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = road_scenario(vehicles=[("car", 20.0, 0.0, 10.0)], num_iterations=20)
    sim = Simulator(scenario, ConstantVelocityPlanner(), SimConfig(mode=SimMode.REACTIVE))

    def broken(*_: object) -> None:
        raise RuntimeError("agents broke")

    monkeypatch.setattr(sim.agents, "update", broken)
    result = sim.run()
    assert result.error is not None and "RuntimeError: agents broke" in result.error


def test_planner_contract_rejects_bad_base_use() -> None:
    class NoOp(Planner):
        def initialize(self, initialization: PlannerInitialization,
                       scenario: Scenario | None = None) -> None:
            pass

        def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
            return Trajectory.from_poses(planner_input.now_us, np.zeros((3, 3)))

    result = run_simulation(road_scenario(num_iterations=5), NoOp())
    assert result.error is not None and "needs 8.0 s" in result.error
