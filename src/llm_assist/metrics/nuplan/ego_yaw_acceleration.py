"""``ego_yaw_acceleration``: second derivative of the unwrapped heading (low level).

Savitzky-Golay second derivative, order 3, effective window 5 (nuPlan's ``window_length=15``
never reaches the filter); bound ``|alpha| < 1.93 rad/s^2``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_yaw_acceleration"
UNIT = "radians_per_second_squared"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the yaw acceleration."""
    bound = ctx.config.comfort.max_abs_yaw_accel_radps2
    values = ctx.ego.yaw_derivative(2, ctx.config.yaw_window_length)
    return within_bound_result(ctx, NAME, UNIT, values, -bound, bound)


SPEC = registry.register(NAME, compute, "yaw acceleration")
