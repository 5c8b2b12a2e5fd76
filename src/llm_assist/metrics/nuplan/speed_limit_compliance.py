"""``speed_limit_compliance`` (weighted, weight 4): overspeed integrated over time.

Per sample, with the lanes under the ego centre (``ego_driven_route``): no lane -> no
violation; a lane -> its speed limit; lane connectors -> the largest limit among their incoming
and outgoing lanes. A missing (None / NaN) or zero limit anywhere in that set -> no violation.
Overspeed ``o_k = max(0, v_k - limit)`` (rear-axle speed). Score 1 without violations, else

    max(0, 1 - sum(o_k) * mean_dt / (max(2.23 m/s, 1e-3) * T)),   T = t_last - t_first [s].

Violation windows (consecutive overspeed samples) are reported as count, max / min of the
per-window maxima and the duration-weighted mean of the per-window means.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

from llm_assist.metrics import registry
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType, TimeSeries

NAME = "speed_limit_compliance"
UNIT = "meters_per_second"


def _limit(ctx: EvaluationContext, entry: tuple[str, ...]) -> float | None:
    """The applicable speed limit, or None where nuPlan skips the sample."""
    q = ctx.queries
    if not q.is_connector(entry[0]):
        limits = [q.lane(entry[0]).speed_limit_mps]
    else:
        limits = [q.lane(e).speed_limit_mps for c in entry
                  for e in (*q.lane(c).outgoing, *q.lane(c).incoming)]
    clean = [None if (v is None or math.isnan(v)) else v for v in limits]
    if not all(clean):  # None or 0 anywhere (an empty list passes, as in nuPlan, and fails max)
        return None
    return max(v for v in clean if v is not None) if clean else None


def overspeed(ctx: EvaluationContext) -> np.ndarray:
    """``(H,)`` overspeed per sample [m/s] (0 where compliant or not applicable)."""
    out = np.zeros(ctx.history.num_samples)
    for k, entry in enumerate(ctx.ego_driven_route):
        if not entry:
            continue
        limit = _limit(ctx, entry)
        if limit is None:
            continue
        excess = float(ctx.ego.speed[k]) - limit
        if excess > 0:
            out[k] = excess
    return out


def _violation_windows(time_us: np.ndarray, depth: np.ndarray) -> list[tuple[int, float, float]]:
    """(duration_us, max depth, mean depth) of each run of violating samples."""
    windows: list[tuple[int, float, float]] = []
    start: int | None = None
    depths: list[float] = []
    for k, d in enumerate(depth):
        if d > 0:
            if start is None:
                start, depths = int(time_us[k]), []
            depths.append(float(d))
        elif start is not None:
            windows.append((int(time_us[k]) - start, max(depths), statistics.mean(depths)))
            start = None
    if start is not None:
        windows.append((int(time_us[-1]) - start, max(depths), statistics.mean(depths)))
    return windows


def compute(ctx: EvaluationContext) -> MetricResult:
    """Violation statistics, the score and the overspeed series."""
    t = np.asarray(ctx.time_us, dtype=np.int64)
    depth = overspeed(ctx)
    windows = _violation_windows(t, depth)
    flag_unit = StatisticType.BOOLEAN.unit
    if not windows:
        stats: tuple[Statistic, ...] = (
            Statistic(NAME, flag_unit, StatisticType.BOOLEAN, True),)
        score = 1.0
    else:
        durations = [w[0] for w in windows]
        total = sum(durations)
        mean = (float(np.sum([w[2] * w[0] for w in windows]) / total) if total
                else math.nan)
        stats = (
            Statistic(f"number_of_violations_of_{NAME}", StatisticType.COUNT.unit,
                      StatisticType.COUNT, len(windows)),
            Statistic(f"max_violation_of_{NAME}", UNIT, StatisticType.MAX, max(w[1] for w in windows)),
            Statistic(f"min_violation_of_{NAME}", UNIT, StatisticType.MIN, min(w[1] for w in windows)),
            Statistic(f"mean_violation_of_{NAME}", UNIT, StatisticType.MEAN, mean),
            Statistic(NAME, flag_unit, StatisticType.BOOLEAN, False),
        )
        score = _score(t, depth, ctx.config.max_overspeed_mps)
    series = TimeSeries(f"over_speeding[{UNIT}]", t, depth)
    return MetricResult(NAME, "Violations", score, "float", stats, series)


def _score(t: np.ndarray, depth: np.ndarray, max_overspeed_mps: float) -> float:
    dt_s = float(np.mean(np.diff(t))) * 1e-6
    duration_s = (int(t[-1]) - int(t[0])) * 1e-6
    if duration_s <= 0:
        return 1.0
    loss = float(np.sum(depth)) * dt_s / (max(max_overspeed_mps, 1e-3) * duration_s)
    return float(max(0.0, 1.0 - loss))


SPEC = registry.register(NAME, compute, "overspeed integrated over the run")
