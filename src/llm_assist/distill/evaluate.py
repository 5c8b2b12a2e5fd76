"""The distillation benchmark: PDM-Closed, the best fixed set, search-assist, PAR with the base
and the taught model, and the menu oracle, on scenarios the training never saw.

Every method runs the same scenarios (built-in, seeds >= 100) in the same modes; the oracle is
:func:`~llm_assist.distill.label.label_scenario`'s best candidate (the upper bound of the menu).
Records are JSONL (one per method, scenario and mode) so a run resumes; :func:`summary` turns
them into per-group tables with paired differences to PDM-Closed and bootstrap intervals.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from llm_assist.core.jsonio import append_jsonl, read_jsonl
from llm_assist.distill.label import LabelJob, label_scenario
from llm_assist.distill.menu import menu_item
from llm_assist.planners.pdm.config import WIDE_OFFSETS
from llm_assist.planners.reports import parse_step_report

__all__ = ["FIXED_SETS", "METHODS", "evaluate_method", "run_benchmark", "summary"]

FIXED_SETS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "wide_offsets": {"lateral_offsets": list(WIDE_OFFSETS.params.lateral_offsets)},
    **{name: {k: list(v) if isinstance(v, tuple) else v
              for k, v in menu_item(name).values.items()}
       for name in ("both_sides", "slow", "cautious", "assertive")},
})
"""Fixed PDM-Closed parameter sets (in force on every step, no LLM): the candidates for "the
best fixed set", chosen on training seeds: the PDM preset ``wide_offsets`` and the menu's
two-sided and longitudinal items (a one-sided offset set cannot be right everywhere)."""


def _pdm(params: Mapping[str, Any] | None = None, n_threads: int | None = None) -> Any:
    from llm_assist.planners.pdm.factory import make_pdm_closed

    return make_pdm_closed(params=dict(params) if params else None)


def _search(n_threads: int | None = None) -> Any:
    from llm_assist.planners.assist.factory import make_search

    return make_search("embedded")


def _par(llm: str, pdm_preset: str = "faithful") -> Callable[..., Any]:
    def make(n_threads: int | None = None) -> Any:
        from llm_assist.llm.config import PRESETS
        from llm_assist.planners.assist.factory import make_par

        cfg = PRESETS[llm] if n_threads is None else PRESETS[llm].replace(n_threads=n_threads)
        return make_par(cfg, preset="embedded", pdm_preset=pdm_preset)

    return make


METHODS: Mapping[str, Callable[..., Any]] = MappingProxyType({
    "pdm_closed": _pdm,
    "search_assist": _search,
    "par_base": _par("embedded-base"),
    "par_taught": _par("embedded"),
    # PAR with the taught model over the best fixed set (the wide offsets pass the blocked lanes,
    # the model is asked where they do not help: bends, people at the roadside).
    "par_taught_fixed": _par("embedded", pdm_preset=WIDE_OFFSETS.name),
})
"""Planner factories by method name (``fixed:NAME`` adds a :data:`FIXED_SETS` entry); each takes
``n_threads``, the in-process model's CPU threads (None: its preset's)."""


def _make(method: str, n_threads: int | None = None) -> Any:
    if method.startswith("fixed:"):
        return _pdm(FIXED_SETS[method.removeprefix("fixed:")])
    return METHODS[method](n_threads=n_threads)


def _llm_stats(reports: Sequence[Any]) -> dict[str, Any]:
    calls = chosen = queries = parsed = non_empty = held = 0
    latency: list[float] = []
    for r in reports:
        if not isinstance(r, Mapping):
            continue
        held += r.get("chosen_source") == "held"
        step = parse_step_report(r)
        if step.call is None:  # held steps are "llm_called" without a request
            continue
        calls += 1
        chosen += r.get("chosen_source") == "llm"
        for q in step.requests:
            queries += 1
            parsed += q.ok
            non_empty += bool(q.ok and q.params)
            if q.latency_s is not None:
                latency.append(q.latency_s)
    return {"calls": calls, "chosen": chosen, "queries": queries, "parsed": parsed,
            "non_empty": non_empty, "held_steps": held, "latency_s": latency}


def evaluate_method(method: str, job: LabelJob, n_threads: int | None = None) -> dict[str, Any]:
    """One method on one scenario: score, metrics, LLM statistics, CPU time (``n_threads``: the
    in-process model's CPU threads, None: its preset's)."""
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.simulator import run_simulation

    t0, w0 = time.process_time(), time.perf_counter()
    if method == "oracle":
        label = label_scenario(job)
        best = next(c for c in label.candidates if c.name == label.best)
        return {"method": method, "key": job.key, "type": job.scenario_type,
                "suite": job.suite, "seed": job.seed, "mode": job.mode, "score": best.score,
                "label": label.best, "cpu_s": time.process_time() - t0,
                "wall_s": time.perf_counter() - w0}
    scenario = generate_scenario(job.scenario_type, index=job.index, seed=job.seed,
                                 suite=job.suite)
    result = run_simulation(scenario, _make(method, n_threads), mode=job.mode)
    ev = evaluate_history(result.history, scenario)
    return {"method": method, "key": job.key, "type": job.scenario_type, "suite": job.suite,
            "seed": job.seed, "mode": job.mode, "score": float(ev.score),
            "llm": _llm_stats(result.history.planner_reports),
            "cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0}


def _evaluate_pair(pair: tuple[str, LabelJob, int | None]) -> dict[str, Any]:
    return evaluate_method(*pair)


def worker_threads(workers: int) -> int | None:
    """The in-process model's CPU threads in each of ``workers`` processes (None: one process,
    the preset's own)."""
    return max(1, (os.cpu_count() or 1) // workers) if workers > 1 else None


def run_benchmark(out: str | Path, methods: Sequence[str], jobs: Sequence[LabelJob],
                  progress: Callable[[dict[str, Any]], None] | None = None,
                  workers: int = 1) -> list[dict[str, Any]]:
    """Run every method on every job (skipping records already in ``out``); all records.

    With ``workers > 1`` the pairs run in that many processes, each loading its own LLM with
    the cores shared out between them (llama.cpp's threads spin while they wait: two processes
    with two threads each on two cores took over 30 s for a scenario's first query, past the
    embedded preset's timeout, and 3-6 s for cached ones instead of ~2 s).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    records = read_jsonl(out)
    done = {(r["method"], r["key"]) for r in records}
    threads = worker_threads(workers)
    todo = [(m, j, threads) for j in jobs for m in methods if (m, j.key) not in done]
    pool = ProcessPoolExecutor(workers) if workers > 1 and len(todo) > 1 else None
    try:
        results = pool.map(_evaluate_pair, todo) if pool else map(_evaluate_pair, todo)
        for rec in results:
            append_jsonl(out, rec)
            records.append(rec)
            if progress is not None:
                progress(rec)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return records


def summary(records: Iterable[Mapping[str, Any]], methods: Sequence[str],
            groups: Mapping[str, Callable[[Mapping[str, Any]], bool]],
            baseline: str = "pdm_closed", n_boot: int = 2000) -> str:
    """A markdown table: per group and mode, each method's mean score (x100) with its paired
    difference to ``baseline`` and the 95 % bootstrap interval over scenarios; LLM columns."""
    from llm_assist.experiments.tables import bootstrap_mean_ci

    recs = list(records)
    lines = ["| group | mode | method | n | score | Δ vs PDM [95% CI] | LLM calls | LLM chosen | "
             "parsed | non-empty | latency p50 [s] |",
             "|---|---|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    for gname, pick in groups.items():
        for mode in ("nonreactive", "reactive"):
            sel = [r for r in recs if r["mode"] == mode and pick(r)]
            base = {r["key"]: r["score"] for r in sel if r["method"] == baseline}
            if not base:
                continue
            for m in methods:
                mine = {r["key"]: r for r in sel if r["method"] == m}
                keys = sorted(set(mine) & set(base))
                if not keys:
                    continue
                scores = np.array([mine[k]["score"] for k in keys])
                diff = scores - np.array([base[k] for k in keys])
                d, lo, hi = bootstrap_mean_ci(diff, n_boot=n_boot)
                ci = "" if lo is None or hi is None else f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
                llm = [mine[k].get("llm") or {} for k in keys]
                queries = sum(x.get("queries", 0) for x in llm)  # one per call (embedded)
                lat = [v for x in llm for v in x.get("latency_s", [])]

                def share(n: int, of: int) -> str:
                    return f"{100 * n / of:.0f}%" if of else "-"

                lines.append(
                    f"| {gname} | {mode} | {m} | {len(keys)} | {100 * scores.mean():.1f} | "
                    f"{'' if m == baseline else f'{100 * d:+.1f}{ci}'} | "
                    f"{queries if queries else '-'} | "
                    f"{share(sum(x.get('chosen', 0) for x in llm), queries)} | "
                    f"{share(sum(x.get('parsed', 0) for x in llm), queries)} | "
                    f"{share(sum(x.get('non_empty', 0) for x in llm), queries)} | "
                    f"{f'{np.median(lat):.2f}' if lat else '-'} |")
    return "\n".join(lines)
