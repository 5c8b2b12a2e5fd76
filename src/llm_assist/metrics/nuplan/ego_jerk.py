"""``ego_jerk``: time derivative of the smoothed acceleration *magnitude* (low level).

Not the norm of a jerk vector: nuPlan differentiates ``|a|`` (rear axle), smoothed with a
Savitzky-Golay filter (window 8, order 2), with a second Savitzky-Golay filter (window 15,
order 2, first derivative); bound ``|jerk| < 8.37 m/s^3``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_jerk"
UNIT = "meters_per_second_cubed"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the jerk magnitude signal."""
    bound = ctx.config.comfort.max_abs_mag_jerk_mps3
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.jerk("magnitude"), -bound, bound)


SPEC = registry.register(NAME, compute, "d|a|/dt of the smoothed acceleration magnitude")
