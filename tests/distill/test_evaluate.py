"""The distillation benchmark's runner: records per method and scenario, resume, the summary's
paired table, and the LLM's threads shared out between worker processes."""

from __future__ import annotations

import os
from pathlib import Path

from llm_assist.core.jsonio import read_jsonl
from llm_assist.distill.evaluate import _make, run_benchmark, summary, worker_threads
from llm_assist.distill.label import LabelJob
from llm_assist.llm.config import LLMConfig

CONES = LabelJob("easy", "hard_cones_intruding_lane", 100, 0, "nonreactive")


def test_records_resume_and_the_paired_table(tmp_path: Path) -> None:
    out = tmp_path / "eval.jsonl"
    seen: list[str] = []
    records = run_benchmark(out, ["pdm_closed", "fixed:wide_offsets"], [CONES],
                            lambda r: seen.append(r["method"]))
    assert seen == ["pdm_closed", "fixed:wide_offsets"]
    score = {r["method"]: r["score"] for r in records}
    # PDM-Closed stops behind the cones; the wide offsets pass them (unseen seed 100).
    assert score["pdm_closed"] < 0.5 <= score["fixed:wide_offsets"], score
    assert all(r["llm"]["calls"] == 0 and r["cpu_s"] > 0 for r in records)
    again = run_benchmark(out, ["pdm_closed", "fixed:wide_offsets"], [CONES],
                          lambda r: seen.append(r["method"]))
    assert len(seen) == 2 and len(read_jsonl(out)) == 2 and len(again) == 2  # resumed
    table = summary(records, ["pdm_closed", "fixed:wide_offsets"], {"hard": lambda r: True},
                    n_boot=200)
    row = next(line for line in table.splitlines() if "fixed:wide_offsets" in line
               and "nonreactive" in line)
    diff = 100 * (score["fixed:wide_offsets"] - score["pdm_closed"])
    assert f"+{diff:.1f}" in row, row


def test_worker_processes_share_the_cores_out_between_their_models(monkeypatch) -> None:
    """Each of two workers gets half the cores for its in-process model; one process keeps the
    preset's threads; the threads reach the planner's LLM configuration."""
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert worker_threads(1) is None and worker_threads(2) == 1 and worker_threads(3) == 1
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert worker_threads(2) == 4
    taught = _make("par_taught", n_threads=1)._client_spec
    assert isinstance(taught, LLMConfig) and taught.n_threads == 1 and taught.adapter is not None
    base = _make("par_base")._client_spec
    assert isinstance(base, LLMConfig) and base.n_threads is None and base.adapter is None
