"""``ego_is_comfortable`` (weighted, weight 2): all six comfort signals within their bounds.

The signals are those of ``ego_lon_acceleration`` (-4.05 < a < 2.40 m/s^2),
``ego_lat_acceleration`` (|a| < 4.89 m/s^2), ``ego_yaw_rate`` (|omega| < 0.95 rad/s),
``ego_yaw_acceleration`` (|alpha| < 1.93 rad/s^2), ``ego_lon_jerk`` (|j| < 4.13 m/s^3) and
``ego_jerk`` (|d|a|/dt| < 8.37 m/s^3), every bound strict and at every sample.
"""

from __future__ import annotations

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.nuplan._within_bound import within_bound_status
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType

NAME = "ego_is_comfortable"
COMFORT_METRICS = ("ego_jerk", "ego_lat_acceleration", "ego_lon_acceleration", "ego_lon_jerk",
                   "ego_yaw_acceleration", "ego_yaw_rate")


def compute(ctx: EvaluationContext) -> MetricResult:
    """1 if every comfort signal is within bounds, else 0."""
    ok = all(within_bound_status(ctx.result(name)) for name in COMFORT_METRICS)
    stat = Statistic(NAME, StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN, ok)
    return MetricResult(NAME, "Violations", float(ok), "bool", (stat,))


SPEC = registry.register(NAME, compute, "all comfort signals within bounds")
