"""Statistics rules (P90 under numpy 1.23 vs 2), Savitzky-Golay filters and unwrapping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter as scipy_savgol

from llm_assist.metrics.config import PercentileRule
from llm_assist.metrics.kinematics import phase_unwrap, savgol_filter
from llm_assist.metrics.statistics import (
    percentile_closest_observation,
    series_statistics,
    within_bound,
)


def test_p90_numpy2_rule_matches_installed_numpy() -> None:
    if tuple(int(x) for x in np.__version__.split(".")[:2]) < (2, 1):
        pytest.skip("needs numpy >= 2.1 for the native comparison")
    rng = np.random.default_rng(3)
    for n in range(1, 200):
        v = rng.normal(size=n)
        native = np.nanpercentile(v, 90, method="closest_observation")
        assert percentile_closest_observation(v, 90, PercentileRule.NUMPY_2) == native, n


def test_p90_numpy_1_23_rule_differs_on_ties() -> None:
    """n = 5: virtual index 3.0 (odd): numpy 1.23 takes element 4, numpy 2 element 3."""
    v = [-1.14, -0.26, 0.61, 1.49, 2.37]
    assert percentile_closest_observation(v, 90) == 2.37
    assert percentile_closest_observation(v, 90, PercentileRule.NUMPY_2) == 1.49
    # n = 149 (a nuPlan history): no tie, both rules agree
    w = np.arange(149.0)
    assert percentile_closest_observation(w, 90) == percentile_closest_observation(
        w, 90, PercentileRule.NUMPY_2) == 133.0


def test_percentile_ignores_nan_and_handles_empty() -> None:
    assert percentile_closest_observation([np.nan, 1.0, 2.0], 90) == 2.0
    assert np.isnan(percentile_closest_observation([np.nan], 90))


def test_series_statistics_names_and_values() -> None:
    stats = series_statistics("ego_x", "m", [1.0, np.nan, 3.0], PercentileRule.NUMPY_1_23)
    assert [(s.name, s.value) for s in stats] == [
        ("max_ego_x", 3.0), ("min_ego_x", 1.0), ("avg_ego_x", 2.0), ("p90_ego_x", 3.0)]
    with pytest.raises(ValueError, match="empty"):
        series_statistics("ego_x", "m", [], PercentileRule.NUMPY_1_23)


def test_within_bound_is_strict_and_zero_means_unset() -> None:
    v = np.array([0.0, 1.0, 2.0])
    assert within_bound(v, -1.0, 2.0) is False  # strict at 2.0
    assert within_bound(v, -1.0, 2.5) is True
    assert within_bound(v, None, None) is None
    assert within_bound(v, 0.0, 0.0) is None  # nuPlan's truthiness test


@pytest.mark.parametrize(("window", "order", "deriv"),
                         [(8, 2, 0), (15, 2, 1), (5, 2, 1), (5, 3, 2), (12, 2, 1), (7, 3, 0)])
@pytest.mark.parametrize("n", [8, 12, 20, 149])
def test_savgol_matches_scipy(window: int, order: int, deriv: int, n: int) -> None:
    """Our filter reproduces scipy's mode="interp", including even windows (scipy >= 1.8)."""
    w = min(window, n)
    x = np.random.default_rng(n).normal(size=n).cumsum()
    ours = savgol_filter(x, w, order, deriv=deriv, delta=0.1)
    ref = scipy_savgol(x, w, order, deriv=deriv, delta=0.1)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))


def test_savgol_even_window_is_half_sample_late() -> None:
    x = np.arange(20.0) ** 2
    y = savgol_filter(x, 8, 2)
    assert y[4] == pytest.approx(4.5**2)  # interior: window 1..8 evaluated at 4.5
    assert y[0] == pytest.approx(0.0, abs=1e-9)  # edges: own positions


def test_savgol_rejects_bad_windows() -> None:
    with pytest.raises(ValueError):
        savgol_filter(np.zeros(4), 5, 2)
    with pytest.raises(ValueError):
        savgol_filter(np.zeros(10), 3, 3)


def test_phase_unwrap() -> None:
    h = np.array([3.0, -3.0, -2.9, 3.1])
    u = phase_unwrap(h)
    assert np.all(np.abs(np.diff(u)) <= np.pi)
    np.testing.assert_allclose(np.mod(u - h, 2 * np.pi) % (2 * np.pi), 0.0, atol=1e-12)
