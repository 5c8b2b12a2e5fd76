"""The comfort checks' elementwise tail (``comfort.comfort_checks``), compiled: the rounding to
8 decimals and the bounds test of a filtered signal, and the heading unwrap. The filters' matrix
products stay in numpy (BLAS) on both paths.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["rounded_within", "unwrapped_headings"]

_TEN_TO_8 = 1e8
"""numpy's ``round(x, 8)``: ``rint(x * 1e8) / 1e8`` (its power of ten, 1e4 * 1e4, is exact)."""

_TURN = 2.0 * np.pi


@njit
def rounded_within(x: FloatArray, lo: float, hi: float, out: BoolArray, col: int) -> None:
    """``out[:, col]`` = ``np.all((r > lo) & (r < hi), axis=-1)`` of ``r = np.round(x, 8)``,
    ``x (N, T)`` (a NaN is out of bounds, as numpy's comparisons)."""
    n, t1 = x.shape
    for p in range(n):
        ok = True
        for t in range(t1):
            r = np.rint(x[p, t] * _TEN_TO_8) / _TEN_TO_8
            if not (r > lo and r < hi):
                ok = False
                break
        out[p, col] = ok


@njit
def unwrapped_headings(states: FloatArray, col: int, out: FloatArray) -> None:
    """``comfort_checks``' heading unwrap of ``states[..., col]`` ``(N, T)`` into ``out``: the
    step differences in turns rounded half to even, summed in step order, subtracted in radians
    (numpy's ``diff``, ``/``, ``round``, ``cumsum``, ``*`` and ``-``, element by element)."""
    n, t1 = out.shape
    for p in range(n):
        out[p, 0] = states[p, 0, col]
        acc = 0.0
        for t in range(1, t1):
            turn = np.rint((states[p, t, col] - states[p, t - 1, col]) / _TURN)
            acc = turn if t == 1 else acc + turn
            out[p, t] = states[p, t, col] - acc * _TURN
