"""Shared helpers: a cache of imported real scenes and a log-replay history built directly."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights

_CACHE: dict[Path, tuple[list[Scenario], float]] = {}


def imported(path: Path) -> tuple[list[Scenario], float]:
    """Scenarios of a ScenarioNet / CommonRoad file and the import CPU time (cached per session).

    CPU time, not wall time: the test machine is shared, and the import is single-threaded.
    """
    from llm_assist.scenarios.importers.scenarionet import import_scenarionet_file

    if path not in _CACHE:
        t0 = time.process_time()
        if path.name.endswith((".xml", ".xml.gz")):
            from llm_assist.scenarios.importers.commonroad import import_commonroad_file

            scenarios = import_commonroad_file(path)
        else:
            scenarios = import_scenarionet_file(path)
        _CACHE[path] = (scenarios, time.process_time() - t0)
    return _CACHE[path]


def log_replay_history(s: Scenario) -> SimulationHistory:
    """The history of a perfect log replay: the expert's iterations 0 .. N-2."""
    sl = slice(s.num_history, s.num_samples - 1)
    n = sl.stop - sl.start
    tr, tl = s.tracks, s.traffic_lights
    return SimulationHistory(
        scenario_token=s.token, scenario_type=s.scenario_type, planner_name="log_replay",
        mode="nonreactive", time_us=s.time_us[sl], ego_states=s.ego_states[sl],
        tracks=Tracks(tr.tokens, tr.types, tr.states[sl], tr.valid[sl]),
        traffic_lights=TrafficLights(tl.connector_ids, tl.status[sl]),
        trajectories=tuple(np.zeros((0, s.ego_states.shape[1])) for _ in range(n)),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in range(n)),
        planner_runtime_s=np.zeros(n),
    )
