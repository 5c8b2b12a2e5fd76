"""Closed-loop behaviour of PDM-Closed in the simulator (non-reactive, two-stage controller)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.planners.pdm import FAITHFUL, FIXED, PDMClosedConfig, PDMClosedPlanner
from llm_assist.planners.pdm.boxes import OrientedBoxes
from llm_assist.sim.history import SimulationHistory
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from tests.planners.pdm.roads import Road, ego_state, straight_road

pytestmark = pytest.mark.slow

DT_US = 100_000


def _scenario(road: Road, ego_x: float, speed: float, duration_s: float,
              objects: Sequence[tuple[str, ObjectType, Sequence[float]]] = (),
              red: Sequence[str] = ()) -> Scenario:
    n = round(duration_s * 10) + 1
    t = np.arange(n) * 0.1
    ego = np.stack([ego_state(ego_x + speed * ti, speed=speed) for ti in t])
    states = np.zeros((n, len(objects), len(AgentIndex)))
    for j, (_, _, s) in enumerate(objects):
        states[:, j] = s
        states[:, j, AgentIndex.X] = s[0] + s[5] * t
        states[:, j, AgentIndex.Y] = s[1] + s[6] * t
    tracks = Tracks(tuple(o[0] for o in objects), np.array([int(o[1]) for o in objects], np.int8),
                    states, np.ones((n, len(objects)), bool))
    lights = TrafficLights(tuple(red), np.full((n, len(red)), int(TrafficLightStatus.RED), np.int8))
    init = road.initialization()
    return Scenario("test", "pdm_behaviour", "synthetic", road.map, road.route,
                    init.mission_goal, 1_000_000_000 + DT_US * np.arange(n, dtype=np.int64), ego,
                    tracks, lights, num_history=0)


def _run(scenario: Scenario, config: PDMClosedConfig = FAITHFUL) -> SimulationHistory:
    result = run_simulation(scenario, PDMClosedPlanner(config), mode="nonreactive")
    assert result.ok, result.error
    return result.history


def _front_bumper_x(h: SimulationHistory) -> np.ndarray:
    return h.ego_states[:, EgoIndex.X] + 4.049 * np.cos(h.ego_states[:, EgoIndex.HEADING])


def _collides(h: SimulationHistory) -> bool:
    ego = h.ego_states
    boxes = OrientedBoxes.from_rear_axle(ego[:, :3], 1.461, 2.588, 1.1485)
    for j in range(h.tracks.num_tracks):
        s = h.tracks.states[:, j]
        obj = OrientedBoxes(s[:, 0], s[:, 1], s[:, 2], s[:, 3] / 2, s[:, 4] / 2)
        if np.any(boxes.intersects(obj) & h.tracks.valid[:, j]):
            return True
    return False


@pytest.mark.parametrize("config", [FAITHFUL, FIXED], ids=["faithful", "fixed"])
def test_stops_behind_a_stopped_vehicle(config: PDMClosedConfig) -> None:
    car = ("car", ObjectType.VEHICLE, [70.0, -1.75, 0.0, 4.6, 1.9, 0.0, 0.0])
    h = _run(_scenario(straight_road(), 20.0, 10.0, 12.0, [car]), config)
    gap = (70.0 - 2.3) - _front_bumper_x(h)
    assert not _collides(h)
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.3
    assert 0.3 < gap[-1] < 8.0


def test_stops_at_a_red_light() -> None:
    road = straight_road(signalised=True)
    h = _run(_scenario(road, 150.0, 10.0, 12.0, red=("c0", "c1")))
    assert _front_bumper_x(h).max() < 200.0  # never enters the red connector
    assert h.ego_states[-1, EgoIndex.VELOCITY_X] < 0.3
    assert _front_bumper_x(h)[-1] > 190.0  # ... but drives up to it


def test_follows_a_lead_at_a_safe_gap() -> None:
    lead = ("lead", ObjectType.VEHICLE, [50.0, -1.75, 0.0, 4.6, 1.9, 8.0, 0.0])
    h = _run(_scenario(straight_road(), 20.0, 10.0, 14.0, [lead]))
    lead_rear = 50.0 + 8.0 * np.arange(len(h.ego_states)) * 0.1 - 2.3
    gap = lead_rear - _front_bumper_x(h)
    assert not _collides(h)
    assert gap.min() > 4.0
    assert abs(h.ego_states[-1, EgoIndex.VELOCITY_X] - 8.0) < 1.5


def test_passes_an_intruding_cone_with_a_lateral_offset() -> None:
    cone = ("cone", ObjectType.TRAFFIC_CONE, [70.0, -3.0, 0.0, 0.5, 0.5, 0.0, 0.0])
    h = _run(_scenario(straight_road(), 20.0, 8.0, 12.0, [cone]))
    ego = h.ego_states
    assert not _collides(h)
    assert ego[-1, EgoIndex.X] > 80.0  # drove past the cone
    near = np.abs(ego[:, EgoIndex.X] + 1.461 - 70.0) < 3.0
    assert near.any() and ego[near, EgoIndex.Y].min() > -1.75 + 0.3  # shifted left to pass
