"""``ego_progress_along_expert_route`` (weighted, weight 5): ego progress over expert progress.

The expert's centre positions give its route (``get_route``, simplified); each roadblock of that
route is paired with the baseline of the first lane the expert used in it. Ego and expert
progress along that chain of baselines are summed (``P_ego`` over the H history samples, ``P_exp``
over the N expert states) and

    ratio = 0                                   if P_ego < -2 m
          = min(1, max(P_ego, 2) / max(P_exp, 2))   otherwise (2 m = score_progress_threshold).

If the expert never touches a lane (e.g. a car park) the ratio is 1 and no progress is computed.
The score is the ratio; the time series is the ego's per-sample progress [m].
"""

from __future__ import annotations

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries
from llm_assist.metrics.route import (
    get_route,
    get_route_simplified,
    progress_along_route,
    roadblock_pairs,
)

NAME = "ego_progress_along_expert_route"


def compute(ctx: EvaluationContext) -> MetricResult:
    """Progress totals, their ratio (the score) and the per-sample ego progress."""
    expert_route = get_route_simplified(get_route(ctx.queries, ctx.expert.center[:, :2]))
    ratio_unit = StatisticType.RATIO.unit
    if not expert_route:
        stats: tuple[Statistic, ...] = (
            Statistic("expert_total_progress_along_route", "meters", StatisticType.VALUE, 0.0),
            Statistic("ego_expert_progress_along_route_ratio", ratio_unit, StatisticType.RATIO,
                      1.0),
        )
        return MetricResult(NAME, "Planning", 1.0, None, stats)
    pairs = roadblock_pairs(ctx.queries, expert_route)
    ego_progress = progress_along_route(pairs, ctx.ego.center[:, :2])
    expert_progress = progress_along_route(pairs, ctx.expert.center[:, :2])
    ego_total = float(np.sum(ego_progress))
    expert_total = float(np.sum(expert_progress))
    floor = ctx.config.progress_threshold_m
    if ego_total < -floor:
        ratio = 0.0
    else:
        ratio = min(1.0, max(ego_total, floor) / max(expert_total, floor))
    stats = (
        Statistic("expert_total_progress_along_route", "meters", StatisticType.VALUE, expert_total),
        Statistic("ego_total_progress_along_route", "meters", StatisticType.VALUE, ego_total),
        Statistic("ego_expert_progress_along_route_ratio", ratio_unit, StatisticType.RATIO, ratio),
    )
    series = TimeSeries("meters", np.asarray(ctx.time_us, dtype=np.int64),
                        np.asarray(ego_progress, dtype=np.float64))
    return MetricResult(NAME, "Planning", float(ratio), None, stats, series)


SPEC = registry.register(NAME, compute, "ego / expert progress along the expert's route")
