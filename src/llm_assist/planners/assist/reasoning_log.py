"""The reasoning log: one record per LLM call (a triggered step), as JSONL per scenario.

A record holds the step, what triggered it, every query (prompt hash and the new prompt text,
the raw reply, the parse result or error, latency, tokens, model id), every candidate with its
predicted score, and the choice. The system prompt is stored once per file (first record of a
scenario) and referenced by hash afterwards. Records also travel in the planner's per-step
``report()`` (key ``"llm_call"``), so a simulation history carries them;
:func:`reasoning_by_step` turns a history's reports back into display text for ``render``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llm_assist.core.jsonio import append_jsonl, dumps, safe_file_name, to_json_data
from llm_assist.core.jsonio import write_jsonl as _write_jsonl

__all__ = [
    "CallRecord",
    "CandidateRecord",
    "QueryRecord",
    "ReasoningLog",
    "reasoning_by_step",
    "reasoning_panel",
    "reasoning_text",
    "records_from_reports",
    "write_jsonl",
]


def _json_safe(value: Any) -> Any:
    """Record values: tuples as lists, non-finite floats as None (the stored layout of calls)."""
    return to_json_data(value, nonfinite="null")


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


class ReasoningLog:
    """Call records of one scenario, optionally streamed to ``<log_dir>/<scenario>.jsonl``.

    Args:
        log_dir: Folder for JSONL files (None: keep in memory only).
    """

    def __init__(self, log_dir: str | Path | None = None) -> None:
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.records: list[CallRecord] = []
        self.scenario = ""
        self._system_prompts: dict[str, str] = {}
        self._written_prompts: set[str] = set()
        self._fresh = True

    def start(self, scenario: str) -> None:
        """Begin a scenario (clears the records; its file is created on the first record)."""
        self.records = []
        self.scenario = scenario
        self._written_prompts = set()
        self._fresh = True

    @property
    def path(self) -> Path:
        """The scenario's JSONL file."""
        if self.log_dir is None:
            raise ValueError("this log has no log_dir")
        return self.log_dir / f"{safe_file_name(self.scenario)}.jsonl"

    def register_prompt(self, prompt_hash: str, text: str) -> None:
        """Remember a system prompt's text (written with the first record that uses it)."""
        self._system_prompts[prompt_hash] = text

    def add(self, record: CallRecord) -> dict[str, Any]:
        """Store a record; returns its dict (with the system prompt text the first time)."""
        self.records.append(record)
        data = record.to_dict()
        h = record.system_prompt_hash
        if h not in self._written_prompts and h in self._system_prompts:
            data["system_prompt"] = self._system_prompts[h]
            self._written_prompts.add(h)
        if self.log_dir is not None:
            try:
                if self._fresh:
                    _write_jsonl(self.path, [data])
                else:
                    append_jsonl(self.path, data)
                self._fresh = False
            except OSError:
                pass  # logging must never stop a simulation
        return data


def write_jsonl(records: Iterable[Mapping[str, Any]], path: str | Path) -> Path:
    """Write record dicts as JSON lines, atomically (creates parent folders)."""
    return _write_jsonl(path, [_json_safe(rec) for rec in records])


def records_from_reports(reports: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The call records stored in a history's per-step planner reports, in step order."""
    return [dict(r["llm_call"]) for r in reports if isinstance(r, Mapping)
            and isinstance(r.get("llm_call"), Mapping)]


def reasoning_text(call: Mapping[str, Any], max_chars: int = 600) -> str:
    """A short human-readable summary of one call record (for rendering beside the scene)."""
    lines = []
    trig = ", ".join(str(t.get("text", t.get("name", ""))) for t in call.get("trigger", ()))
    lines.append(f"step {call.get('step')}: LLM called ({trig})")
    cands = {c.get("index"): c for c in call.get("candidates", ())}
    for q in call.get("queries", ()):
        parse = q.get("parse") or {}
        cand = cands.get(q.get("candidate"))
        score = "" if cand is None or cand.get("score") is None else f" -> {cand['score']:.2f}"
        if q.get("backend_error"):
            lines.append(f" q{q.get('index')}: error {q['backend_error']}")
        elif parse.get("ok"):
            reason = parse.get("reasoning") or ""
            what = parse.get("values", parse.get("waypoints"))
            lines.append(f" q{q.get('index')}: {dumps(_json_safe(what))}{score}")
            if reason:
                lines.append(f"    {reason}")
        else:
            lines.append(f" q{q.get('index')}: rejected ({parse.get('code')}: "
                         f"{parse.get('message', '')})")
        if cand is not None and cand.get("error") and parse.get("ok"):
            lines.append(f"    invalid: {cand['error']}")
    chosen = call.get("chosen", 0)
    src = call.get("chosen_source", "pdm")
    c0 = cands.get(0, {})
    best = cands.get(chosen, {})
    s0 = c0.get("score")
    sb = best.get("score")
    summary = f" chose {src} #{chosen}"
    if isinstance(sb, int | float) and isinstance(s0, int | float):
        summary += f" ({sb:.2f} vs PDM {s0:.2f})"
    lines.append(summary)
    text = "\n".join(lines)
    return text if len(text) <= max_chars else text[: max_chars - 3] + "..."


def reasoning_by_step(history: Any, max_chars: int = 600) -> dict[int, str]:
    """Sample index -> reasoning text, for the steps of a history where the LLM was called.

    Args:
        history: A ``SimulationHistory`` (anything with ``planner_reports``).
        max_chars: Truncate each text.
    """
    out: dict[int, str] = {}
    for i, rep in enumerate(getattr(history, "planner_reports", ()) or ()):
        if isinstance(rep, Mapping) and isinstance(rep.get("llm_call"), Mapping):
            out[i] = reasoning_text(rep["llm_call"], max_chars)
    return out


def reasoning_panel(history: Any, hold_steps: int = 10, max_chars: int = 600) -> list[str | None]:
    """Per sample, the reasoning text to show beside the scene (for ``render``).

    A call's text stays on screen for ``hold_steps`` samples (1 s) after its step, marked with
    how long ago it was, so a single call is readable in a 10 Hz animation; None where there is
    nothing to show.
    """
    n = len(getattr(history, "planner_reports", ()) or ())
    texts = reasoning_by_step(history, max_chars)
    out: list[str | None] = [None] * n
    last: tuple[int, str] | None = None
    for i in range(n):
        if i in texts:
            last = (i, texts[i])
        if last is not None and i - last[0] <= hold_steps:
            age = i - last[0]
            out[i] = last[1] if age == 0 else f"({age / 10:.1f} s ago) {last[1]}"
    return out
