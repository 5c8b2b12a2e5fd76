"""Planar curve helpers for maps made in code: resampling, offsets, curvature profiles, Béziers."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import wrap_angle_scalar

FloatArray = npt.NDArray[np.float64]


def arc_length(xy: FloatArray) -> FloatArray:
    """Cumulative arc length ``(N,)`` of a polyline ``(N, 2)``."""
    if len(xy) < 2:
        return np.zeros(len(xy))
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def resample(xy: FloatArray, step_m: float) -> FloatArray:
    """Resample a polyline at (nearly) uniform spacing, keeping both end points."""
    s = arc_length(xy)
    n = max(int(np.ceil(s[-1] / step_m)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])])


def tangents(xy: FloatArray) -> FloatArray:
    """Unit tangents ``(N, 2)`` by central differences (one-sided at the ends)."""
    d = np.gradient(xy, axis=0)
    return d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]


def offset(xy: FloatArray, lateral_m: float | FloatArray) -> FloatArray:
    """A curve shifted ``lateral_m`` to the left (scalar or per vertex) along smooth normals."""
    t = tangents(xy)
    normal = np.column_stack([-t[:, 1], t[:, 0]])
    return xy + np.asarray(lateral_m, dtype=np.float64).reshape(-1, 1) * normal


def from_curvature(
    start: tuple[float, float, float], lengths_m: list[float], curvatures: list[float],
    step_m: float = 0.5,
) -> FloatArray:
    """A curve from piecewise-linear curvature: knot ``k`` at arc length ``sum(lengths[:k])``.

    ``curvatures`` has one more entry than ``lengths_m``; curvature ramps linearly between knots
    (clothoid pieces), so the curve has continuous curvature.
    """
    knots = np.concatenate([[0.0], np.cumsum(lengths_m)])
    n = max(int(np.ceil(knots[-1] / step_m)), 1)
    s = np.linspace(0.0, knots[-1], n + 1)
    kappa = np.interp(s, knots, curvatures)
    ds = np.diff(s)
    heading = start[2] + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    mid = 0.5 * (heading[1:] + heading[:-1])
    x = start[0] + np.concatenate([[0.0], np.cumsum(np.cos(mid) * ds)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(np.sin(mid) * ds)])
    return np.column_stack([x, y])


def line(p0: npt.ArrayLike, p1: npt.ArrayLike, step_m: float = 1.0) -> FloatArray:
    """A straight polyline from ``p0`` to ``p1``."""
    a, b = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    n = max(int(np.ceil(np.hypot(*(b - a)) / step_m)), 1)
    w = np.linspace(0.0, 1.0, n + 1)[:, None]
    return a + w * (b - a)


def bezier_connector(
    p0: FloatArray, h0: float, p1: FloatArray, h1: float, step_m: float = 0.5
) -> FloatArray:
    """A cubic Bézier from pose (p0, h0) to pose (p1, h1), resampled by arc length.

    Control lengths follow the circle approximation (0.5523 x the distance to the tangents'
    intersection) so a 90 degree turn is close to a circular arc; parallel or diverging
    tangents fall back to a third of the chord.
    """
    d0 = np.array([np.cos(h0), np.sin(h0)])
    d1 = np.array([np.cos(h1), np.sin(h1)])
    chord = float(np.hypot(*(p1 - p0)))
    # Tangent lines meet where p0 + t0 d0 = p1 - t1 d1 (solved by Cramer's rule).
    den = d0[0] * d1[1] - d0[1] * d1[0]
    k0 = k1 = chord / 3.0
    if abs(den) > 1e-6:
        rhs = p1 - p0
        t0 = (rhs[0] * d1[1] - rhs[1] * d1[0]) / den
        t1 = (d0[0] * rhs[1] - d0[1] * rhs[0]) / den
        if 0 < t0 < 3.0 * chord and 0 < t1 < 3.0 * chord:
            angle = abs(wrap_angle_scalar(h1 - h0))
            factor = 4.0 / 3.0 * np.tan(angle / 4.0) / max(np.tan(angle / 2.0), 1e-6)
            k0, k1 = factor * t0, factor * t1
    c0, c1 = p0 + k0 * d0, p1 - k1 * d1
    u = np.linspace(0.0, 1.0, 400)[:, None]
    pts = ((1 - u) ** 3) * p0 + 3 * ((1 - u) ** 2) * u * c0 + 3 * (1 - u) * u**2 * c1 + u**3 * p1
    return resample(pts, step_m)


def smoothstep(x: npt.ArrayLike) -> FloatArray:
    """Quintic smoothstep on [0, 1] (zero first and second derivatives at both ends)."""
    t = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def ring(left: FloatArray, right: FloatArray) -> FloatArray:
    """Polygon ring from a left and a right boundary that run in the same direction."""
    return np.vstack([left, right[::-1]])
