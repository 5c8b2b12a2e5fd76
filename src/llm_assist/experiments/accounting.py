"""Runtime accounting from a simulation history: planner time, LLM calls, latency, tokens.

The numbers come from the history's per-step planner runtimes and the planners' per-step
reports (``Planner.report()``). Two report layouts are read:

* the LLM-Assist planners' (``planners.assist``): ``"llm_call"`` holds the step's call record
  (``queries`` with ``latency_s``, tokens, ``backend_error`` and the ``parse`` result with its
  ``reasoning``; ``candidates`` with their predicted scores; ``chosen``), ``"trigger"`` lists
  the reasons that fired, ``"llm_called"`` says whether the LLM was invoked, and ``"pdm"`` is
  PDM-Closed's own report of the step;
* a generic one for other planners: ``"llm_calls"`` (or ``"llm": {"calls": ...}``), a list of
  mappings with ``latency_s``, ``prompt_tokens``, ``completion_tokens``, ``ok`` / ``error``,
  ``trigger`` and ``reasoning``.

PDM-based planners report their best predicted proposal score as ``"best_score"`` (at the top
level, or inside ``"pdm"`` / ``"pdm_scores"``); a list ``"scores"`` of proposal scores works too.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from llm_assist.core.jsonio import finite_or_none
from llm_assist.experiments.rows import RuntimeStats

__all__ = ["llm_calls", "llm_log_entries", "predicted_scores", "runtime_stats", "triggers"]

_SCORE_KEYS = ("best_score", "predicted_score", "pdm_best_score")
_SCORE_LIST_KEYS = ("scores", "proposal_scores")


def _sub(report: Mapping[str, Any], key: str) -> Mapping[str, Any] | None:
    v = report.get(key)
    return v if isinstance(v, Mapping) else None


def _number(v: Any) -> float | None:
    """A finite number from a report value (bools and non-numbers are missing)."""
    return None if isinstance(v, bool) or not isinstance(v, int | float) else finite_or_none(v)


def step_predicted_score(report: Mapping[str, Any]) -> float | None:
    """PDM's best predicted score at one step, or ``None``."""
    for scope in (_sub(report, "pdm"), _sub(report, "pdm_scores"), report):
        if scope is None:
            continue
        for key in _SCORE_KEYS:
            v = _number(scope.get(key))
            if v is not None:
                return v
        for key in _SCORE_LIST_KEYS:
            lst = scope.get(key)
            if isinstance(lst, Sequence) and not isinstance(lst, str) and lst:
                vals = [x for x in (_number(s) for s in lst) if x is not None]
                if vals:
                    return max(vals)
    return None


def predicted_scores(reports: Sequence[Mapping[str, Any]]) -> list[float]:
    """Best predicted score per step; empty unless every reporting step has one."""
    out = [step_predicted_score(r) for r in reports]
    if not out or any(v is None for v in out):
        return []
    return [float(v) for v in out if v is not None]


def _assist_calls(rec: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The queries of an LLM-Assist call record, in the generic layout."""
    cands = {c.get("index"): c for c in rec.get("candidates", ()) if isinstance(c, Mapping)}
    out: list[Mapping[str, Any]] = []
    for q in rec.get("queries", ()):
        if not isinstance(q, Mapping):
            continue
        parse = q.get("parse") if isinstance(q.get("parse"), Mapping) else {}
        assert isinstance(parse, Mapping)
        cand = cands.get(q.get("candidate"))
        error = q.get("backend_error") or (None if parse.get("ok") else (
            parse.get("code") or parse.get("message") or "no parseable reply"))
        out.append({
            "latency_s": q.get("latency_s"), "prompt_tokens": q.get("prompt_tokens"),
            "completion_tokens": q.get("completion_tokens"), "ok": error is None,
            "error": error, "reasoning": parse.get("reasoning") or None,
            "params": parse.get("values"), "waypoints": parse.get("waypoints"),
            "score": None if cand is None else cand.get("score"),
            "chosen": cand is not None and cand.get("index") == rec.get("chosen"),
            "cached": q.get("cached"), "model_id": q.get("model_id"),
            "prompt_hash": q.get("prompt_hash"), "reply": q.get("reply"),
        })
    return out


def llm_calls(report: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The LLM requests of one step (generic layout)."""
    rec = report.get("llm_call")
    if isinstance(rec, Mapping):
        return _assist_calls(rec)
    calls = report.get("llm_calls")
    if calls is None:
        llm = _sub(report, "llm")
        calls = llm.get("calls") if llm is not None else None
    if not isinstance(calls, Sequence) or isinstance(calls, str):
        return []
    return [c for c in calls if isinstance(c, Mapping)]


def invoked(report: Mapping[str, Any]) -> bool:
    """Whether the LLM (or the search control) was invoked at this step."""
    if "llm_called" in report:
        return bool(report["llm_called"])
    return isinstance(report.get("llm_call"), Mapping) or bool(llm_calls(report))


def _step_triggers(report: Mapping[str, Any]) -> list[str]:
    scope = _sub(report, "llm") or report
    t = scope.get("trigger", scope.get("triggers"))
    if isinstance(t, str):
        return [t]
    if isinstance(t, Sequence):
        return [str(x.get("name", x.get("text", "?"))) if isinstance(x, Mapping) else str(x)
                for x in t]
    return []


def triggers(reports: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """How often each invocation trigger fired (counted once per invoked step)."""
    counts: dict[str, int] = {}
    for r in reports:
        if not invoked(r):
            continue
        names = _step_triggers(r)
        if not names:
            names = sorted({str(c["trigger"]) for c in llm_calls(r) if c.get("trigger")})
        for n in names or ["unspecified"]:
            counts[n] = counts.get(n, 0) + 1
    return counts


def _tokens(call: Mapping[str, Any], key: str) -> int:
    v = call.get(key)
    if v is None and isinstance(call.get("usage"), Mapping):
        v = call["usage"].get(key)
    n = _number(v)
    return int(n) if n is not None else 0


def _failed(call: Mapping[str, Any]) -> bool:
    if "ok" in call:
        return not bool(call["ok"])
    return bool(call.get("error"))


def runtime_stats(planner_runtime_s: Sequence[float] | np.ndarray,
                  reports: Sequence[Mapping[str, Any]], *, sim_time_s: float = 0.0,
                  eval_time_s: float = 0.0) -> RuntimeStats:
    """Runtime accounting of one run."""
    t = np.asarray(planner_runtime_s, dtype=np.float64)
    t = t[np.isfinite(t)]
    n = len(planner_runtime_s)
    latencies: list[float] = []
    requests = steps = failures = p_tok = c_tok = 0
    for r in reports:
        calls = llm_calls(r)
        if not invoked(r):
            continue
        steps += 1
        for c in calls:
            requests += 1
            failures += _failed(c)
            lat = _number(c.get("latency_s"))
            if lat is not None:
                latencies.append(lat)
            p_tok += _tokens(c, "prompt_tokens")
            c_tok += _tokens(c, "completion_tokens")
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
    for step, r in enumerate(reports):
        calls = llm_calls(r)
        if not calls:
            continue
        step_trig = _step_triggers(r)
        for q, c in enumerate(calls):
            entry: dict[str, Any] = {"step": step, "query": q}
            if time_us is not None and step < len(time_us):
                entry["time_us"] = int(time_us[step])
            entry["trigger"] = c.get("trigger") or (", ".join(step_trig) or None)
            for key in ("reasoning", "params", "waypoints", "score", "chosen", "error", "ok",
                        "latency_s", "prompt_tokens", "completion_tokens", "cached",
                        "model_id", "prompt_hash", "reply"):
                if c.get(key) is not None:
                    entry[key] = c[key]
            yield entry
