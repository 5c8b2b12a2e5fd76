"""Time-series statistics as nuPlan computes them (nan-aware max / min / mean / P90).

nuPlan's P90 is ``np.nanpercentile(values, 90, method="closest_observation")`` under numpy
1.23.4. numpy 2.0.1 changed which of two candidate order statistics that method picks when the
virtual index falls exactly on an integer; :func:`percentile_closest_observation` implements both
rules explicitly so results do not depend on the installed numpy.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.metrics.config import PercentileRule
from llm_assist.metrics.result import Statistic, StatisticType

FloatArray = npt.NDArray[np.float64]


def percentile_closest_observation(
    values: npt.ArrayLike, q: float, rule: PercentileRule = PercentileRule.NUMPY_1_23
) -> float:
    """The ``q``-th percentile picked as one observed value (nan ignored; nan if none left).

    With ``n`` sorted values the virtual index is ``i = n*q/100 - 1.5`` (0-based); the result is
    element ``floor(i) + 1``, except when ``i`` is an integer, where numpy 1.23 takes element
    ``i`` itself if ``i`` is even and numpy 2 takes it if ``i`` is odd. Negative indices clip to 0.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = np.sort(v[~np.isnan(v)])
    n = len(v)
    if n == 0:
        return math.nan
    index = n * (q / 100.0) - 1 - 0.5
    previous = math.floor(index)
    gamma = index - previous
    parity = 0 if rule == PercentileRule.NUMPY_1_23 else 1
    pick = previous if (gamma == 0 and previous % 2 == parity) else previous + 1
    return float(v[min(max(pick, 0), n - 1)])


def series_statistics(
    metric_name: str, unit: str, values: npt.ArrayLike, rule: PercentileRule
) -> list[Statistic]:
    """MAX, MIN, MEAN and P90 of a series, named like nuPlan's (``max_<metric>`` ...)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError(f"{metric_name}: cannot compute statistics of an empty series")
    with np.errstate(all="ignore"):
        all_nan = bool(np.all(np.isnan(v)))
        vmax = math.nan if all_nan else float(np.nanmax(v))
        vmin = math.nan if all_nan else float(np.nanmin(v))
        vmean = math.nan if all_nan else float(np.nanmean(v))
    return [
        Statistic(f"max_{metric_name}", unit, StatisticType.MAX, vmax),
        Statistic(f"min_{metric_name}", unit, StatisticType.MIN, vmin),
        Statistic(f"avg_{metric_name}", unit, StatisticType.MEAN, vmean),
        Statistic(f"p90_{metric_name}", unit, StatisticType.P90,
                  percentile_closest_observation(v, 90, rule)),
    ]


def within_bound(values: FloatArray, lower: float | None, upper: float | None) -> bool | None:
    """Whether every value lies strictly inside (lower, upper); None when no bound is set.

    Reproduces nuPlan's truthiness test: a bound of 0.0 alone counts as "not set" (only when
    both are falsy is the check skipped; a single 0.0 bound next to a non-zero one is used).
    """
    if not lower and not upper:
        return None
    lo = -math.inf if lower is None else lower
    hi = math.inf if upper is None else upper
    return bool(np.all((values > lo) & (values < hi)))
