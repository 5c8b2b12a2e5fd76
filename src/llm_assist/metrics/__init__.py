"""nuPlan closed-loop metrics, scenario score, aggregation and result tables.

Entry point: :func:`evaluate_history` (one run -> :class:`ScenarioEvaluation`);
:func:`aggregate` (many runs -> overall and per-type scores); :mod:`.tables` formats them as in
the paper. Formulas, thresholds and the reference's quirks: ``docs/metrics.md``.
"""

from __future__ import annotations

from llm_assist.metrics.aggregate import Aggregate, aggregate
from llm_assist.metrics.config import (
    CLOSED_LOOP,
    PRESETS,
    ComfortBounds,
    MetricsConfig,
    PercentileRule,
)
from llm_assist.metrics.context import EvaluationContext, EvaluationError
from llm_assist.metrics.evaluate import EvaluationInternals, ScenarioEvaluation, evaluate_history
from llm_assist.metrics.nuplan import CLOSED_LOOP_METRICS
from llm_assist.metrics.registry import MetricSpec, register
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries
from llm_assist.metrics.score import ScoreParts, scenario_score

__all__ = [
    "CLOSED_LOOP",
    "CLOSED_LOOP_METRICS",
    "PRESETS",
    "Aggregate",
    "ComfortBounds",
    "EvaluationContext",
    "EvaluationError",
    "EvaluationInternals",
    "MetricResult",
    "MetricSpec",
    "MetricsConfig",
    "PercentileRule",
    "ScenarioEvaluation",
    "ScoreParts",
    "Statistic",
    "StatisticType",
    "TimeSeries",
    "aggregate",
    "evaluate_history",
    "register",
    "scenario_score",
]
