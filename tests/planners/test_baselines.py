"""Baseline planners and the planner registry."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, TrafficLightStatus
from llm_assist.planners import registry
from llm_assist.planners.baselines import (
    ConstantVelocityPlanner,
    IDMPlanner,
    IDMPlannerConfig,
    LogReplayPlanner,
)
from llm_assist.sim.config import SimMode
from llm_assist.sim.planner import Planner
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.map import Map
from tests.sim.fixtures import (
    fixture_names,
    log_scenario,
    read_json,
    simulation_dir,
    state,
    state_diff,
    trajectory,
)
from tests.sim.scenes import road_scenario
from tests.support.tiny import straight_road_map

G, R = TrafficLightStatus.GREEN, TrafficLightStatus.RED


def _map() -> Map:
    return straight_road_map()


@pytest.mark.parametrize(
    "name", [n for n in fixture_names("controller_sequence") if "logfuture" in n]
    or ["<shared data absent>"])
def test_log_replay_reproduces_the_reference_drift(name: str) -> None:
    """Full pipeline (simulator + log replay + two-stage controller) on the devkit's
    LogFuturePlanner sequences: the ego drifts from the log exactly as nuPlan's does."""
    case = read_json(simulation_dir("controller_sequence") / f"{name}.json")
    t, ref = trajectory(case["input"]["reference"])
    log = ref.copy()
    log[0] = state(case["input"]["start_state"])  # nuPlan's logged start (steering 0 ...)
    scenario = log_scenario(name, t, log, _map())
    result = run_simulation(scenario, LogReplayPlanner(), mode="nonreactive")
    assert result.ok, result.error
    expected = np.stack([state(s) for s in case["expected"]["states"]])
    got = result.history.ego_states[: len(expected)]
    assert np.max(np.abs(state_diff(got, expected))) < 1e-9
    drift = np.hypot(*(got[:, :2] - ref[: len(expected), :2]).T)
    assert drift.max() > 0.3  # it does drift (no closer than the reference)


def test_log_replay_trajectory_is_the_logged_future() -> None:
    scenario = road_scenario(ego_speed=7.0, num_iterations=150)
    planner = LogReplayPlanner()
    planner.initialize(None, scenario)  # type: ignore[arg-type]
    from llm_assist.sim.planner import PlannerInput

    k = scenario.index(10)
    inp = PlannerInput(10, scenario.time_us[: k + 1], scenario.ego_states[: k + 1], ())
    traj = planner.compute_trajectory(inp)
    assert len(traj.time_us) == 17
    np.testing.assert_array_equal(traj.states, scenario.ego_states[k : k + 81 : 5])
    # Near the end the log is extended at constant velocity to keep 8 s.
    k = scenario.index(140)
    inp = PlannerInput(140, scenario.time_us[: k + 1], scenario.ego_states[: k + 1], ())
    traj = planner.compute_trajectory(inp)
    assert traj.duration_s == pytest.approx(8.0)
    np.testing.assert_allclose(np.diff(traj.states[:, EgoIndex.X]), 3.5, atol=1e-9)


def test_log_replay_requires_the_scenario() -> None:
    with pytest.raises(ValueError, match="oracle"):
        LogReplayPlanner().initialize(None, None)  # type: ignore[arg-type]
    assert LogReplayPlanner.requires_scenario


def test_constant_velocity_keeps_speed_and_heading() -> None:
    scenario = road_scenario(ego_speed=6.0, ego_y=0.0, num_iterations=40)
    h = run_simulation(scenario, ConstantVelocityPlanner()).history
    traj = h.trajectories[5]
    assert len(traj) == 81
    np.testing.assert_allclose(np.diff(traj[:, EgoIndex.X]), 0.6, atol=1e-12)
    np.testing.assert_allclose(h.ego_states[:, EgoIndex.VELOCITY_X], 6.0, atol=1e-9)


def test_idm_planner_follows_the_route_and_its_speed_limit() -> None:
    scenario = road_scenario(ego_x=10.0, ego_y=0.0, ego_speed=5.0, num_iterations=150)
    h = run_simulation(scenario, IDMPlanner()).history
    assert h.error is None
    assert np.max(np.abs(h.ego_states[:, EgoIndex.Y])) < 0.05  # on lane a0, b0 (y = 0)
    assert h.ego_states[-1, EgoIndex.X] > 100.0  # through the (green) connector
    assert np.max(h.ego_states[:, EgoIndex.VELOCITY_X]) < 15.0 + 0.5


def test_idm_planner_stops_at_a_red_connector() -> None:
    scenario = road_scenario(ego_x=40.0, ego_y=0.0, ego_speed=8.0, light=R, num_iterations=150)
    h = run_simulation(scenario, IDMPlanner()).history
    front = h.ego_states[:, EgoIndex.X] + 4.049
    assert np.max(front) < 100.0 + 0.5  # the red connector starts at x = 100
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.5


def test_idm_planner_stops_behind_a_stopped_vehicle() -> None:
    scenario = road_scenario(ego_x=10.0, ego_y=0.0, ego_speed=8.0,
                             vehicles=[("stopped", 60.0, 0.0, 0.0)], num_iterations=150)
    h = run_simulation(scenario, IDMPlanner()).history
    front = h.ego_states[:, EgoIndex.X] + 4.049
    # It stops at the car. Like nuPlan's IDM planner it then creeps: its corridor starts at the
    # ego centre and grows with speed, so at rest only the ego box is checked (docs/simulator.md).
    assert np.max(front) < 60.0 - 2.3 + 0.5
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.5
    assert h.planner_reports[-1]["lead"] == "stopped"


def test_idm_planner_config_validation_and_overrides() -> None:
    with pytest.raises(ValueError):
        IDMPlannerConfig(accel_max_mps2=0.0)
    assert IDMPlanner(target_velocity_mps=5.0).config.target_velocity_mps == 5.0


def test_registry() -> None:
    assert {"log_replay", "idm", "constant_velocity"} <= set(registry.available_planners())
    planner = registry.make_planner("idm", target_velocity_mps=7.0)
    assert isinstance(planner, IDMPlanner) and planner.config.target_velocity_mps == 7.0
    with pytest.raises(KeyError, match="unknown planner 'nope'; registered: "):
        registry.make_planner("nope")
    with pytest.raises(ValueError, match="already registered"):
        registry.register_planner("idm", IDMPlanner)
    registry.register_lazy("cv_lazy_test", "llm_assist.planners.baselines:ConstantVelocityPlanner",
                           overwrite=True)
    try:
        assert isinstance(registry.make_planner("cv_lazy_test"), ConstantVelocityPlanner)
    finally:
        registry.PLANNERS.pop("cv_lazy_test")
    with pytest.raises(ValueError, match="module:attribute"):
        registry.register_lazy("bad", "no_colon")


def test_every_registered_baseline_runs_both_modes() -> None:
    scenario = road_scenario(ego_x=10.0, ego_y=0.0, ego_speed=6.0,
                             vehicles=[("car", 40.0, 0.0, 6.0)], num_iterations=40)
    for name in ("log_replay", "idm", "constant_velocity"):
        for mode in SimMode:
            planner = registry.make_planner(name)
            assert isinstance(planner, Planner)
            result = run_simulation(scenario, planner, mode=mode)
            assert result.ok, f"{name}/{mode}: {result.error}"
            assert result.history.num_samples == 39


@pytest.mark.parametrize("scenario_type", ["following_lane_with_lead", "starting_right_turn"])
def test_log_replay_tracks_builtin_scenarios_like_nuplan(scenario_type: str) -> None:
    """On built-in scenarios the replay stays within the reference controller's drift (about a
    metre at most, the largest on turns from standstill; docs/simulator.md has suite figures)."""
    suite = pytest.importorskip("llm_assist.scenarios.builtin.suite")
    try:
        scenario = suite.generate_scenario(scenario_type, 0, 0)
    except Exception as exc:  # the generator is developed separately
        pytest.skip(f"built-in scenario unavailable: {exc}")
    h = run_simulation(scenario, LogReplayPlanner(), mode="nonreactive").history
    err = np.hypot(*(h.ego_states[:, :2] - scenario.expert_iterations[: h.num_samples, :2]).T)
    assert err[0] == 0.0
    assert err.max() < 2.0 and err.mean() < 0.8
