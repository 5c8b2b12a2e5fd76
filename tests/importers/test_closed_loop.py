"""PDM-Closed and log replay run on every imported real scene, non-reactive and reactive."""

from __future__ import annotations

from dataclasses import replace

import pytest

from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from tests.importers.replay import imported
from tests.support.paths import shared_data_dir

pdm = pytest.importorskip("llm_assist.planners.pdm.planner")
simulator = pytest.importorskip("llm_assist.sim.simulator")
registry = pytest.importorskip("llm_assist.planners.registry")

ITERATIONS = 20  # short windows: this checks that everything runs, not the scores


def _truncated(s: Scenario, iterations: int = ITERATIONS) -> Scenario:
    """The first ``iterations`` iterations of a scenario (same map, history and route)."""
    n = min(s.num_samples, s.num_history + iterations)
    tr, tl = s.tracks, s.traffic_lights
    return replace(s, time_us=s.time_us[:n], ego_states=s.ego_states[:n],
                   tracks=Tracks(tr.tokens, tr.types, tr.states[:n], tr.valid[:n]),
                   traffic_lights=TrafficLights(tl.connector_ids, tl.status[:n]))


def _scenes() -> list[tuple[str, Scenario]]:
    out = [(p.name, imported(p)[0][0])
           for p in sorted(shared_data_dir("scenarionet").glob("*.pkl.gz"))]
    try:
        import commonroad  # noqa: F401  (the optional extra)
    except ImportError:
        return out
    return out + [(p.name, imported(p)[0][0])
                  for p in sorted(shared_data_dir("commonroad").glob("*.xml.gz"))]


@pytest.mark.slow
def test_pdm_closed_and_log_replay_run_on_every_real_scene() -> None:
    failures = []
    for name, full in _scenes():
        s = _truncated(full)
        for mode in ("nonreactive", "reactive"):
            for planner in (registry.make_planner("log_replay"), pdm.PDMClosedPlanner()):
                result = simulator.run_simulation(s, planner, mode=mode)
                if not result.ok or result.history.num_samples != s.num_iterations - 1:
                    failures.append(f"{name} {mode} {planner.name}: {result.error}")
    assert not failures, "\n".join(failures)
