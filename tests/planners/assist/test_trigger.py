"""The invocation policy: score thresholds, per-metric triggers, stuck timer, brake, clearing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex, TrafficLightStatus
from llm_assist.planners.assist.pdm_view import METRIC_NAMES, PDMOutcome, ProposalScores
from llm_assist.planners.assist.trigger import Trigger, TriggerConfig, TriggerDecision
from llm_assist.sim.planner import PlannerInput
from llm_assist.world.scenario import Scenario
from tests.planners.assist.helpers import initialization, planner_input, straight_trajectory
from tests.support.tiny import simple_scenario


def outcome(pi: PlannerInput, total: float, brake: bool = False, speed: float = 5.0,
            **metrics: float) -> PDMOutcome:
    m = {k: np.array([1.0, metrics.get(k, 1.0)]) for k in METRIC_NAMES}
    scores = ProposalScores(np.array([0.0, total]), m, ({}, {}), 1, brake,
                            "collision in 1.0 s" if brake else None)
    return PDMOutcome(straight_trajectory(pi, speed), scores)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return simple_scenario(num_iterations=80)


def test_score_thresholds_and_reason_order(scenario: Scenario) -> None:
    pi = planner_input(scenario, 3)
    t = Trigger()  # paper preset: total < 0.8, collision/drivable/ttc/comfort < 1
    assert not t.decide(pi, outcome(pi, 1.0)).fired
    assert not t.decide(pi, outcome(pi, 0.85)).fired  # e.g. progress only
    d = t.decide(pi, outcome(pi, 0.58, ttc=0.0))
    assert d.names == ("total", "ttc")
    assert str(d.reasons[0]) == "total=0.58<0.80"
    d2 = t.decide(pi, outcome(pi, 0.0, collision=0.0, drivable=0.0, comfort=0.0))
    assert d2.names == ("total", "collision", "drivable", "comfort")
    assert d2.to_list()[1] == {"name": "collision", "value": 0.0, "threshold": 1.0,
                               "text": "collision=0.00<1.00"}


def test_thresholds_configurable_and_disabled(scenario: Scenario) -> None:
    pi = planner_input(scenario, 3)
    none = Trigger(TriggerConfig(total_below=None, collision_below=None, drivable_below=None,
                                 ttc_below=None, comfort_below=None))
    assert not none.decide(pi, outcome(pi, 0.0, collision=0.0)).fired
    prog = Trigger(TriggerConfig(total_below=0.5, progress_below=0.9, ttc_below=None,
                                 comfort_below=None))
    assert prog.decide(pi, outcome(pi, 0.9, progress=0.7)).names == ("progress",)
    direction = Trigger(TriggerConfig(direction_below=1.0))
    assert "direction" in direction.decide(pi, outcome(pi, 0.5, direction=0.5)).names


def test_emergency_brake_trigger(scenario: Scenario) -> None:
    pi = planner_input(scenario, 3)
    assert not Trigger().decide(pi, outcome(pi, 1.0, brake=True)).fired  # off in the paper
    t = Trigger(TriggerConfig(on_emergency_brake=True))
    d = t.decide(pi, outcome(pi, 1.0, brake=True))
    assert d.names == ("emergency_brake",)
    assert not t.clears(d, outcome(pi, 1.0, brake=True))
    assert t.clears(d, outcome(pi, 1.0, brake=False))


def _stopped(scenario: Scenario, iteration: int, stop_from: int) -> PlannerInput:
    """Ego stopped since time index ``stop_from`` (clamped to the buffer)."""
    pi = planner_input(scenario, iteration)
    ego = pi.ego_states.copy()
    idx = scenario.index(iteration) - len(ego) + 1 + np.arange(len(ego))
    ego[idx >= stop_from, EgoIndex.VELOCITY_X] = 0.0
    return dataclasses.replace(pi, ego_states=ego, traffic_lights={})


def test_stuck_trigger_timer(scenario: Scenario) -> None:
    t = Trigger(TriggerConfig(stuck_speed_mps=0.3, stuck_time_s=3.0))
    t.initialize(initialization(scenario))
    start = scenario.index(10) - 5  # stopped 0.5 s before iteration 10
    fired = []
    for it in range(10, 45):
        pi = _stopped(scenario, it, start)
        d = t.decide(pi, outcome(pi, 1.0, speed=0.0))
        fired.append(d.fired)
        if d.fired:
            assert d.reasons[0].name == "stuck" and d.reasons[0].value >= 3.0
    # Stopped 0.5 s at iteration 10, so 3 s are reached at iteration 35.
    assert fired.index(True) == 35 - 10 and all(fired[25:])
    # Moving again resets the timer.
    moving = planner_input(scenario, 46)
    assert not t.decide(moving, outcome(moving, 1.0)).fired
    assert t.stuck_seconds(moving) == 0.0


def test_stuck_looks_back_through_the_buffer(scenario: Scenario) -> None:
    t = Trigger(TriggerConfig(stuck_speed_mps=0.3, stuck_time_s=1.5))
    t.initialize(initialization(scenario))
    pi = _stopped(scenario, 30, scenario.index(30) - 20)  # stopped 2 s already
    assert t.stuck_seconds(pi) == pytest.approx(2.0)


def test_stuck_not_fired_at_red_light_or_goal(scenario: Scenario) -> None:
    t = Trigger(TriggerConfig(stuck_speed_mps=0.3, stuck_time_s=0.5,
                              free_route_lookahead_m=30.0))
    t.initialize(initialization(scenario))
    # Place a stopped ego 10 m before the signalised connector c0 (entry x = 100).
    pi = _stopped(scenario, 30, 0)
    ego = pi.ego_states.copy()
    ego[:, EgoIndex.X] = 90.0
    pi = dataclasses.replace(pi, ego_states=ego)
    red = dataclasses.replace(pi, traffic_lights={"c0": TrafficLightStatus.RED})
    green = dataclasses.replace(pi, traffic_lights={"c0": TrafficLightStatus.GREEN})
    assert not t.route_is_free(red)
    assert t.route_is_free(green)
    assert "stuck" not in t.decide(red, outcome(red, 1.0)).names
    assert "stuck" in t.decide(green, outcome(green, 1.0)).names
    at_goal = dataclasses.replace(green, ego_states=np.tile(
        np.r_[scenario.mission_goal, np.zeros(8)], (len(ego), 1)))
    assert not t.route_is_free(at_goal)


def test_clears(scenario: Scenario) -> None:
    pi = planner_input(scenario, 3)
    t = Trigger()
    d = t.decide(pi, outcome(pi, 0.5, ttc=0.0))
    assert not t.clears(d, outcome(pi, 0.7))
    assert not t.clears(d, outcome(pi, 0.9, comfort=0.0))
    assert t.clears(d, outcome(pi, 0.9))
    stuck = TriggerDecision((dataclasses.replace(d.reasons[0], name="stuck"),))
    assert not t.clears(stuck, outcome(pi, 1.0, speed=0.0))
    assert t.clears(stuck, outcome(pi, 1.0, speed=2.0))


def test_always_and_validation(scenario: Scenario) -> None:
    pi = planner_input(scenario, 3)
    assert Trigger(TriggerConfig(always=True)).decide(pi, None).names == ("always",)
    with pytest.raises(ValueError):
        TriggerConfig(total_below=1.5)
    with pytest.raises(ValueError):
        TriggerConfig(stuck_speed_mps=-1.0)
    with pytest.raises(ValueError):
        TriggerConfig(stuck_time_s=float("nan"))
