"""Reader of nuplan-devkit's metric golden scenes (``nuplan_metric_fixtures/*.json``).

Each scene is an ego trajectory (``ego`` then ``ego_future_states``: rear-axle pose, body-frame
velocity and acceleration, ``time_us``) with the devkit's expected statistics; the world is not
needed by the comfort metrics, so the scenario gets an empty map and no tracks.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.indices import EgoIndex
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.map import Map
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights


def ego_row(rec: dict[str, Any]) -> np.ndarray:
    """One ``{pose, velocity, acceleration}`` record to an ``EgoIndex`` row."""
    row = np.zeros(len(EgoIndex))
    row[[EgoIndex.X, EgoIndex.Y, EgoIndex.HEADING]] = rec["pose"]
    row[[EgoIndex.VELOCITY_X, EgoIndex.VELOCITY_Y]] = rec["velocity"]
    row[[EgoIndex.ACCELERATION_X, EgoIndex.ACCELERATION_Y]] = rec["acceleration"]
    return row


def load_golden(path: Path) -> tuple[SimulationHistory, Scenario, dict[str, Any]]:
    """The scene as a history and a trivial scenario, plus its ``expected`` block."""
    raw = json.loads(path.read_text())
    recs = [raw["ego"], *raw["ego_future_states"]]
    t = np.array([r["time_us"] for r in recs], np.int64)
    states = np.stack([ego_row(r) for r in recs])
    n = len(t)
    scenario = Scenario(
        token=path.stem, scenario_type="golden", log_name="devkit", map=Map.build("empty", [], []),
        route_roadblock_ids=(), mission_goal=states[-1, :3].copy(), time_us=t, ego_states=states,
        tracks=Tracks.empty(n), traffic_lights=TrafficLights.empty(n), num_history=0)
    history = SimulationHistory(
        scenario_token=path.stem, scenario_type="golden", planner_name="devkit", mode="nonreactive",
        time_us=t, ego_states=states, tracks=Tracks.empty(n), traffic_lights=TrafficLights.empty(n),
        trajectories=tuple(np.zeros((0, len(EgoIndex))) for _ in range(n)),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in range(n)),
        planner_runtime_s=np.zeros(n))
    return history, scenario, raw["expected"]
