"""The distillation dataset: closed-loop labels of many scenarios as JSONL, resumable.

Two files per dataset:

* ``FILE`` (one line per query, the training rows): ``messages`` (the embedded preset's exact
  system and user text), ``reply`` (the label's PAR reply), ``label``, ``candidates`` (every
  menu item's closed-loop score of that scenario) and ``provenance`` (suite, type, seed, index,
  mode, step, token, commit, menu);
* ``FILE.scenarios.jsonl`` (one line per scenario, triggered or not): every candidate's score,
  metrics, queries and CPU time. It is what resuming reads (a killed build loses at most the
  scenarios in flight) and what the best fixed parameter set and the menu oracle come from.

Labels come only from training seeds (< :data:`TRAIN_SEED_LIMIT`), so evaluation seeds stay
unseen.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

from llm_assist.core.jsonio import append_jsonl, read_jsonl, write_jsonl
from llm_assist.distill.label import (
    MIN_GAIN,
    TIE_TOLERANCE,
    LabelJob,
    ScenarioLabel,
    label_scenario,
)
from llm_assist.distill.menu import menu_item, reply_for
from llm_assist.experiments.store import git_commit

__all__ = ["TRAIN_SEED_LIMIT", "DatasetError", "build_dataset", "label_jobs", "load_rows",
           "load_scenarios", "scenarios_path", "seed_range", "to_openai", "type_groups",
           "without_ties"]

TRAIN_SEED_LIMIT = 100
"""Seeds below this are training seeds; evaluation uses seeds at or above it."""

MENU_VERSION = "menu-1"
"""Bumped whenever :data:`~llm_assist.distill.menu.MENU` changes."""


class DatasetError(ValueError):
    """A dataset request or file that cannot be used (the message says which and why)."""


def type_groups() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Scenario groups by name: ``hard`` (the long-tail types of the ``easy`` suite), ``val14``
    and ``interplan``, each as (suite, types)."""
    from llm_assist.scenarios.builtin import suite as builtin

    return {"hard": ("easy", builtin.HARD_TYPES), "val14": ("val14", builtin.SCENARIO_TYPES),
            "interplan": ("interplan", builtin.INTERPLAN_TYPES)}


def seed_range(text: str) -> list[int]:
    """The seeds of ``FIRST-LAST`` (or one seed).

    Raises:
        ValueError: Not a non-empty range of integers.
    """
    lo, _, hi = text.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    if not seeds:
        raise ValueError(f"empty seed range {text!r}")
    return seeds


def scenarios_path(out: str | Path) -> Path:
    """The per-scenario companion file of dataset ``out``."""
    out = Path(out)
    return out.with_name(out.name + ".scenarios.jsonl")


def label_jobs(groups: Iterable[tuple[str, Sequence[str]]], seeds: Sequence[int],
               per_type: int = 1, modes: Sequence[str] = ("nonreactive",)) -> list[LabelJob]:
    """Jobs for every (suite, type) of ``groups`` x seed x index < ``per_type`` x mode.

    Raises:
        DatasetError: A seed is not a training seed.
    """
    bad = [s for s in seeds if not 0 <= s < TRAIN_SEED_LIMIT]
    if bad:
        raise DatasetError(f"labels come from training seeds 0-{TRAIN_SEED_LIMIT - 1} only; "
                           f"got {bad}")
    return [LabelJob(suite, t, seed, i, mode) for suite, types in groups for t in types
            for seed in seeds for i in range(per_type) for mode in modes]


def _rows(label: ScenarioLabel, commit: str | None) -> Iterator[dict[str, Any]]:
    item = menu_item(label.best)
    scores = {c.name: c.score for c in label.candidates}
    job = label.job
    for n, p in enumerate(label.prompts):
        yield {
            "id": f"{job.key}#{n}",
            "messages": [{"role": "system", "content": p.system},
                         {"role": "user", "content": p.user}],
            "reply": reply_for(item, p.user),
            "label": item.name,
            "candidates": scores,
            "provenance": {"suite": job.suite, "scenario_type": job.scenario_type,
                           "seed": job.seed, "index": job.index, "mode": job.mode,
                           "step": p.step, "token": label.token, "commit": commit,
                           "menu": MENU_VERSION},
        }


def _scenario_record(label: ScenarioLabel) -> dict[str, Any]:
    return {"key": label.job.key, "job": asdict(label.job), "token": label.token,
            "best": label.best, "queries": len(label.prompts), "menu": MENU_VERSION,
            "candidates": [asdict(c) for c in label.candidates]}


def load_scenarios(out: str | Path) -> list[dict[str, Any]]:
    """The per-scenario records of dataset ``out`` (empty if none yet).

    Raises:
        DatasetError: A line is not valid JSON (named by line number).
    """
    return list(_read_jsonl(scenarios_path(out)))


def load_rows(path: str | Path) -> list[dict[str, Any]]:
    """The training rows of dataset ``path``.

    Raises:
        DatasetError: Missing file, invalid JSON or a row without messages and reply.
    """
    rows = list(_read_jsonl(Path(path), missing_ok=False))
    for n, row in enumerate(rows, 1):
        msgs = row.get("messages") if isinstance(row, dict) else None
        if not (isinstance(msgs, list) and len(msgs) == 2 and isinstance(row.get("reply"), str)
                and all(isinstance(m, dict) and isinstance(m.get("content"), str)
                        for m in msgs)):
            raise DatasetError(f"{path}: row {n} needs two messages and a reply")
    return rows


def without_ties(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` less those of scenarios where every menu item scored the same, below 1.

    There nothing the menu offers changed the outcome, so the label is ``keep`` by the tie
    rule: such rows teach "change nothing" in scenes (a blocked lane that no item passes) where
    it was not the better answer. Ties at 1 stay: there ``keep`` is as good as anything.
    """
    out = []
    for row in rows:
        scores = [float(v) for v in (row.get("candidates") or {}).values()]
        tied = len(scores) > 1 and max(scores) - min(scores) <= TIE_TOLERANCE
        if not (tied and max(scores) < 1.0):
            out.append(row)
    return out


def _read_jsonl(path: Path, missing_ok: bool = True) -> list[Any]:
    if not path.exists() and not missing_ok:
        raise DatasetError(f"dataset not found: {path}")
    try:
        return read_jsonl(path, strict=True)  # the torn last line of a killed build is skipped
    except ValueError as exc:
        raise DatasetError(str(exc)) from None


def build_dataset(out: str | Path, jobs: Sequence[LabelJob], workers: int = 1,
                  progress: Callable[[ScenarioLabel, int, int], None] | None = None,
                  min_gain: float = MIN_GAIN, ties: str = "keep") -> dict[str, int]:
    """Label ``jobs`` (skipping those already in ``out``) and append their rows (``min_gain``
    and ``ties``: see :data:`~llm_assist.distill.label.MIN_GAIN` and
    :data:`~llm_assist.distill.label.TIE_RULES`).

    Returns:
        Counts: ``scenarios`` labelled now, ``skipped`` (already done), ``rows`` written now.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {rec.get("key") for rec in load_scenarios(out)}
    todo = [j for j in jobs if j.key not in done]
    commit = git_commit()
    counts = {"scenarios": 0, "skipped": len(jobs) - len(todo), "rows": 0}
    out.touch()
    labels: Iterable[ScenarioLabel]
    pool = ProcessPoolExecutor(workers) if workers > 1 and len(todo) > 1 else None
    try:
        label = functools.partial(label_scenario, min_gain=min_gain, ties=ties)
        labels = pool.map(label, todo) if pool else map(label, todo)
        for done_label in labels:
            # Rows first, then the scenario record: a scenario counts as done only once its
            # rows are on disk (a kill in between relabels it; duplicate rows are dropped by id
            # when loading for training).
            for row in _rows(done_label, commit):
                append_jsonl(out, row)
                counts["rows"] += 1
            append_jsonl(scenarios_path(out), _scenario_record(done_label))
            counts["scenarios"] += 1
            if progress is not None:
                progress(done_label, counts["scenarios"], len(todo))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return counts


def to_openai(rows: Iterable[dict[str, Any]], out: str | Path) -> Path:
    """Write rows in OpenAI's chat fine-tuning format (system, user, assistant per line)."""
    records = [{"messages": [*row["messages"], {"role": "assistant", "content": row["reply"]}]}
               for row in rows]
    return write_jsonl(out, records)

