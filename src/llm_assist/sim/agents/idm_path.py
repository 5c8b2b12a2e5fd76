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
are all parallel is buffered analytically (a rectangle: the shape GEOS returns, without its cost);
any other piece is buffered by GEOS, as in the reference.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import principal_angle_scalar

FloatArray = npt.NDArray[np.float64]

_PARALLEL_TOL = 1e-12
"""Cross product of unit directions below which two segments count as parallel."""


class AgentPath:
    """A polyline path parameterised by arc length (nuPlan's ``InterpolatedPath``).

    Attributes:
        s: ``(n,)`` arc length of each vertex [m] (n >= 2).
        x, y: ``(n,)`` vertex coordinates [m].
        heading: ``(n,)`` vertex headings as given (not unwrapped) [rad].
        heading_unwrapped: ``(n,)`` the same, unwrapped along the path.
        xy: ``(n, 2)`` vertices.
        max_segment_m: Longest segment.
        runs: ``(n - 1,)`` id of the straight run each segment belongs to (consecutive parallel
            segments share an id).
    """

    __slots__ = ("_hu", "_run", "_s", "_x", "_y", "end", "heading", "heading_unwrapped",
                 "max_segment_m", "runs", "s", "start", "x", "xy", "y")

    def __init__(self, s: FloatArray, x: FloatArray, y: FloatArray, heading: FloatArray) -> None:
        if len(s) < 2:
            raise ValueError("an agent path needs at least two distinct vertices")
        self.s, self.x, self.y, self.heading = s, x, y, heading
        self.xy = np.column_stack([x, y])
        self.start, self.end = float(s[0]), float(s[-1])
        self._s, self._x, self._y = s.tolist(), x.tolist(), y.tolist()
        self.heading_unwrapped = np.unwrap(heading)
        self._hu = self.heading_unwrapped.tolist()
        self.max_segment_m = float(np.max(np.diff(s)))
        # Runs of parallel segments (same id = same straight line, same direction).
        d = np.diff(self.xy, axis=0)
        norm = np.hypot(d[:, 0], d[:, 1])
        u = d / np.where(norm > 0, norm, 1.0)[:, None]
        cross = np.abs(u[1:, 0] * u[:-1, 1] - u[1:, 1] * u[:-1, 0])
        dot = np.sum(u[1:] * u[:-1], axis=1)
        breaks = (cross > _PARALLEL_TOL) | (dot <= 0) | (norm[1:] == 0) | (norm[:-1] == 0)
        self.runs = np.concatenate([[0], np.cumsum(breaks)]).astype(np.int64)
        self._run = self.runs.tolist()

    def clamp(self, progress: float) -> float:
        """``progress`` clamped to the path."""
        return self.start if progress < self.start else min(progress, self.end)

    def state(self, progress: float) -> tuple[float, float, float]:
        """Pose ``(x, y, heading)`` at an arc length inside the path (``np.interp`` arithmetic)."""
        s = self._s
        if progress >= self.end or progress <= self.start:
            i = len(s) - 1 if progress >= self.end else 0
            return self._x[i], self._y[i], principal_angle_scalar(self._hu[i])
        i = bisect_right(s, progress) - 1
        s0, s1 = s[i], s[i + 1]
        if progress == s0:
            return self._x[i], self._y[i], principal_angle_scalar(self._hu[i])
        dp = progress - s0
        ds = s1 - s0
        x = (self._x[i + 1] - self._x[i]) / ds * dp + self._x[i]
        y = (self._y[i + 1] - self._y[i]) / ds * dp + self._y[i]
        h = (self._hu[i + 1] - self._hu[i]) / ds * dp + self._hu[i]
        return x, y, principal_angle_scalar(h)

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

    def to_go_piece(self, progress: float, radius: float) -> tuple[FloatArray | None, FloatArray]:
        """The corridor of ``to_go(progress)``: the corners ``(4, 2)`` of its flat-capped buffer
        if it is straight (else None), and its vertices ``(k, 2)`` (to buffer with GEOS)."""
        idx = bisect_right(self._s, progress)
        n = len(self._s)
        if idx >= n:
            xy, first, last = self.xy[-2:], n - 2, n - 2
        else:
            x0, y0, _ = self.state(progress)
            xy, first, last = np.vstack([[x0, y0], self.xy[idx:]]), idx - 1, n - 2
        return self._rectangle(xy, first, last, radius), xy

    def trim_piece(self, start: float, end: float, radius: float
                   ) -> tuple[FloatArray | None, FloatArray]:
        """The path between two arc lengths inside it (``trim_path``), as ``to_go_piece``."""
        front = bisect_right(self._s, start)
        n = len(self._s)
        tail = bisect_left(self._s, end) - 1
        if front >= n:
            xy, first, last = self.xy[-2:], n - 2, n - 2
        elif tail < 0:
            xy, first, last = self.xy[:2], 0, 0
        else:
            xs, ys, _ = self.state(start)
            xe, ye, _ = self.state(end)
            xy = np.vstack([[xs, ys], self.xy[front : tail + 1], [xe, ye]])
            first, last = max(front - 1, 0), min(max(tail, front - 1), n - 2)
        return self._rectangle(xy, first, last, radius), xy

    def _rectangle(self, xy: FloatArray, first_seg: int, last_seg: int, radius: float
                   ) -> FloatArray | None:
        """Corners ``(4, 2)`` of the buffer of a straight piece lying on segments
        ``first..last`` (all parallel), else None."""
        if self._run[first_seg] != self._run[last_seg]:
            return None
        ax, ay = float(xy[0, 0]), float(xy[0, 1])
        bx, by = float(xy[-1, 0]), float(xy[-1, 1])
        dx, dy = bx - ax, by - ay
        length = float(np.hypot(dx, dy))  # libm's, as the vectorised rectangles (and kernels)
        if length <= 0.0:
            return None
        nx, ny = -dy / length * radius, dx / length * radius
        return np.array([[ax + nx, ay + ny], [ax - nx, ay - ny], [bx - nx, by - ny],
                         [bx + nx, by + ny]])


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
