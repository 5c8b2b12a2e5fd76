"""``driving_direction_compliance`` (multiplier): no sustained driving against the lane direction.

Per sample, the progress ``p_k`` of the ego centre along the baseline of the first lane under it
(``ego_driven_route[k][0]``): 0 off the lanes; 0 on the first sample in a newly entered lane and
on the one after it; otherwise the change of the projection's arc length (0 when the projection is
exactly 0). Window sums ``W_k = sum(p_{k-n} .. p_k)`` with ``n = int(1 s / mean dt)`` (10 at
0.1 s; 9 if the mean spacing is even slightly above 0.1 s). With ``m = |min_k W_k|``: score 1 if
``m < 2 m``, 0.5 if ``m < 6 m``, else 0.
"""

from __future__ import annotations

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries

NAME = "driving_direction_compliance"


def progress_along_baselines(ctx: EvaluationContext) -> list[float]:
    """Per-sample progress ``p_k`` [m] along the driven lanes' baselines."""
    route = ctx.ego_driven_route
    projections = _projections(ctx)
    progress: list[float] = []
    prev_id = route[0][0] if route[0] else None
    prev_s: float | None = None
    for k, entry in enumerate(route):
        if not entry:
            progress.append(0.0)
            continue
        if prev_id and entry[0] == prev_id:
            s = projections[k]
            progress.append(s - prev_s if prev_s is not None and s else 0.0)
            prev_s = s
        else:
            prev_s = None
            progress.append(0.0)
            prev_id = entry[0]
    return progress


def _projections(ctx: EvaluationContext) -> dict[int, float]:
    """Arc length of each centre projected on its first route object's baseline (vectorised
    per lane)."""
    by_lane: dict[str, list[int]] = {}
    for k, entry in enumerate(ctx.ego_driven_route):
        if entry:
            by_lane.setdefault(entry[0], []).append(k)
    out: dict[int, float] = {}
    centers = ctx.ego.center[:, :2]
    for lane_id, idx in by_lane.items():
        s = ctx.queries.lane(lane_id).baseline.project(centers[idx])
        out.update(zip(idx, (float(v) for v in s), strict=True))
    return out


def compute(ctx: EvaluationContext) -> MetricResult:
    """Score, the worst 1-s backwards progress and the window-sum series."""
    cfg = ctx.config
    t = np.asarray(ctx.time_us, dtype=np.int64)
    n = int(cfg.direction_time_horizon_s * 1e6 / np.mean(np.diff(t)))
    p = progress_along_baselines(ctx)
    windows = [sum(p[max(0, k - n): k + 1]) for k in range(len(p))]
    worst = abs(min(windows))
    if worst < cfg.direction_compliance_m:
        score = 1.0
    elif worst < cfg.direction_violation_m:
        score = 0.5
    else:
        score = 0.0
    horizon = cfg.direction_time_horizon_s
    stats = (
        Statistic(f"{NAME}_score", "value", StatisticType.VALUE, score),
        Statistic(f"min_progress_along_driving_direction_in_{horizon}_second_interval", "meters",
                  StatisticType.MIN, float(-worst)),
    )
    series = TimeSeries(f"progress_along_driving_direction_in_last_{horizon}_seconds_[m]", t,
                        np.asarray(windows, dtype=np.float64))
    return MetricResult(NAME, "Planning", score, "bool", stats, series)


SPEC = registry.register(NAME, compute, "backwards travel along the lanes within 1 s")
