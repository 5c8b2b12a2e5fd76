"""nuplan-devkit's own metric golden scenes, to their 2-decimal precision.

The expected values are rounded to 2 decimals: statistics are compared as the devkit's own test
does (``np.isclose(expected, actual, atol=1e-2)``), time series exactly after rounding to 2
decimals.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from llm_assist.metrics import CLOSED_LOOP, ComfortBounds, EvaluationContext, MetricsConfig
from tests.metrics.golden import load_golden
from tests.support.paths import shared_data_dir

# (metric, bounds the devkit test used: README of nuplan_metric_fixtures)
CASES: dict[str, tuple[str, MetricsConfig]] = {
    "ego_acceleration": ("ego_acceleration", CLOSED_LOOP),
    "ego_jerk": ("ego_jerk", replace(CLOSED_LOOP, comfort=ComfortBounds(max_abs_mag_jerk_mps3=7.0))),
    "ego_lon_acceleration": ("ego_lon_acceleration", replace(
        CLOSED_LOOP, comfort=ComfortBounds(min_lon_accel_mps2=0.0, max_lon_accel_mps2=10.0))),
    "ego_lon_jerk": ("ego_lon_jerk", replace(CLOSED_LOOP, comfort=ComfortBounds(max_abs_lon_jerk_mps3=8.0))),
    "ego_lat_acceleration": ("ego_lat_acceleration", replace(
        CLOSED_LOOP, comfort=ComfortBounds(max_abs_lat_accel_mps2=10.0))),
    "ego_lat_jerk": ("ego_lat_jerk", CLOSED_LOOP),
    "ego_yaw_rate": ("ego_yaw_rate", replace(CLOSED_LOOP, comfort=ComfortBounds(max_abs_yaw_rate_radps=5.0))),
    "ego_yaw_acceleration": ("ego_yaw_acceleration", replace(
        CLOSED_LOOP, comfort=ComfortBounds(max_abs_yaw_accel_radps2=3.0))),
    "ego_mean_speed": ("ego_mean_speed", CLOSED_LOOP),
}


@pytest.mark.parametrize("fixture", sorted(CASES))
def test_golden_fixture(fixture: str) -> None:
    history, scenario, expected = load_golden(shared_data_dir("nuplan_metric_fixtures") / f"{fixture}.json")
    metric, config = CASES[fixture]
    result = EvaluationContext(history, scenario, config).result(metric)
    got = [(str(s.type), s.value) for s in result.statistics]
    assert [t for t, _ in got] == [t for t, _ in expected["statistics"]]
    for (kind, value), (_, want) in zip(got, expected["statistics"], strict=True):
        if kind == "BOOLEAN":
            assert value is want, kind
        else:
            assert np.isclose(want, float(value), atol=1e-2), (kind, value, want)
    series = expected.get("time_series") or {}
    if series:
        assert result.time_series is not None
        assert list(result.time_series.time_us) == series["time_stamps"]
        np.testing.assert_array_equal(np.round(result.time_series.values, 2), series["values"])
    else:
        assert result.time_series is None
