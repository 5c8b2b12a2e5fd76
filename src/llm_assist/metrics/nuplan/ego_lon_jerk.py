"""``ego_lon_jerk``: derivative of the smoothed longitudinal acceleration (low level).

Savitzky-Golay derivative (window 15, order 2) of ``ego_lon_acceleration``'s signal; bound
``|jerk_lon| < 4.13 m/s^3``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_lon_jerk"
UNIT = "meters_per_second_cubed"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the longitudinal jerk."""
    bound = ctx.config.comfort.max_abs_lon_jerk_mps3
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.jerk("x"), -bound, bound)


SPEC = registry.register(NAME, compute, "longitudinal jerk")
