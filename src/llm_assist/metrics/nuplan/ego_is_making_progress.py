"""``ego_is_making_progress`` (multiplier): the progress ratio is at least 0.2."""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType

NAME = "ego_is_making_progress"


def compute(ctx: EvaluationContext) -> MetricResult:
    """1 if ``ego_progress_along_expert_route``'s ratio >= 0.2, else 0."""
    ratio = ctx.result("ego_progress_along_expert_route").statistics[-1].value
    ok = bool(ratio >= ctx.config.min_progress_ratio)
    stat = Statistic(NAME, StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN, ok)
    return MetricResult(NAME, "Planning", float(ok), "bool", (stat,))


SPEC = registry.register(NAME, compute, "progress ratio >= 0.2")
