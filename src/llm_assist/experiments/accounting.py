"""Runtime accounting from a simulation history: planner time, LLM calls, latency, tokens.

The numbers come from the history's per-step planner runtimes and the planners' per-step
reports (``Planner.report()``), read through the one report parser,
:func:`llm_assist.planners.reports.parse_step_report` (its docstring lists the layouts).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from llm_assist.experiments.rows import RuntimeStats
from llm_assist.planners.reports import LLMRequest, parse_step_report

__all__ = ["llm_calls", "llm_log_entries", "predicted_scores", "runtime_stats", "triggers"]


def step_predicted_score(report: Mapping[str, Any]) -> float | None:
    """PDM's best predicted score at one step, or ``None``."""
    return parse_step_report(report).predicted_score


def predicted_scores(reports: Sequence[Mapping[str, Any]]) -> list[float]:
    """Best predicted score per step; empty unless every reporting step has one."""
    out = [parse_step_report(r).predicted_score for r in reports]
    if not out or any(v is None for v in out):
        return []
    return [float(v) for v in out if v is not None]


def llm_calls(report: Mapping[str, Any]) -> tuple[LLMRequest, ...]:
    """The LLM requests of one step."""
    return parse_step_report(report).requests


def invoked(report: Mapping[str, Any]) -> bool:
    """Whether the LLM (or the search control) was invoked at this step."""
    return parse_step_report(report).invoked


def triggers(reports: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """How often each invocation trigger fired (counted once per invoked step)."""
    counts: dict[str, int] = {}
    for r in reports:
        step = parse_step_report(r)
        if not step.invoked:
            continue
        names = list(step.triggers) or sorted({c.trigger for c in step.requests if c.trigger})
        for n in names or ["unspecified"]:
            counts[n] = counts.get(n, 0) + 1
    return counts


def runtime_stats(planner_runtime_s: Sequence[float] | np.ndarray,
                  reports: Sequence[Mapping[str, Any]], *, sim_time_s: float = 0.0,
                  eval_time_s: float = 0.0) -> RuntimeStats:
    """Runtime accounting of one run."""
    steps_ = [parse_step_report(r) for r in reports]
    t = np.asarray(planner_runtime_s, dtype=np.float64)
    t = t[np.isfinite(t)]
    n = len(planner_runtime_s)
    latencies: list[float] = []
    requests = steps = failures = p_tok = c_tok = 0
    for step in steps_:
        if not step.invoked:
            continue
        steps += 1
        for c in step.requests:
            requests += 1
            failures += not c.ok
            if c.latency_s is not None:
                latencies.append(c.latency_s)
            p_tok += c.prompt_tokens or 0
            c_tok += c.completion_tokens or 0
    lat_arr = np.asarray(latencies)
    llm_time = float(lat_arr.sum()) if len(lat_arr) else 0.0
    return RuntimeStats(
        num_steps=n,
        planner_time_total_s=float(t.sum()) if len(t) else 0.0,
        planner_time_mean_s=float(t.mean()) if len(t) else 0.0,
        planner_time_p50_s=float(np.percentile(t, 50)) if len(t) else 0.0,
        planner_time_p95_s=float(np.percentile(t, 95)) if len(t) else 0.0,
        planner_time_max_s=float(t.max()) if len(t) else 0.0,
        llm_requests=requests,
        llm_steps=steps,
        llm_call_rate=steps / n if n else 0.0,
        llm_queries_per_call=requests / steps if steps else 0.0,
        llm_failures=failures,
        llm_time_s=llm_time,
        llm_time_per_step_s=llm_time / n if n else 0.0,
        llm_latency_p50_s=float(np.percentile(lat_arr, 50)) if len(lat_arr) else 0.0,
        llm_latency_p95_s=float(np.percentile(lat_arr, 95)) if len(lat_arr) else 0.0,
        prompt_tokens=p_tok,
        completion_tokens=c_tok,
        sim_time_s=sim_time_s,
        eval_time_s=eval_time_s,
    )


def llm_log_entries(reports: Sequence[Mapping[str, Any]],
                    time_us: Sequence[int] | None = None) -> Iterator[dict[str, Any]]:
    """One JSON-safe record per LLM request: step, trigger, reasoning, outcome, cost."""
    for index, r in enumerate(reports):
        step = parse_step_report(r)
        for q, c in enumerate(step.requests):
            entry: dict[str, Any] = {"step": index, "query": q}
            if time_us is not None and index < len(time_us):
                entry["time_us"] = int(time_us[index])
            entry["trigger"] = c.trigger or (", ".join(step.triggers) or None)
            entry.update(c.log_fields())
            yield entry
