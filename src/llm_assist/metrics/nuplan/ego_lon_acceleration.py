"""``ego_lon_acceleration``: smoothed longitudinal centre acceleration (low level).

Centre acceleration = rear-axle ``a_x + 1.461 * (omega^2 + alpha)``; Savitzky-Golay smoothing,
window 8, order 2; bound ``-4.05 < a_lon < 2.40 m/s^2``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_lon_acceleration"
UNIT = "meters_per_second_squared"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the longitudinal acceleration."""
    c = ctx.config.comfort
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.smoothed_acceleration("x"),
                               c.min_lon_accel_mps2, c.max_lon_accel_mps2)


SPEC = registry.register(NAME, compute, "smoothed longitudinal centre acceleration")
