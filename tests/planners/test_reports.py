"""Typed planner reports: the one parser, the call records' round trip, the registry's needs."""

from __future__ import annotations

import dataclasses

import pytest

from llm_assist.experiments import adapters
from llm_assist.experiments.config import PlannerSpec
from llm_assist.experiments.tasks import uses_llm
from llm_assist.planners import registry
from llm_assist.planners.records import CallRecord, CandidateRecord, QueryRecord
from llm_assist.planners.reports import LLMRequest, parse_step_report


def _call() -> CallRecord:
    q0 = QueryRecord(0, "h0", ({"role": "user", "content": "scene"},), reply="r",
                     latency_s=0.25, prompt_tokens=10, completion_tokens=4, model_id="m",
                     parse={"ok": True, "reasoning": "slow down", "values": {"decel_max": 3.0}},
                     candidate=1)
    q1 = QueryRecord(1, "h1", (), latency_s=0.5, backend_error="LLMTimeoutError: slow")
    cands = (CandidateRecord(0, "pdm", score=0.4), CandidateRecord(1, "llm", 0, score=0.8,
                                                                   metrics={"ttc": 1.0}))
    return CallRecord("llm_assist_par", 7, 700_000, ({"name": "total", "text": "t"},), "sys",
                      (q0, q1), cands, 1, "budget", 0.75, "scn")


def test_call_record_round_trip() -> None:
    call = _call()
    back = CallRecord.from_dict(call.to_dict())
    assert back == call
    assert back.chosen_source == "llm" and back.candidate(1) == call.candidates[1]
    assert back.candidate(None) is None and back.candidate(5) is None


def test_assist_report_parses_to_typed_requests() -> None:
    step = parse_step_report({"trigger": [{"name": "total"}], "llm_called": True,
                              "pdm": {"best_score": 0.4}, "llm_call": _call().to_dict()})
    assert step.invoked and step.triggers == ("total",) and step.predicted_score == 0.4
    assert step.call is not None and step.call.step == 7
    ok, failed = step.requests
    assert (ok.ok, ok.score, ok.chosen, ok.reasoning, ok.params) == (
        True, 0.8, True, "slow down", {"decel_max": 3.0})
    assert (failed.ok, failed.error, failed.score) == (False, "LLMTimeoutError: slow", None)


def test_generic_report_and_malformed_parts() -> None:
    step = parse_step_report({"best_score": float("nan"), "scores": [0.2, "x", 0.6],
                              "llm_calls": [{"latency_s": 1.0, "usage": {"prompt_tokens": 3},
                                             "error": "boom", "trigger": "mine"}, "junk"]})
    assert step.invoked and step.predicted_score == 0.6 and step.call is None
    (req,) = step.requests
    assert req == LLMRequest(latency_s=1.0, prompt_tokens=3, ok=False, error="boom",
                             trigger="mine")
    assert parse_step_report({"llm_call": "not a record"}) == parse_step_report({})


def test_registry_says_what_each_planner_needs() -> None:
    needs = {n: registry.planner_needs(n) for n in registry.available_planners()}
    assert all(v is not None for v in needs.values()), needs
    llm = {n for n, v in needs.items() if v is not None and v.llm}
    seeded = {n for n, v in needs.items() if v is not None and v.seeded}
    assert llm == {"llm_assist_par", "llm_assist_unc", "llm_only"}
    assert seeded == llm | {"search_assist"}
    for name, v in needs.items():
        assert v is not None
        cls = v.config_type()
        if v.seed == "config":  # the seed is a field of that config type
            assert cls is not None and "seed" in {f.name for f in dataclasses.fields(cls)}
        if cls is not None:
            assert dataclasses.is_dataclass(cls), name
    with pytest.raises(ValueError, match="config type"):
        registry.PlannerNeeds(seed="config")


def test_task_kwargs_follow_the_needs() -> None:
    par = adapters.planner_kwargs(PlannerSpec("llm_assist_par"), llm="L", seed=3)
    assert par == {"config": {"seed": 3}, "llm": "L"}
    search = adapters.planner_kwargs(PlannerSpec("search_assist"), llm="L", seed=3)
    assert search == {"config": {"seed": 3}}
    assert adapters.planner_kwargs(PlannerSpec("pdm_closed"), llm="L", seed=3) == {}
    assert not PlannerSpec("pdm_closed").is_seeded and not uses_llm(PlannerSpec("pdm_closed"))
    # Undeclared (an import path): run per seed, keyed by the LLM, keywords only on request.
    ext = PlannerSpec("pkg.mod:Planner")
    assert ext.is_seeded and uses_llm(ext)
    assert adapters.planner_kwargs(ext, llm="L", seed=3) == {}
    asked = PlannerSpec("pkg.mod:Planner", seeded=True, llm="openai")
    assert adapters.planner_kwargs(asked, llm="L", seed=3) == {"seed": 3, "llm": "L"}
