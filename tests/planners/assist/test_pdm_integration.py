"""The planners with the real PDM-Closed and the closed-loop simulator.

Candidate-0 protection in closed loop: with a client that always proposes harmful parameters
and a trigger that fires on every step, PAR drives exactly like PDM-Closed alone.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_assist.llm.scripted import ScriptedClient
from llm_assist.planners.assist.base import derive_seed
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.par import LLMAssistPAR
from llm_assist.planners.assist.pdm_backend import PDMClosedBackend, params_to_args
from llm_assist.planners.assist.reasoning_log import reasoning_by_step
from llm_assist.planners.assist.search import SearchAssistPlanner
from llm_assist.planners.assist.unc import LLMAssistUNC
from llm_assist.planners.pdm import PDMClosedPlanner, PDMParams
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario
from tests.planners.assist.helpers import initialization, planner_input
from tests.support.tiny import simple_scenario

HARMFUL = ("```python\n"
           'new_args["speed_limit_fraction"] = [1.0]\n'
           'new_args["accel_max"] = 5.0\n'
           'new_args["decel_max"] = 0.1\n'
           'new_args["min_gap_to_lead_agent"] = 0.1\n'
           'new_args["headway_time"] = 0.0\n'
           'new_args["emergency_brake"] = 0.0\n'
           "```\nReasoning: floor it.")
ALWAYS = {"always": True}


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return simple_scenario(num_iterations=30)


def test_params_view_round_trip() -> None:
    args = params_to_args(PDMParams())
    assert args["lateral_offsets"] == (-1.0, 0.0, 1.0)
    assert args["speed_limit_fraction"] == (0.2, 0.4, 0.6, 0.8, 1.0)
    assert args["accel_max"] == 1.5 and args["emergency_brake"] is True
    assert PDMParams.from_mapping(dict(args)) == PDMParams()


def test_backend_plan_and_evaluate_match_pdm(scenario: Scenario) -> None:
    plain = PDMClosedPlanner()
    plain.initialize(initialization(scenario))
    backend = PDMClosedBackend()
    backend.initialize(initialization(scenario))
    for it in (0, 1, 2):
        pi = planner_input(scenario, it)
        ref = plain.compute_trajectory(pi)
        out = backend.plan(pi)
        assert np.array_equal(out.trajectory.states, ref.states)
        assert out.scores.num_proposals == 15
        assert out.scores.best_score == pytest.approx(plain.last_result.best_score)  # type: ignore[union-attr]
        assert set(out.scores.metrics) == {"collision", "drivable", "direction", "progress",
                                           "ttc", "comfort"}
        row = out.scores.params[out.scores.best_index]
        assert set(row) == set(args := out.args) and isinstance(args["lateral_offsets"], tuple)
        # Evaluating the default parameters reproduces the step without advancing it.
        again = backend.evaluate(pi, out.args)
        assert np.array_equal(again.trajectory.states, ref.states)
        assert backend.planner.iteration == it + 1
    with pytest.raises(ValueError):
        backend.evaluate(pi, {**out.args, "accel_max": -1.0})


def test_score_trajectory_of_pdms_own_output(scenario: Scenario) -> None:
    backend = PDMClosedBackend()
    backend.initialize(initialization(scenario))
    pi = planner_input(scenario, 0)
    out = backend.plan(pi)
    ts = backend.score_trajectory(pi, out.trajectory)
    # PDM's own output, tracked like a proposal, scores like PDM's best proposal.
    assert ts.score == pytest.approx(out.scores.best_score, abs=1e-6)
    assert ts.pdm_best_score == pytest.approx(out.scores.best_score, abs=1e-6)
    assert len(ts.pdm_scores) == 15


def _run(planner, scenario: Scenario):  # type: ignore[no-untyped-def]
    res = run_simulation(scenario, planner, mode="nonreactive")
    assert res.ok, res.error
    return res.history


def stopped_lead_scenario(num_iterations: int = 30) -> Scenario:
    """The tiny scenario with the lead car parked 30 m ahead of the ego's start."""
    from dataclasses import replace

    from llm_assist.core.indices import AgentIndex

    sc = simple_scenario(num_iterations=num_iterations)
    states = sc.tracks.states.copy()
    states[:, 0, AgentIndex.X] = states[sc.num_history, 0, AgentIndex.X]
    states[:, 0, AgentIndex.VELOCITY_X] = 0.0
    return replace(sc, tracks=replace(sc.tracks, states=states))


def test_candidate_zero_protection_closed_loop() -> None:
    scenario = stopped_lead_scenario()
    reference = _run(PDMClosedPlanner(), scenario)
    client = ScriptedClient(default=HARMFUL)
    par = LLMAssistPAR(client, AssistConfig(max_queries=2, trigger=_trigger(ALWAYS)))
    history = _run(par, scenario)
    assert np.array_equal(history.ego_states, reference.ego_states)
    for a, b in zip(history.trajectories, reference.trajectories, strict=True):
        assert np.array_equal(a, b)
    calls = [r["llm_call"] for r in history.planner_reports if "llm_call" in r]
    assert len(calls) == history.num_samples  # queried on every step...
    assert all(c["chosen_source"] == "pdm" for c in calls)  # ...and never followed
    # The harmful sets (no braking, no gap) never beat PDM; mostly PDM rates them far lower.
    harm = [(c["candidates"][1]["score"], c["candidates"][0]["score"]) for c in calls]
    assert all(h <= d for h, d in harm)
    assert sum(h < d - 0.3 for h, d in harm) >= len(harm) // 2
    assert len(client.requests) == 2 * history.num_samples
    json.dumps(list(history.planner_reports), allow_nan=False)
    assert len(reasoning_by_step(history)) == history.num_samples


def _trigger(overrides: dict) -> object:
    from llm_assist.planners.assist.trigger import TriggerConfig

    return TriggerConfig(**overrides)


def test_helpful_parameters_are_taken(scenario: Scenario) -> None:
    """When PDM's best is imperfect, a candidate that PDM itself scores higher wins."""
    backend = PDMClosedBackend()
    backend.initialize(initialization(scenario))
    pi = planner_input(scenario, 0)
    base = backend.plan(pi)
    # Force a trigger and offer PDM's default back plus a gentler set: whichever PDM rates
    # higher must be chosen, never something below candidate 0.
    gentle = ("```python\nnew_args[\"speed_limit_fraction\"] = [0.3, 0.5, 0.7]\n"
              "new_args[\"accel_max\"] = 1.0\n```\nReasoning: slower.")
    par = LLMAssistPAR(ScriptedClient(default=gentle),
                       AssistConfig(max_queries=1, trigger=_trigger(ALWAYS)))
    par.initialize(initialization(scenario))
    par.compute_trajectory(pi)
    call = par.report()["llm_call"]
    c0, c1 = call["candidates"]
    assert c0["score"] == pytest.approx(base.scores.best_score)
    assert c1["score"] is not None and c1["args"]["accel_max"] == 1.0
    assert call["chosen"] == (1 if c1["score"] > c0["score"] else 0)


def test_joint_comparison_with_real_scorer(scenario: Scenario) -> None:
    gentle = ("```python\nnew_args[\"speed_limit_fraction\"] = [0.1]\n```\nReasoning: crawl.")
    par = LLMAssistPAR(ScriptedClient(default=gentle),
                       AssistConfig(max_queries=1, comparison="joint",
                                    trigger=_trigger(ALWAYS)))
    par.initialize(initialization(scenario))
    pi = planner_input(scenario, 0)
    par.compute_trajectory(pi)
    c0, c1 = par.report()["llm_call"]["candidates"]
    # PDM's own output, re-scored beside its proposals, keeps its score; the crawl, alone a
    # perfect 1.0 under its own progress normalisation, loses progress in the joint one.
    assert c0["score"] == pytest.approx(c0["own_score"], abs=1e-6)
    assert c1["own_score"] == pytest.approx(1.0) and c1["score"] < c1["own_score"]
    assert par.report()["chosen_source"] == "pdm"


def test_unc_with_real_scorer(scenario: Scenario) -> None:
    reply = ("Trajectory: [(10.0, 0.0), (20.0, 0.0), (30.0, 0.0), (40.0, 0.0)]\n"
             "Reasoning: follow the lead.")
    unc = LLMAssistUNC(ScriptedClient(default=reply),
                       AssistConfig(max_queries=1, trigger=_trigger(ALWAYS)))
    history = _run(unc, simple_scenario(num_iterations=6))
    calls = [r["llm_call"] for r in history.planner_reports]
    assert len(calls) == history.num_samples
    for c in calls:
        llm = c["candidates"][1]
        assert llm["score"] is not None and 0.0 <= llm["score"] <= 1.0
        assert llm["reference_score"] is not None
        assert c["chosen_source"] in ("pdm", "llm")


def test_search_assist_closed_loop_deterministic(scenario: Scenario) -> None:
    def run():  # type: ignore[no-untyped-def]
        p = SearchAssistPlanner(AssistConfig(max_queries=2, seed=5, trigger=_trigger(ALWAYS)))
        return _run(p, simple_scenario(num_iterations=8))

    a, b = run(), run()
    assert np.array_equal(a.ego_states, b.ego_states)
    assert derive_seed(5, 1, 0) != derive_seed(5, 1, 1)


def test_par_with_scripted_preset_on_builtin_scenarios() -> None:
    """The scripted LLM preset (default replies) on two generated scenarios, a few steps."""
    from dataclasses import replace

    from llm_assist.llm.config import LLMConfig
    from llm_assist.scenarios.builtin import types as builtin_types
    from llm_assist.scenarios.builtin.suite import HARD_TYPES, generate_scenario

    hard = [t for t in HARD_TYPES if t in builtin_types.GENERATORS][:1]
    for stype in ("following_lane_with_lead", *hard):
        sc = generate_scenario(stype, 0, seed=0)
        n = sc.num_history + 12
        short = replace(sc, time_us=sc.time_us[:n], ego_states=sc.ego_states[:n],
                        tracks=replace(sc.tracks, states=sc.tracks.states[:n],
                                       valid=sc.tracks.valid[:n]),
                        traffic_lights=replace(sc.traffic_lights,
                                               status=sc.traffic_lights.status[:n]))
        par = LLMAssistPAR(LLMConfig.preset("scripted"),
                           AssistConfig(max_queries=2, trigger=_trigger(ALWAYS)))
        history = _run(par, short)
        calls = [r["llm_call"] for r in history.planner_reports]
        assert len(calls) == history.num_samples
        assert all(q["parse"]["ok"] for c in calls for q in c["queries"])
