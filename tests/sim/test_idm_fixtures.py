"""The reactive IDM agents against nuplan-devkit's ``IDMAgents`` on the six reference scenes.

Protocol of the fixtures' README §3.2: read observation 0 (spawns the agents), then 149 times
update i -> i + 1 with the ego of iteration i and read the observation. Presence of objects,
lead ids, routes and the spawned set must match exactly; poses and velocities within 1e-9 (the
README allows 1e-6).
"""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.indices import AgentIndex
from llm_assist.sim.agents.idm import IDMAgents
from tests.sim.fixtures import fixture_names, load_idm_scene, read_json, simulation_dir

TOL = 1e-9


@pytest.mark.parametrize("name", fixture_names("idm") or ["<shared data absent>"])
def test_idm_agents_match_reference(name: str) -> None:
    root = simulation_dir("idm")
    scenario = load_idm_scene(root / "scenes" / f"{name}.json.gz")
    exp = read_json(root / "expected" / f"{name}.json")
    agents = IDMAgents(record_updates=True)
    agents.reset(scenario)
    assert list(agents.spawned) == exp["idm_agents"]["spawned"]
    assert set(agents.not_spawned) >= set(exp["idm_agents"]["not_spawned"])
    rows = exp["updates"]["rows"]
    cursor = 0
    worst = 0.0
    for k, step in enumerate(exp["steps"]):
        if k > 0:
            agents.update(k - 1, k, scenario.ego_states[k - 1])
            for upd in agents.last_updates:
                row = dict(zip(exp["updates"]["columns"], rows[cursor], strict=True))
                cursor += 1
                assert row["update"] == k and row["token"] == upd.token
                assert upd.lead_id == row["lead_id"], f"update {k}, agent {upd.token}"
                assert list(upd.route) == row["route"], f"update {k}, agent {upd.token}"
                for key, got in (("lead_distance", upd.lead_distance_m),
                                 ("lead_velocity", upd.lead_velocity_mps),
                                 ("lead_length_rear", upd.lead_length_rear_m),
                                 ("progress", upd.progress_m), ("velocity", upd.velocity_mps),
                                 ("target_velocity", upd.target_velocity_mps)):
                    assert abs(got - row[key]) < TOL, f"update {k}, agent {upd.token}, {key}"
        obs = agents.observation()
        expected = {o["token"]: o for o in step["objects"]}
        assert set(obs.tokens) == set(expected), f"iteration {k}"
        for token, st in zip(obs.tokens, obs.states, strict=True):
            o = expected[token]
            dh = (st[AgentIndex.HEADING] - o["heading"] + np.pi) % (2 * np.pi) - np.pi
            diffs = [st[AgentIndex.X] - o["x"], st[AgentIndex.Y] - o["y"], dh]
            if o["vx"] is not None:
                diffs += [st[AgentIndex.VELOCITY_X] - o["vx"], st[AgentIndex.VELOCITY_Y] - o["vy"]]
            worst = max(worst, float(np.max(np.abs(diffs))))
    assert cursor == len(rows)
    assert worst < TOL


@pytest.mark.parametrize("name", fixture_names("idm")[:1] or ["<shared data absent>"])
def test_idm_initial_state_matches_reference(name: str) -> None:
    root = simulation_dir("idm")
    scenario = load_idm_scene(root / "scenes" / f"{name}.json.gz")
    exp = read_json(root / "expected" / f"{name}.json")
    agents = IDMAgents()
    agents.reset(scenario)
    obs = agents.observation()
    for token, init in exp["idm_agents"]["initial"].items():
        k = agents.spawned.index(token)
        assert abs(agents._progress[k] - init["progress"]) < TOL
        assert abs(agents._velocity[k] - init["velocity"]) < TOL
        assert abs(agents._target[k] - init["target_velocity"]) < TOL
        assert list(agents._routes[k]) == init["route"]
        assert token in obs.tokens
