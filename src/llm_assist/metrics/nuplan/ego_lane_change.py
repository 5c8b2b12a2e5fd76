"""``ego_lane_change``: lane changes of the ego footprint (low level, not scored).

Its intermediates feed the scored metrics: the lanes under the ego centre per sample
(``ego_driven_route``), the lanes of each corner and the samples where the four corners share a
lane or sit in connected lanes (``timestamps_in_common_or_connected_route_objs``; see
:mod:`llm_assist.metrics.route`). A lane change starts when the corners stop sharing a lane and
ends when they share one again; it fails if it ends in the initial lane (or a successor), off
the lanes, or not at all. Statistics: count, max and mean duration [s], failure ratio and whether
that ratio is at most 0.3.
"""

from __future__ import annotations

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType

NAME = "ego_lane_change"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Lane-change statistics."""
    changes = ctx.lane_changes
    count = Statistic(f"number_of_{NAME}", StatisticType.COUNT.unit, StatisticType.COUNT,
                      len(changes))
    if not changes:
        stats: tuple[Statistic, ...] = (count, Statistic(f"{NAME}_fail_rate_below_threshold", StatisticType.BOOLEAN.unit,
                                  StatisticType.BOOLEAN, True))
    else:
        durations = [c.duration_us * 1e-6 for c in changes]
        failed = sum(1 for c in changes if not c.success) / len(changes)
        stats = (
            count,
            Statistic(f"max_{NAME}_duration", "seconds", StatisticType.MAX, float(np.max(durations))),
            Statistic(f"avg_{NAME}_duration", "seconds", StatisticType.MEAN,
                      float(np.mean(durations))),
            Statistic(f"ratio_of_failed_{NAME}", StatisticType.RATIO.unit, StatisticType.RATIO,
                      failed),
            Statistic(f"{NAME}_fail_rate_below_threshold", StatisticType.BOOLEAN.unit,
                      StatisticType.BOOLEAN, ctx.config.max_lane_change_fail_rate >= failed),
        )
    return MetricResult(NAME, "Planning", None, None, stats)


SPEC = registry.register(NAME, compute, "lane changes of the ego footprint")
