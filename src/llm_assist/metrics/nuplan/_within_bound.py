"""Shared shape of nuPlan's low-level "within bound" metrics (``WithinBoundMetricBase``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries
from llm_assist.metrics.statistics import series_statistics, within_bound

DYNAMICS = "Dynamics"


def within_bound_result(ctx: EvaluationContext, name: str, unit: str, values: npt.ArrayLike,
                        lower: float | None, upper: float | None) -> MetricResult:
    """MAX / MIN / MEAN / P90 of a per-sample signal, plus ``abs_<name>_within_bounds`` when a
    bound is set; no score of its own."""
    v = np.asarray(values, dtype=np.float64)
    stats = series_statistics(name, unit, v, ctx.config.p90_rule)
    status = within_bound(v, lower, upper)
    if status is not None:
        stats.append(Statistic(f"abs_{name}_within_bounds", StatisticType.BOOLEAN.unit,
                               StatisticType.BOOLEAN, status))
    return MetricResult(name, DYNAMICS, None, None, tuple(stats),
                        TimeSeries(unit, np.asarray(ctx.time_us, dtype=np.int64), v))


def within_bound_status(result: MetricResult) -> bool:
    """The ``abs_<name>_within_bounds`` flag of a within-bound result (True if unbounded)."""
    for stat in result.statistics:
        if stat.type == StatisticType.BOOLEAN:
            return bool(stat.value)
    return True
