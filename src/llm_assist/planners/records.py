"""Typed records of an LLM call (one triggered step): its queries, candidates and choice.

The LLM-Assist planners build them, write them to the reasoning log and carry them in their
per-step report (key ``"llm_call"``); :meth:`CallRecord.from_dict` is the one reader of the
stored form, used by accounting, reports and the reasoning display. ``to_dict`` is the stored
layout (changing it changes history bytes: ``tests/golden``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from llm_assist.core.jsonio import to_json_data

__all__ = ["CallRecord", "CandidateRecord", "QueryRecord"]


def _json_safe(value: Any) -> Any:
    """Record values: tuples as lists, non-finite floats as None (the stored layout of calls)."""
    return to_json_data(value, nonfinite="null")

def _mapping(v: Any) -> Mapping[str, Any] | None:
    return v if isinstance(v, Mapping) else None


def _seq(v: Any) -> Sequence[Any]:
    return v if isinstance(v, Sequence) and not isinstance(v, str) else ()


def _int(v: Any, default: int | None = 0) -> int | None:
    return int(v) if isinstance(v, int | float) and not isinstance(v, bool) else default


def _float(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _str(v: Any) -> str | None:
    return v if isinstance(v, str) else None


@dataclass(frozen=True, slots=True)
class QueryRecord:
    """One LLM request of a call.

    Attributes:
        index: 0-based query number within the call.
        prompt_hash: Hash of the full message list sent.
        prompt: The messages new since the previous query (the first query: the scene text).
        reply: Raw reply text (None if the backend failed).
        finish_reason: The backend's finish reason.
        latency_s: Wall time of the request.
        prompt_tokens: Prompt tokens reported.
        completion_tokens: Generated tokens reported.
        model_id: Model that answered.
        cached: Served by the record/replay cache.
        parse: The parse result (``ok``, values or waypoints) or parse error (``code``).
        backend_error: ``"<ErrorType>: message"`` when the request itself failed.
        candidate: Index of the candidate this query produced, if any.
        constrained: Whether a grammar constrained the reply.
    """

    index: int
    prompt_hash: str
    prompt: tuple[dict[str, str], ...]
    reply: str | None = None
    finish_reason: str | None = None
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    model_id: str = ""
    cached: bool = False
    parse: Mapping[str, Any] | None = None
    backend_error: str | None = None
    candidate: int | None = None
    constrained: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "index": self.index, "prompt_hash": self.prompt_hash, "prompt": list(self.prompt),
            "reply": self.reply, "finish_reason": self.finish_reason,
            "latency_s": round(self.latency_s, 6), "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens, "model_id": self.model_id,
            "cached": self.cached, "parse": _json_safe(self.parse),
            "backend_error": self.backend_error, "candidate": self.candidate,
            "constrained": self.constrained,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> QueryRecord:
        """The record of a stored query (missing or mistyped fields take their defaults)."""
        return cls(
            index=_int(d.get("index")) or 0, prompt_hash=_str(d.get("prompt_hash")) or "",
            prompt=tuple(dict(m) for m in _seq(d.get("prompt")) if isinstance(m, Mapping)),
            reply=_str(d.get("reply")), finish_reason=_str(d.get("finish_reason")),
            latency_s=_float(d.get("latency_s")) or 0.0,
            prompt_tokens=_int(d.get("prompt_tokens")) or 0,
            completion_tokens=_int(d.get("completion_tokens")) or 0,
            model_id=_str(d.get("model_id")) or "", cached=bool(d.get("cached", False)),
            parse=_mapping(d.get("parse")), backend_error=_str(d.get("backend_error")),
            candidate=_int(d.get("candidate"), None), constrained=bool(d.get("constrained")),
        )


@dataclass(frozen=True, slots=True)
class CandidateRecord:
    """One candidate trajectory of a call.

    Attributes:
        index: 0 is PDM's own result; the rest come from queries (or the search schedule).
        source: ``"pdm"``, ``"llm"`` or ``"search"``.
        query: The query that produced it.
        args: PAR parameters (PAR, search) or None.
        waypoints: Scene-frame waypoints (UNC) or None.
        score: Predicted score (None when the candidate failed).
        reference_score: PDM's default score in the same evaluation (the bar to beat).
        metrics: Sub-scores of its best proposal.
        cleared: Whether it resolves the triggers.
        emergency_brake: Whether the emergency brake fired for it.
        error: Why it failed (parse error, invalid parameters, implausible trajectory).
        own_score: Its own evaluation's score when ``score`` comes from the joint comparison.
    """

    index: int
    source: str
    query: int | None = None
    args: Mapping[str, Any] | None = None
    waypoints: tuple[tuple[float, float], ...] | None = None
    score: float | None = None
    reference_score: float | None = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    cleared: bool = False
    emergency_brake: bool = False
    error: str | None = None
    own_score: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return _json_safe({
            "index": self.index, "source": self.source, "query": self.query,
            "args": self.args, "waypoints": self.waypoints, "score": self.score,
            "reference_score": self.reference_score, "metrics": self.metrics,
            "cleared": self.cleared, "emergency_brake": self.emergency_brake,
            "error": self.error, "own_score": self.own_score,
        })

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CandidateRecord:
        """The record of a stored candidate."""
        wps = d.get("waypoints")
        metrics = _mapping(d.get("metrics")) or {}
        return cls(
            index=_int(d.get("index")) or 0, source=_str(d.get("source")) or "",
            query=_int(d.get("query"), None), args=_mapping(d.get("args")),
            waypoints=None if wps is None else tuple(
                (float(p[0]), float(p[1])) for p in _seq(wps) if len(_seq(p)) >= 2),
            score=_float(d.get("score")), reference_score=_float(d.get("reference_score")),
            metrics={k: v for k, v in metrics.items() if isinstance(v, int | float)},
            cleared=bool(d.get("cleared")), emergency_brake=bool(d.get("emergency_brake")),
            error=_str(d.get("error")), own_score=_float(d.get("own_score")),
        )


@dataclass(frozen=True, slots=True)
class CallRecord:
    """Everything about one triggered step.

    Attributes:
        planner: Planner name.
        step: Simulation iteration.
        time_us: Timestamp of the step.
        trigger: The reasons that fired (``TriggerDecision.to_list()``).
        system_prompt_hash: Hash of the system prompt.
        queries: The LLM requests made.
        candidates: Candidate 0 (PDM) and the rest.
        chosen: Index of the chosen candidate.
        stop_reason: Why the loop ended (``"cleared"``, ``"budget"``, ``"backend_error"``).
        llm_time_s: Total LLM wall time of the step.
        scenario: Scenario key (set by the planner when known).
    """

    planner: str
    step: int
    time_us: int
    trigger: tuple[Mapping[str, Any], ...]
    system_prompt_hash: str
    queries: tuple[QueryRecord, ...]
    candidates: tuple[CandidateRecord, ...]
    chosen: int
    stop_reason: str
    llm_time_s: float
    scenario: str = ""

    @property
    def chosen_source(self) -> str:
        """Source of the chosen candidate."""
        for c in self.candidates:
            if c.index == self.chosen:
                return c.source
        return "pdm"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "scenario": self.scenario, "planner": self.planner, "step": self.step,
            "time_us": self.time_us, "trigger": _json_safe(self.trigger),
            "system_prompt_hash": self.system_prompt_hash,
            "queries": [q.to_dict() for q in self.queries],
            "candidates": [c.to_dict() for c in self.candidates],
            "chosen": self.chosen, "chosen_source": self.chosen_source,
            "stop_reason": self.stop_reason, "llm_time_s": round(self.llm_time_s, 6),
            "num_queries": len(self.queries),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CallRecord:
        """The record of a stored call (a report's ``"llm_call"`` or a reasoning-log line)."""
        return cls(
            planner=_str(d.get("planner")) or "", step=_int(d.get("step")) or 0,
            time_us=_int(d.get("time_us")) or 0,
            trigger=tuple(t for t in _seq(d.get("trigger")) if isinstance(t, Mapping)),
            system_prompt_hash=_str(d.get("system_prompt_hash")) or "",
            queries=tuple(QueryRecord.from_dict(q) for q in _seq(d.get("queries"))
                          if isinstance(q, Mapping)),
            candidates=tuple(CandidateRecord.from_dict(c) for c in _seq(d.get("candidates"))
                             if isinstance(c, Mapping)),
            chosen=_int(d.get("chosen")) or 0, stop_reason=_str(d.get("stop_reason")) or "",
            llm_time_s=_float(d.get("llm_time_s")) or 0.0,
            scenario=_str(d.get("scenario")) or "",
        )

    def candidate(self, index: int | None) -> CandidateRecord | None:
        """The candidate with that index, or None."""
        if index is None:
            return None
        return next((c for c in self.candidates if c.index == index), None)
