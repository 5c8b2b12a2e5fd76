"""Whole-pipeline sanity on a generated scenario: a log replay scores near the top, standing
still scores 0 (progress-gated). Uses the expert itself as the run (no simulator involved)."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex
from llm_assist.metrics import evaluate_history
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from tests.support.tiny import simple_scenario


def _history(scenario: Scenario, ego: np.ndarray, planner: str) -> SimulationHistory:
    """A run over iterations 0 .. N-2 (as nuPlan: the last iteration is never simulated)."""
    n0, h = scenario.num_history, scenario.num_iterations - 1
    sl = slice(n0, n0 + h)
    tr = scenario.tracks
    return SimulationHistory(
        scenario_token=scenario.token, scenario_type=scenario.scenario_type, planner_name=planner,
        mode="nonreactive", time_us=scenario.time_us[sl].copy(), ego_states=ego,
        tracks=Tracks(tr.tokens, tr.types, tr.states[sl].copy(), tr.valid[sl].copy()),
        traffic_lights=TrafficLights(scenario.traffic_lights.connector_ids,
                                     scenario.traffic_lights.status[sl].copy()),
        trajectories=tuple(np.zeros((0, len(EgoIndex))) for _ in range(h)),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in range(h)),
        planner_runtime_s=np.zeros(h))


def test_log_replay_scores_near_the_top() -> None:
    scenario = simple_scenario()
    replay = _history(scenario, scenario.expert_iterations[:-1].copy(), "log_replay")
    ev = evaluate_history(replay, scenario)
    assert ev.score == pytest.approx(1.0, abs=0.01)
    assert all(ev.parts.multipliers[m] == 1.0 for m in ev.parts.multipliers)
    assert ev.metrics["ego_progress_along_expert_route"].score == pytest.approx(148 / 149)


def test_standing_still_scores_zero() -> None:
    scenario = simple_scenario()
    still = np.repeat(scenario.initial_ego_state[None, :], scenario.num_iterations - 1, axis=0)
    still[:, EgoIndex.VELOCITY_X] = 0.0
    ev = evaluate_history(_history(scenario, still, "stand_still"), scenario)
    assert ev.metrics["ego_is_making_progress"].score == 0.0
    assert ev.score == 0.0
