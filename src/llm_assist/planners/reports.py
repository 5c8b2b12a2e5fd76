"""Typed per-step planner reports: what one step says about PDM's score and the LLM, one parser.

A planner's ``report()`` is a JSON object per step, stored in the simulation history. The one
reader is :func:`parse_step_report`; accounting, experiment reports and the reasoning display
consume its :class:`StepReport` instead of looking keys up themselves. Two producer layouts:

* the LLM-Assist planners': ``"llm_call"`` holds the step's call record
  (:class:`~llm_assist.planners.records.CallRecord`), ``"llm_called"`` whether the LLM (or the
  search control) was invoked, ``"trigger"`` the reasons that fired, ``"pdm"`` PDM-Closed's own
  report of the step and ``"pdm_scores"`` the summary of its evaluation;
* any other planner's (plugins included): ``"llm_calls"``, a list of requests in the layout of
  :class:`LLMRequest` (``latency_s``, ``prompt_tokens`` / ``completion_tokens`` at the top or
  in ``usage``, ``ok`` or ``error``, ``reasoning``, ``trigger``, ...) and optionally
  ``"trigger"``.

PDM-based planners report their best predicted proposal score as ``"best_score"`` (at the top
level as PDM-Closed does, or inside ``"pdm"`` / ``"pdm_scores"``); a list ``"scores"`` of
proposal scores works too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from llm_assist.core.jsonio import finite_or_none
from llm_assist.planners.records import CallRecord

__all__ = ["LLMRequest", "StepReport", "parse_step_report"]

_LOG_FIELDS = ("reasoning", "params", "waypoints", "score", "chosen", "error", "ok",
               "latency_s", "prompt_tokens", "completion_tokens", "cached", "model_id",
               "prompt_hash", "reply")
"""The request fields of an LLM log entry, in their written order."""


def _number(v: Any) -> float | None:
    """A finite number from a report value (bools and non-numbers are missing)."""
    return None if isinstance(v, bool) or not isinstance(v, int | float) else finite_or_none(v)


def _tokens(call: Mapping[str, Any], key: str) -> int | None:
    v = call.get(key)
    usage = call.get("usage")
    if v is None and isinstance(usage, Mapping):
        v = usage.get(key)
    n = _number(v)
    return None if n is None else int(n)


@dataclass(frozen=True, slots=True)
class LLMRequest:
    """One LLM request of a step, whichever planner made it.

    Attributes:
        latency_s: Wall time of the request [s] (None: not reported).
        prompt_tokens: Prompt tokens (None: not reported).
        completion_tokens: Generated tokens (None: not reported).
        ok: Whether it produced a usable reply.
        error: Why not (a backend error or the parse error's code).
        reasoning: The reply's reasoning text.
        params: PAR parameter values of the reply.
        waypoints: UNC waypoints of the reply.
        score: Predicted score of the candidate it produced.
        chosen: Whether that candidate was chosen (None: not reported).
        cached: Served by the record/replay cache (None: not reported).
        model_id: The model that answered.
        prompt_hash: Hash of the messages sent.
        reply: The raw reply.
        trigger: What triggered the request, when the planner says per request.
    """

    latency_s: float | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    ok: bool = True
    error: str | None = None
    reasoning: str | None = None
    params: Any = None
    waypoints: Any = None
    score: float | None = None
    chosen: bool | None = None
    cached: bool | None = None
    model_id: str | None = None
    prompt_hash: str | None = None
    reply: str | None = None
    trigger: str | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> LLMRequest:
        """A request of the generic ``"llm_calls"`` layout."""
        error = d.get("error")
        ok = bool(d["ok"]) if "ok" in d else not error
        trig = d.get("trigger")
        return cls(
            latency_s=_number(d.get("latency_s")), prompt_tokens=_tokens(d, "prompt_tokens"),
            completion_tokens=_tokens(d, "completion_tokens"), ok=ok,
            error=None if error is None else str(error),
            reasoning=d.get("reasoning") or None, params=d.get("params"),
            waypoints=d.get("waypoints"), score=_number(d.get("score")),
            chosen=None if d.get("chosen") is None else bool(d.get("chosen")),
            cached=None if d.get("cached") is None else bool(d.get("cached")),
            model_id=d.get("model_id"), prompt_hash=d.get("prompt_hash"),
            reply=d.get("reply"), trigger=None if not trig else str(trig),
        )

    @classmethod
    def from_call(cls, call: CallRecord) -> tuple[LLMRequest, ...]:
        """The requests of an LLM-Assist call record."""
        out = []
        for q in call.queries:
            parse = q.parse or {}
            cand = call.candidate(q.candidate)
            error = q.backend_error or (None if parse.get("ok") else (
                parse.get("code") or parse.get("message") or "no parseable reply"))
            out.append(cls(
                latency_s=q.latency_s, prompt_tokens=q.prompt_tokens,
                completion_tokens=q.completion_tokens, ok=error is None, error=error,
                reasoning=parse.get("reasoning") or None, params=parse.get("values"),
                waypoints=parse.get("waypoints"),
                score=None if cand is None else cand.score,
                chosen=cand is not None and cand.index == call.chosen, cached=q.cached,
                model_id=q.model_id, prompt_hash=q.prompt_hash, reply=q.reply,
            ))
        return tuple(out)

    def log_fields(self) -> dict[str, Any]:
        """The fields of an LLM log entry (those reported, in a fixed order)."""
        out: dict[str, Any] = {}
        for key in _LOG_FIELDS:
            v = getattr(self, key)
            if v is not None:
                out[key] = v
        return out


@dataclass(frozen=True, slots=True)
class StepReport:
    """What one step's report says.

    Attributes:
        invoked: Whether the LLM (or the search control) was invoked at this step.
        triggers: Names of the triggers that fired (empty: none reported).
        requests: The LLM requests made.
        call: The LLM-Assist call record, if the planner wrote one.
        predicted_score: PDM's best predicted proposal score, if reported.
    """

    invoked: bool = False
    triggers: tuple[str, ...] = ()
    requests: tuple[LLMRequest, ...] = ()
    call: CallRecord | None = None
    predicted_score: float | None = None


def _predicted_score(report: Mapping[str, Any]) -> float | None:
    for key in ("pdm", "pdm_scores", None):
        scope = report if key is None else report.get(key)
        if not isinstance(scope, Mapping):
            continue
        v = _number(scope.get("best_score"))
        if v is not None:
            return v
        lst = scope.get("scores")
        if isinstance(lst, Sequence) and not isinstance(lst, str):
            vals = [x for x in (_number(s) for s in lst) if x is not None]
            if vals:
                return max(vals)
    return None


def _trigger_names(report: Mapping[str, Any]) -> tuple[str, ...]:
    t = report.get("trigger")
    if isinstance(t, str):
        return (t,)
    if isinstance(t, Sequence):
        return tuple(str(x.get("name", x.get("text", "?"))) if isinstance(x, Mapping) else str(x)
                     for x in t)
    return ()


def parse_step_report(report: Mapping[str, Any]) -> StepReport:
    """The typed form of one step's planner report (malformed parts are left out)."""
    raw_call = report.get("llm_call")
    call = CallRecord.from_dict(raw_call) if isinstance(raw_call, Mapping) else None
    if call is not None:
        requests = LLMRequest.from_call(call)
    else:
        calls = report.get("llm_calls")
        calls = calls if isinstance(calls, Sequence) and not isinstance(calls, str) else ()
        requests = tuple(LLMRequest.from_dict(c) for c in calls if isinstance(c, Mapping))
    if "llm_called" in report:
        invoked = bool(report["llm_called"])
    else:
        invoked = call is not None or bool(requests)
    return StepReport(invoked, _trigger_names(report), requests, call,
                      _predicted_score(report))
