"""``drivable_area_compliance`` (multiplier): no footprint corner far outside the drivable area.

A corner (FL, RL, RR, FR) is *outside* when it lies in no lane / lane connector (its corner route
entry is empty) and strictly inside no drivable-area polygon (road segments, intersections,
generic drivable areas, car parks). An outside corner is *far* unless it is within 0.3 m of the
polygons of the lanes under the ego centre at that sample, or within 0.3 m of the nearest
drivable-area polygon. Score 0 if any corner is far at any sample, else 1. Only the four corners
are tested. The additional, unscored ``corners_in_drivable_area`` series is 1 where no corner is
outside.
"""

from __future__ import annotations

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries
from llm_assist.world.map import Layer

NAME = "drivable_area_compliance"


def compute(ctx: EvaluationContext) -> MetricResult:
    """The compliance flag (score) and the per-sample ``corners_in_drivable_area`` series."""
    corners = ctx.ego.corners  # (H, 4, 2)
    h = len(corners)
    in_drivable = ctx.queries.in_layer(Layer.DRIVABLE_AREA, corners.reshape(-1, 2)).reshape(h, 4)
    on_lane = np.array([[bool(e) for e in entry] for entry in ctx.corners_route], dtype=bool)
    outside = ~on_lane & ~in_drivable
    threshold = ctx.config.drivable_max_violation_m
    far = False
    ks, cs = np.nonzero(outside)
    if len(ks):
        dist = ctx.scenario.map.distance_to_drivable_area(corners[ks, cs])
        for k, c, d in zip(ks, cs, dist, strict=True):
            center_objs = ctx.ego_driven_route[k]
            if center_objs and min(ctx.queries.distance(o, corners[k, c])
                                   for o in center_objs) < threshold:
                continue
            if not np.isfinite(d) or d >= threshold:
                far = True
                break
    corners_ok = np.asarray(~outside.any(axis=1), dtype=np.float64)
    stat = Statistic(NAME, StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN, float(not far))
    extra = MetricResult(
        "corners_in_drivable_area", "Planning", None, None,
        (Statistic("corners_in_drivable_area", StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN,
                   float(np.all(corners_ok))),),
        TimeSeries("boolean", np.asarray(ctx.time_us, dtype=np.int64), corners_ok),
    )
    return MetricResult(NAME, "Planning", float(not far), "bool", (stat,), additional=(extra,))


SPEC = registry.register(NAME, compute, "no corner >= 0.3 m outside the drivable area")
