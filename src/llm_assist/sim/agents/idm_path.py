"""Arc-length paths of the reactive IDM agents, with nuPlan's exact path semantics.

The reactive agents of the reference move along paths built by nuPlan's ``create_path_from_se2``
and cut by ``trim_path`` / ``trim_path_up_to_progress``; their quirks decide where agents stop, so
they are reproduced here (they are the reference behaviour, not options):

* building a path drops every vertex whose successor is at the same arc length **and the last
  vertex** (the mask of repeated states has one entry fewer than the states): an agent's path ends
  one baseline vertex short of its route's end;
* cutting a path at its very end returns its last two vertices (so a route extended from an
  agent standing at the end of its path restarts one vertex back);
* headings are interpolated linearly on unwrapped vertex headings and wrapped to [-pi, pi).

Corridors and footprints are flat-capped buffers of pieces of these paths. A piece whose segments
are all parallel is buffered analytically (a rectangle: the same polygon GEOS returns, without its
cost); any other piece goes through GEOS, as the reference.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

FloatArray = npt.NDArray[np.float64]

_TWO_PI = 2.0 * math.pi
_PARALLEL_TOL = 1e-12
"""Cross product of unit directions below which two segments count as parallel."""


def wrap(angle: FloatArray) -> FloatArray:
    """Wrap angles to [-pi, pi) (nuPlan's ``principal_value``)."""
    return np.mod(angle + math.pi, _TWO_PI) - math.pi


class AgentPath:
    """A polyline path parameterised by arc length (nuPlan's ``InterpolatedPath``).

    Attributes:
        s: ``(n,)`` arc length of each vertex [m] (n >= 2).
        x, y: ``(n,)`` vertex coordinates [m].
        heading: ``(n,)`` vertex headings as given (not unwrapped) [rad].
        xy: ``(n, 2)`` vertices.
        max_segment_m: Longest segment.
        suffix_min, suffix_max: ``(n, 2)`` bounding box of the vertices ``k..n-1``.
    """

    __slots__ = ("_hu", "_run", "_s", "_x", "_y", "end", "heading", "max_segment_m", "s", "start",
                 "suffix_max", "suffix_min", "x", "xy", "y")

    def __init__(self, s: FloatArray, x: FloatArray, y: FloatArray, heading: FloatArray) -> None:
        if len(s) < 2:
            raise ValueError("an agent path needs at least two distinct vertices")
        self.s, self.x, self.y, self.heading = s, x, y, heading
        self.xy = np.column_stack([x, y])
        self.start, self.end = float(s[0]), float(s[-1])
        self._s, self._x, self._y = s.tolist(), x.tolist(), y.tolist()
        self._hu = np.unwrap(heading).tolist()
        self.max_segment_m = float(np.max(np.diff(s)))
        self.suffix_min = np.minimum.accumulate(self.xy[::-1], axis=0)[::-1]
        self.suffix_max = np.maximum.accumulate(self.xy[::-1], axis=0)[::-1]
        # Runs of parallel segments (same id = same straight line, same direction).
        d = np.diff(self.xy, axis=0)
        norm = np.hypot(d[:, 0], d[:, 1])
        u = d / np.where(norm > 0, norm, 1.0)[:, None]
        cross = np.abs(u[1:, 0] * u[:-1, 1] - u[1:, 1] * u[:-1, 0])
        dot = np.sum(u[1:] * u[:-1], axis=1)
        breaks = (cross > _PARALLEL_TOL) | (dot <= 0) | (norm[1:] == 0) | (norm[:-1] == 0)
        self._run = np.concatenate([[0], np.cumsum(breaks)]).tolist()

    def clamp(self, progress: float) -> float:
        """``progress`` clamped to the path."""
        return self.start if progress < self.start else min(progress, self.end)

    def state(self, progress: float) -> tuple[float, float, float]:
        """Pose ``(x, y, heading)`` at an arc length inside the path (``np.interp`` arithmetic)."""
        s = self._s
        if progress >= self.end or progress <= self.start:
            i = len(s) - 1 if progress >= self.end else 0
            return self._x[i], self._y[i], (self._hu[i] + math.pi) % _TWO_PI - math.pi
        i = bisect_right(s, progress) - 1
        s0, s1 = s[i], s[i + 1]
        if progress == s0:
            return self._x[i], self._y[i], (self._hu[i] + math.pi) % _TWO_PI - math.pi
        dp = progress - s0
        ds = s1 - s0
        x = (self._x[i + 1] - self._x[i]) / ds * dp + self._x[i]
        y = (self._y[i + 1] - self._y[i]) / ds * dp + self._y[i]
        h = (self._hu[i + 1] - self._hu[i]) / ds * dp + self._hu[i]
        return x, y, (h + math.pi) % _TWO_PI - math.pi

    def to_go(self, progress: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The path from ``progress`` (inside the path) on: ``trim_path_up_to_progress``.

        Returns ``(x, y, heading)`` arrays: the interpolated state at ``progress`` followed by every
        vertex beyond it, or the last two vertices if ``progress`` is the path's end.
        """
        idx = bisect_right(self._s, progress)
        if idx >= len(self._s):
            return self.x[-2:], self.y[-2:], self.heading[-2:]
        x0, y0, h0 = self.state(progress)
        return (
            np.concatenate([[x0], self.x[idx:]]),
            np.concatenate([[y0], self.y[idx:]]),
            np.concatenate([[h0], self.heading[idx:]]),
        )

    def to_go_bounds(self, progress: float) -> tuple[float, float, float, float]:
        """Bounding box ``(xmin, ymin, xmax, ymax)`` of ``to_go(progress)``."""
        idx = bisect_right(self._s, progress)
        if idx >= len(self._s):
            b = self.xy[-2:]
            return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 0].max()),
                    float(b[:, 1].max()))
        x0, y0, _ = self.state(progress)
        lo, hi = self.suffix_min[idx], self.suffix_max[idx]
        return (min(x0, float(lo[0])), min(y0, float(lo[1])), max(x0, float(hi[0])),
                max(y0, float(hi[1])))

    def to_go_buffer(self, progress: float, radius: float) -> Any:
        """Flat-capped buffer of ``to_go(progress)`` (the agent's corridor)."""
        idx = bisect_right(self._s, progress)
        if idx >= len(self._s):
            return self._buffer(self.xy[-2:], len(self._s) - 2, len(self._s) - 2, radius)
        x0, y0, _ = self.state(progress)
        xy = np.vstack([[x0, y0], self.xy[idx:]])
        return self._buffer(xy, idx - 1, len(self._s) - 2, radius)

    def trim_buffer(self, start: float, end: float, radius: float) -> Any:
        """Flat-capped buffer of the path between two arc lengths inside it (``trim_path``)."""
        front = bisect_right(self._s, start)
        n = len(self._s)
        if front >= n:
            return self._buffer(self.xy[-2:], n - 2, n - 2, radius)
        tail = bisect_left(self._s, end) - 1
        if tail < 0:
            return self._buffer(self.xy[:2], 0, 0, radius)
        xs, ys, _ = self.state(start)
        xe, ye, _ = self.state(end)
        xy = np.vstack([[xs, ys], self.xy[front : tail + 1], [xe, ye]])
        return self._buffer(xy, max(front - 1, 0), min(max(tail, front - 1), n - 2), radius)

    def _buffer(self, xy: FloatArray, first_seg: int, last_seg: int, radius: float) -> Any:
        """Buffer of a piece of the path whose points lie on segments ``first..last``."""
        a, b = xy[0], xy[-1]
        dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
        length = math.hypot(dx, dy)
        if self._run[first_seg] == self._run[last_seg] and length > 0.0:
            nx, ny = -dy / length * radius, dx / length * radius
            ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
            return shapely.polygons(np.array([[ax + nx, ay + ny], [ax - nx, ay - ny],
                                              [bx - nx, by - ny], [bx + nx, by + ny]]))
        return shapely.buffer(shapely.linestrings(xy), radius, cap_style="flat")


def path_from_states(x: FloatArray, y: FloatArray, heading: FloatArray) -> AgentPath:
    """nuPlan's ``create_path_from_se2``: arc lengths from the vertex distances; a vertex is
    dropped when the next one lies at (numerically) the same arc length, and the last vertex is
    always dropped (see the module docstring).

    Raises:
        ValueError: if fewer than two vertices remain.
    """
    dx, dy = np.diff(x), np.diff(y)
    progress = np.cumsum(np.concatenate([[0.0], np.sqrt(dx * dx + dy * dy)]))
    keep = ~np.isclose(np.diff(progress), 0.0)  # one entry fewer than the states
    idx = np.flatnonzero(keep)
    return AgentPath(progress[idx], x[idx], y[idx], heading[idx])


def polyline_curvature(xy: FloatArray, arc_length: float, spacing_m: float = 2.0) -> float:
    """Signed curvature of a polyline at an arc length from the circle through three points
    ``spacing_m`` apart (nuPlan's ``estimate_curvature_along_path`` / ``compute_curvature``;
    nearly collinear points give 0)."""
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    if length < 2.0 * spacing_m:
        arcs = (0.0, length / 2.0, length)
    elif arc_length - spacing_m < 0.0:
        arcs = (0.0, spacing_m, 2.0 * spacing_m)
    elif arc_length + spacing_m > length:
        arcs = (length - 2.0 * spacing_m, length - spacing_m, length)
    else:
        arcs = (arc_length - spacing_m, arc_length, arc_length + spacing_m)
    (x1, y1), (x2, y2), (x3, y3) = (
        (float(np.interp(a, cum, xy[:, 0])), float(np.interp(a, cum, xy[:, 1]))) for a in arcs
    )
    a = math.hypot(x2 - x1, y2 - y1)
    b = math.hypot(x3 - x2, y3 - y2)
    c = math.hypot(x1 - x3, y1 - y3)
    surface_2 = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c))
    if surface_2 < 1e-6:
        return 0.0
    den = a * b * c
    curvature = 4.0 * (math.sqrt(surface_2) / 4.0) / den if abs(den) > 1e-8 else 0.0
    side = (x2 - x1) * (y3 - y1) - (y2 - y1) * (x3 - x1)
    return float(np.sign(side) * curvature)
