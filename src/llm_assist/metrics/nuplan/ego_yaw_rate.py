"""``ego_yaw_rate``: first derivative of the unwrapped heading (low level).

Savitzky-Golay first derivative, order 2, effective window 5; bound ``|omega| < 0.95 rad/s``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_yaw_rate"
UNIT = "radians_per_second"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the yaw rate."""
    bound = ctx.config.comfort.max_abs_yaw_rate_radps
    values = ctx.ego.yaw_derivative(1, ctx.config.yaw_window_length)
    return within_bound_result(ctx, NAME, UNIT, values, -bound, bound)


SPEC = registry.register(NAME, compute, "yaw rate")
