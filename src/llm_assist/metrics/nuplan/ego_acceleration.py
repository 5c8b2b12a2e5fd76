"""``ego_acceleration``: smoothed rear-axle acceleration magnitude (reported, not in the score).

Savitzky-Golay smoothing, window 8, order 2; no bound.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_acceleration"
UNIT = "meters_per_second_squared"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the acceleration magnitude."""
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.smoothed_acceleration("magnitude"),
                               None, None)


SPEC = registry.register(NAME, compute, "smoothed acceleration magnitude")
