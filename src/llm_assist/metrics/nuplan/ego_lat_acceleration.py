"""``ego_lat_acceleration``: smoothed lateral centre acceleration (low level).

nuPlan's centre acceleration keeps the rear-axle lateral component unchanged, so in closed-loop
simulation (zero lateral rear-axle acceleration) only the logged first sample can be non-zero.
Savitzky-Golay smoothing, window 8, order 2; bound ``|a_lat| < 4.89 m/s^2``.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_result
from llm_assist.metrics.result import MetricResult

NAME = "ego_lat_acceleration"
UNIT = "meters_per_second_squared"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Statistics and time series of the lateral acceleration."""
    bound = ctx.config.comfort.max_abs_lat_accel_mps2
    return within_bound_result(ctx, NAME, UNIT, ctx.ego.smoothed_acceleration("y"), -bound, bound)


SPEC = registry.register(NAME, compute, "smoothed lateral centre acceleration")
