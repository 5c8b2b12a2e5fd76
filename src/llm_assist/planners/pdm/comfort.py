"""The scorer's comfort checks (reference ``scoring/pdm_comfort_metrics.py``): Savitzky-Golay
filtered accelerations, jerks and yaw rates of simulated states against bounds.

The filters are SciPy's (mode 'interp') as matrices, applied as BLAS products on the whole
batch of proposals.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.core.jit import compiled_enabled
from llm_assist.planners.pdm.config import ComfortBounds
from llm_assist.planners.pdm.kernels.comfort import rounded_within, unwrapped_headings

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["comfort_checks"]


@lru_cache(maxsize=32)
def _savgol_matrix(n: int, window: int, poly: int, deriv: int, delta: float) -> FloatArray:
    """The Savitzky-Golay filter (SciPy, mode 'interp') along ``n`` samples as a matrix."""
    from scipy.signal import savgol_filter

    m = np.asarray(savgol_filter(np.eye(n), window_length=min(window, n), polyorder=poly,
                                 deriv=deriv, delta=delta, axis=0), dtype=np.float64)
    m.setflags(write=False)
    return m


def _filt(y: FloatArray, window: int, poly: int, deriv: int = 0, delta: float = 1.0,
          out: FloatArray | None = None) -> FloatArray:
    """The filter along the last axis of ``y`` (a matrix product), into ``out`` if given."""
    m = _savgol_matrix(y.shape[-1], window, poly, deriv, delta)
    res: FloatArray = np.matmul(y, m.T, out=out)
    return res


def _rounded(x: FloatArray) -> FloatArray:
    """``np.round(x, 8)``, in place."""
    out: FloatArray = np.round(x, 8, out=x)
    return out


def _within(x: FloatArray, lo: float, hi: float) -> BoolArray:
    out: BoolArray = np.all((x > lo) & (x < hi), axis=-1)
    return out


@lru_cache(maxsize=32)
def _delta(n_t: int, dt: float) -> float:
    """The filters' sample spacing: the mean step of ``n_t`` times ``dt`` apart."""
    return float(np.diff(np.arange(n_t, dtype=np.float64) * dt).mean())


def comfort_checks(states: FloatArray, dt: float, bounds: ComfortBounds, *,
                   yaw_default_window: bool = True) -> BoolArray:
    """The six comfort checks ``(N, 6)`` of simulated states ``(N, T, 11)`` (reference ``scoring/pdm_comfort_metrics.py``).

    The filtered signals are written into two reused buffers (in-place rounding, products into
    ``out``: the same values as fresh arrays, without a page-faulting allocation per signal).
    On the compiled path the checks' rounding and bounds and the heading unwrap run in kernels
    (``kernels/comfort.py``), the filters' products in numpy as on the numpy path.
    """
    compiled = compiled_enabled()
    n_t = states.shape[1]
    delta = _delta(n_t, dt)
    ax = states[..., EgoIndex.ACCELERATION_X]
    ay = states[..., EgoIndex.ACCELERATION_Y]
    b = bounds
    out = np.empty((states.shape[0], 6), np.bool_)
    first, second = np.empty(ax.shape), np.empty(ax.shape)

    def check(col: int, x: FloatArray, lo: float, hi: float) -> None:
        """``out[:, col]``: every sample of ``x`` rounded to 8 decimals inside ``(lo, hi)``."""
        if compiled:
            rounded_within(x, lo, hi, out, col)
        else:
            out[:, col] = _within(_rounded(x), lo, hi)

    check(0, _filt(ax, n_t, 2, out=first), b.min_lon_accel_mps2, b.max_lon_accel_mps2)
    check(1, _filt(ay, n_t, 2, out=first), -b.max_abs_lat_accel_mps2, b.max_abs_lat_accel_mps2)
    mag = np.hypot(ax, ay, out=second)
    smooth = _rounded(_filt(mag, 8, 2, out=first))
    check(2, _filt(smooth, n_t, 2, 1, delta, out=second), -b.max_abs_jerk_mps3,
          b.max_abs_jerk_mps3)
    smooth = _rounded(_filt(ax, 8, 2, out=first))
    check(3, _filt(smooth, n_t, 2, 1, delta, out=second), -b.max_abs_lon_jerk_mps3,
          b.max_abs_lon_jerk_mps3)
    unwrapped = first
    if compiled:
        unwrapped_headings(states, int(EgoIndex.HEADING), unwrapped)
    else:
        _unwrap_headings(states[..., EgoIndex.HEADING], unwrapped)
    yaw_window = 5 if yaw_default_window else n_t
    check(4, _filt(unwrapped, yaw_window, 3, 2, delta, out=second), -b.max_abs_yaw_accel_radps2,
          b.max_abs_yaw_accel_radps2)
    check(5, _filt(unwrapped, yaw_window, 2, 1, delta, out=second), -b.max_abs_yaw_rate_radps,
          b.max_abs_yaw_rate_radps)
    return out


def _unwrap_headings(h: FloatArray, out: FloatArray) -> None:
    """Headings ``h (N, T)`` unwrapped into ``out``: the step differences in whole turns
    (rounded half to even), summed, subtracted."""
    turns = np.diff(h, axis=-1)
    turns /= 2.0 * np.pi
    np.round(turns, out=turns)
    np.cumsum(turns, axis=-1, out=turns)
    turns *= 2.0 * np.pi
    out[..., 0] = h[..., 0]
    np.subtract(h[..., 1:], turns, out=out[..., 1:])
