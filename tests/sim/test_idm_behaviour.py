"""Reactive agents on hand-built scenes: they stop behind a stopped ego, stop at red lights
(both at the end of a lane and at a stop line already on their route) and follow their lane
through a connector."""

from __future__ import annotations

import numpy as np

from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.planners.baselines import ConstantVelocityPlanner
from llm_assist.sim.agents.idm import IDMAgents
from llm_assist.sim.config import SimConfig, SimMode
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario
from tests.sim.scenes import road_scenario

G, R = TrafficLightStatus.GREEN, TrafficLightStatus.RED
HALF_LENGTH = 2.3  # the test vehicles are 4.6 m long


def drive(scenario: Scenario, steps: int) -> tuple[IDMAgents, list[dict[str, np.ndarray]]]:
    """Step the agents with the logged ego; the observed state of every agent per iteration."""
    agents = IDMAgents(record_updates=True)
    agents.reset(scenario)
    seen = []
    for k in range(steps + 1):
        if k:
            agents.update(k - 1, k, scenario.ego_states[scenario.index(k - 1)])
        obs = agents.observation()
        seen.append({tok: st for tok, st in zip(obs.tokens, obs.states, strict=True)})
    return agents, seen


def test_agent_stops_behind_the_stopped_ego() -> None:
    """Full simulator: the ego stands still (constant-velocity planner at 0 m/s) on lane a0; a
    vehicle approaches from behind at 10 m/s and stops behind it."""
    scenario = road_scenario(ego_x=60.0, ego_y=0.0, ego_speed=0.0,
                             vehicles=[("car", 20.0, 0.0, 10.0)])
    result = run_simulation(scenario, ConstantVelocityPlanner(),
                            config=SimConfig(mode=SimMode.REACTIVE))
    assert result.ok, result.error
    h = result.history
    col = h.tracks.tokens.index("car")
    x = h.tracks.states[:, col, AgentIndex.X]
    v = np.hypot(h.tracks.states[:, col, AgentIndex.VELOCITY_X],
                 h.tracks.states[:, col, AgentIndex.VELOCITY_Y])
    ego_rear_bumper = 60.0 - 1.127
    gap = ego_rear_bumper - (x + HALF_LENGTH)
    assert np.all(gap > 0.0)  # never touches the ego
    # IDM creeps towards the jam distance: nearly stopped about one jam distance behind.
    assert v[-1] < 0.2 and 0.5 < gap[-1] < 3.0
    assert np.all(np.diff(x) >= -1e-12)  # never backs up


def test_agent_stops_at_red_light_then_goes_on_green() -> None:
    """A red signalised connector is never added to the route: the agent stops before the end
    of its lane (its path ends one baseline vertex short, at x = 99); on green it goes on."""
    light = [R] * 100 + [G] * 50
    scenario = road_scenario(vehicles=[("car", 40.0, 0.0, 10.0)], light=light)
    agents, seen = drive(scenario, 149)
    x = np.array([s["car"][AgentIndex.X] for s in seen])
    speed = np.hypot(*np.array([s["car"][[AgentIndex.VELOCITY_X, AgentIndex.VELOCITY_Y]]
                                for s in seen]).T)
    red = slice(0, 100)
    assert np.max(x[red]) + HALF_LENGTH < 99.0
    assert speed[99] < 0.5
    assert x[-1] > 105.0  # through the connector after the light turned green
    assert "c0" in agents._routes[0]


def test_agent_stops_at_stop_line_of_red_connector_on_its_route() -> None:
    """Green while the agent adds the connector to its route, red afterwards: the connector's
    stop line becomes its lead and it stops before it."""
    light = [G] * 25 + [R] * 125
    scenario = road_scenario(vehicles=[("car", 40.0, 0.0, 10.0)], light=light)
    agents = IDMAgents(record_updates=True)
    agents.reset(scenario)
    leads = set()
    x = []
    for k in range(1, 150):
        agents.update(k - 1, k, scenario.ego_states[scenario.index(k - 1)])
        leads.update(u.lead_id for u in agents.last_updates)
        x.append(agents.observation().states[0, AgentIndex.X])
    assert "c0" in agents._routes[0]
    assert "stop_line_sl0" in leads
    assert max(x) + HALF_LENGTH < 99.0  # stop line spans x in [99, 100]
    assert agents._velocity[0] < 0.5


def test_agent_follows_its_lane_through_a_connector() -> None:
    scenario = road_scenario(vehicles=[("car", 30.0, 0.0, 10.0)])
    agents, seen = drive(scenario, 80)
    poses = np.array([s["car"][:3] for s in seen])
    assert np.all(np.abs(poses[:, 1]) < 1e-12)  # on the baselines (all at y = 0)
    assert np.all(np.abs(poses[:, 2]) < 1e-12)
    assert np.all(np.diff(poses[:, 0]) > 0)
    assert poses[-1, 0] > 105.0  # on b0, beyond the connector
    route = list(agents._routes[0])
    assert route[:3] == ["a0", "c0", "b0"]
    assert agents._target[0] == 10.0  # b0's speed limit once b0 ends the route


def test_pedestrian_in_the_lane_stops_the_agent_and_bicycles_are_absent() -> None:
    scenario = road_scenario(vehicles=[("car", 20.0, 0.0, 8.0)],
                             objects=[("ped", ObjectType.PEDESTRIAN, 50.0, 0.0),
                                      ("bike", ObjectType.BICYCLE, 10.0, -3.5)])
    agents, seen = drive(scenario, 120)
    assert all("bike" not in s for s in seen)
    assert all("ped" in s for s in seen)
    x = np.array([s["car"][AgentIndex.X] for s in seen])
    assert np.max(x) + HALF_LENGTH < 50.0 - 0.3
    assert agents._velocity[0] < 0.5


def test_vehicle_off_the_lanes_or_overlapping_the_ego_is_not_spawned() -> None:
    scenario = road_scenario(ego_x=60.0, ego_y=0.0,
                             vehicles=[("off", 50.0, 30.0, 5.0), ("onego", 61.0, 0.0, 5.0),
                                       ("ok", 20.0, -3.5, 5.0)])
    agents = IDMAgents()
    agents.reset(scenario)
    assert agents.spawned == ("ok",)
    assert set(agents.not_spawned) == {"off", "onego"}


def test_agents_far_from_the_ego_are_removed_for_good() -> None:
    scenario = road_scenario(ego_x=5.0, ego_y=-3.5, vehicles=[("car", 95.0, 0.0, 12.0)])
    _, seen = drive(scenario, 40)
    present = [("car" in s) for s in seen]
    assert present[0] and not present[-1]
    first_gone = present.index(False)
    assert not any(present[first_gone:])


def test_reactive_runs_are_deterministic() -> None:
    scenario = road_scenario(ego_x=60.0, ego_y=0.0,
                             vehicles=[("a", 20.0, 0.0, 10.0), ("b", 5.0, 0.0, 12.0),
                                       ("c", 30.0, -3.5, 9.0)])
    cfg = SimConfig(mode=SimMode.REACTIVE)
    h1 = run_simulation(scenario, ConstantVelocityPlanner(), config=cfg).history
    h2 = run_simulation(scenario, ConstantVelocityPlanner(), config=cfg).history
    assert h1.tracks.tokens == h2.tracks.tokens
    assert np.array_equal(h1.tracks.states, h2.tracks.states)
    assert np.array_equal(h1.ego_states, h2.ego_states)
