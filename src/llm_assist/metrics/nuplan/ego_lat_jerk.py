"""``ego_lat_jerk``: derivative of the smoothed lateral acceleration (reported, not scored)."""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_lat_jerk"
UNIT = "meters_per_second_cubed"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the lateral jerk."""
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.jerk("y"), None, None)


SPEC = registry.register(NAME, compute, "lateral jerk")
