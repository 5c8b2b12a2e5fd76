"""Aggregation over scenarios: the overall score and per-scenario-type scores.

nuPlan's weighted-average aggregator gives each scenario type the mean of its scenario scores
and the final score as ``sum_t(type_score_t * n_t) / sum_t n_t`` -- the plain mean over all
scenarios (not a mean of per-type means). Metric columns are reported here as means over the
scenarios where the metric has a score (the devkit's parquet sums them at the type level; the
mean is what papers print).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from llm_assist.metrics.evaluate import ScenarioEvaluation


@dataclass(frozen=True, slots=True)
class GroupSummary:
    """Means over a group of scenarios.

    Attributes:
        num_scenarios: Scenarios in the group.
        score: Mean scenario score.
        metric_scores: Per metric, the mean of its score over the scenarios that have one
            (nan if none has).
    """

    num_scenarios: int
    score: float
    metric_scores: Mapping[str, float]


@dataclass(frozen=True, slots=True)
class Aggregate:
    """Overall and per-type summaries of a set of evaluations.

    Attributes:
        overall: All scenarios.
        per_type: By scenario type, sorted by type name.
        metric_names: Scored metrics in column order.
    """

    overall: GroupSummary
    per_type: Mapping[str, GroupSummary]
    metric_names: tuple[str, ...]


def _summary(evals: Sequence[ScenarioEvaluation], names: Sequence[str]) -> GroupSummary:
    n = len(evals)
    score = sum(e.score for e in evals) / n if n else math.nan
    means: dict[str, float] = {}
    for name in names:
        values = [s for e in evals if (s := e.metric_score(name)) is not None]
        means[name] = sum(values) / len(values) if values else math.nan
    return GroupSummary(n, score, MappingProxyType(means))


def aggregate(evaluations: Iterable[ScenarioEvaluation]) -> Aggregate:
    """Summarise evaluations (one per scenario; duplicates of a token raise ValueError)."""
    evals = list(evaluations)
    seen: set[tuple[str, str]] = set()
    for e in evals:
        key = (e.scenario_token, e.planner_name)
        if key in seen:
            raise ValueError(f"scenario {e.scenario_token!r} of planner {e.planner_name!r} "
                             "appears twice")
        seen.add(key)
    names: list[str] = []
    for e in evals:
        for name, res in e.metrics.items():
            if res.score is not None and name not in names:
                names.append(name)
    by_type: dict[str, list[ScenarioEvaluation]] = {}
    for e in evals:
        by_type.setdefault(e.scenario_type, []).append(e)
    per_type = {t: _summary(by_type[t], names) for t in sorted(by_type)}
    return Aggregate(_summary(evals, names), MappingProxyType(per_type), tuple(names))
