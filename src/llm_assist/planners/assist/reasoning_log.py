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
from pathlib import Path
from typing import Any

from llm_assist.core.jsonio import append_jsonl, dumps, safe_file_name, to_json_data
from llm_assist.core.jsonio import write_jsonl as _write_jsonl
from llm_assist.planners.records import CallRecord, CandidateRecord, QueryRecord
from llm_assist.planners.reports import parse_step_report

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
    """The call records stored in a history's per-step planner reports, in step order (as
    stored, the system prompt text included where it was)."""
    return [dict(r["llm_call"]) for r in reports
            if isinstance(r, Mapping) and parse_step_report(r).call is not None]


def reasoning_text(call: CallRecord | Mapping[str, Any], max_chars: int = 600) -> str:
    """A short human-readable summary of one call record (for rendering beside the scene)."""
    rec = call if isinstance(call, CallRecord) else CallRecord.from_dict(call)
    lines = []
    trig = ", ".join(str(t.get("text", t.get("name", ""))) for t in rec.trigger)
    lines.append(f"step {rec.step}: LLM called ({trig})")
    for q in rec.queries:
        parse = q.parse or {}
        cand = rec.candidate(q.candidate)
        score = "" if cand is None or cand.score is None else f" -> {cand.score:.2f}"
        if q.backend_error:
            lines.append(f" q{q.index}: error {q.backend_error}")
        elif parse.get("ok"):
            reason = parse.get("reasoning") or ""
            what = parse.get("values", parse.get("waypoints"))
            lines.append(f" q{q.index}: {dumps(_json_safe(what))}{score}")
            if reason:
                lines.append(f"    {reason}")
        else:
            lines.append(f" q{q.index}: rejected ({parse.get('code')}: "
                         f"{parse.get('message', '')})")
        if cand is not None and cand.error and parse.get("ok"):
            lines.append(f"    invalid: {cand.error}")
    c0 = rec.candidate(0)
    best = rec.candidate(rec.chosen)
    summary = f" chose {rec.chosen_source} #{rec.chosen}"
    if best is not None and c0 is not None and best.score is not None \
            and c0.score is not None:
        summary += f" ({best.score:.2f} vs PDM {c0.score:.2f})"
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
        call = parse_step_report(rep).call if isinstance(rep, Mapping) else None
        if call is not None:
            out[i] = reasoning_text(call, max_chars)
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
