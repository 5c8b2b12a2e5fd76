"""Runtime accounting from planner reports (the LLM-Assist layout and the generic one)."""

from __future__ import annotations

import pytest

from llm_assist.experiments import accounting


def _assist_step(called: bool, *, best: float = 0.9, queries: int = 0) -> dict:
    rep: dict = {"trigger": [], "llm_called": called, "chosen_source": "pdm", "llm_time_s": 0.0,
                 "pdm_scores": {"best_score": best}, "pdm": {"best_score": best}}
    if called:
        rep["trigger"] = [{"name": "total", "value": best, "threshold": 0.95, "text": "t"},
                          {"name": "ttc", "value": 0.0, "threshold": 1.0, "text": "t"}]
        rep["llm_call"] = {
            "step": 3, "chosen": 1,
            "queries": [
                {"index": q, "latency_s": 0.5, "prompt_tokens": 100, "completion_tokens": 20,
                 "backend_error": None if q != 1 else "LLMTimeoutError: slow",
                 "parse": {"ok": True, "reasoning": f"r{q}", "values": {"headway_time": 2.0}}
                 if q != 1 else None, "candidate": q + 1 if q != 1 else None, "cached": False}
                for q in range(queries)],
            "candidates": [{"index": 0, "source": "pdm", "score": best},
                           {"index": 1, "source": "llm", "score": 0.97},
                           {"index": 3, "source": "llm", "score": 0.5}],
        }
    return rep


def test_assist_reports() -> None:
    reports = [_assist_step(False), _assist_step(True, best=0.6, queries=3), _assist_step(False),
               _assist_step(True, best=0.7, queries=1)]
    rt = accounting.runtime_stats([0.01, 1.6, 0.01, 0.6], reports)
    assert (rt.num_steps, rt.llm_steps, rt.llm_requests, rt.llm_failures) == (4, 2, 4, 1)
    assert rt.llm_call_rate == 0.5 and rt.llm_queries_per_call == 2.0
    assert rt.llm_time_s == pytest.approx(2.0) and rt.llm_time_per_step_s == pytest.approx(0.5)
    assert (rt.prompt_tokens, rt.completion_tokens) == (400, 80)
    assert rt.planner_time_max_s == pytest.approx(1.6)
    assert accounting.triggers(reports) == {"total": 2, "ttc": 2}
    assert accounting.predicted_scores(reports) == [0.9, 0.6, 0.9, 0.7]
    log = list(accounting.llm_log_entries(reports, [0, 100_000, 200_000, 300_000]))
    assert [(e["step"], e["query"]) for e in log] == [(1, 0), (1, 1), (1, 2), (3, 0)]
    assert log[0]["reasoning"] == "r0" and log[0]["chosen"] and log[0]["score"] == 0.97
    assert log[1]["error"].startswith("LLMTimeoutError") and not log[1]["ok"]
    assert log[2]["score"] == 0.5 and not log[2]["chosen"]
    assert log[0]["trigger"] == "total, ttc" and log[0]["time_us"] == 100_000


def test_generic_reports_and_pdm_scores() -> None:
    reports = [{"best_score": 0.8}, {"scores": [0.1, 0.95, 0.3],
                                     "llm_calls": [{"latency_s": 2.0, "ok": False,
                                                    "usage": {"prompt_tokens": 7}}]}]
    rt = accounting.runtime_stats([0.1, 0.2], reports)
    assert (rt.llm_steps, rt.llm_requests, rt.llm_failures, rt.prompt_tokens) == (1, 1, 1, 7)
    assert accounting.predicted_scores(reports) == [0.8, 0.95]
    assert accounting.predicted_scores([{"best_score": 0.8}, {}]) == []  # not a PDM planner
    assert accounting.triggers(reports) == {"unspecified": 1}
    empty = accounting.runtime_stats([], [])
    assert empty.num_steps == 0 and empty.planner_time_mean_s == 0.0
