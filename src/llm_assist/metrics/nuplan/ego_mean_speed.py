"""``ego_mean_speed``: mean rear-axle speed over the history (reported, not scored)."""

from __future__ import annotations

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType

NAME = "ego_mean_speed"
UNIT = "meters_per_second"


def compute(ctx: EvaluationContext) -> MetricResult:
    """The mean speed [m/s]."""
    value = float(np.mean(ctx.ego.speed))
    stat = Statistic(f"{NAME}_value", UNIT, StatisticType.VALUE, value)
    return MetricResult(NAME, "Dynamics", None, None, (stat,))


SPEC = registry.register(NAME, compute, "mean speed")
