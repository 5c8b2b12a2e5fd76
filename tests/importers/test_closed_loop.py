"""PDM-Closed and log replay run on every imported real scene, non-reactive and reactive."""

from __future__ import annotations

from pathlib import Path

import pytest

from llm_assist.scenarios.importers.commonroad import CommonRoadConfig, import_commonroad_file
from llm_assist.scenarios.importers.scenarionet import ScenarioNetConfig, import_scenarionet_file
from llm_assist.scenarios.importers.windows import WindowConfig
from llm_assist.world.scenario import Scenario
from tests.support.paths import shared_data_dir

pdm = pytest.importorskip("llm_assist.planners.pdm.planner")
simulator = pytest.importorskip("llm_assist.sim.simulator")
registry = pytest.importorskip("llm_assist.planners.registry")

DURATION_S = 3.0  # short windows: this checks that everything runs, not the scores


def _scenes() -> list[tuple[str, Path]]:
    out = [("scenarionet", p) for p in sorted(shared_data_dir("scenarionet").glob("*.pkl.gz"))]
    out += [("commonroad", p) for p in sorted(shared_data_dir("commonroad").glob("*.xml.gz"))]
    return out


def _first_scenario(kind: str, path: Path) -> Scenario:
    if kind == "scenarionet":
        cfg = ScenarioNetConfig(window=WindowConfig(duration_s=DURATION_S))
        return import_scenarionet_file(path, cfg)[0]
    return import_commonroad_file(path, CommonRoadConfig(duration_s=DURATION_S))[0]


@pytest.mark.slow
def test_pdm_closed_and_log_replay_run_on_every_real_scene() -> None:
    pytest.importorskip("commonroad")
    failures = []
    for kind, path in _scenes():
        s = _first_scenario(kind, path)
        for mode in ("nonreactive", "reactive"):
            for planner in (registry.make_planner("log_replay"), pdm.PDMClosedPlanner()):
                result = simulator.run_simulation(s, planner, mode=mode)
                if not result.ok or result.history.num_samples != s.num_iterations - 1:
                    failures.append(f"{path.name} {mode} {planner.name}: {result.error}")
    assert not failures, "\n".join(failures)
