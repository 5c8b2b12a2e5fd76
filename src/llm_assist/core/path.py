"""Polyline paths with vectorised arc-length interpolation and projection."""

from __future__ import annotations

from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import polyline_headings, wrap_angle

FloatArray = npt.NDArray[np.float64]


class Path:
    """A planar path through ordered vertices, parameterised by arc length ``s`` [m].

    Headings are stored unwrapped so linear interpolation in ``s`` never jumps across +-pi.
    Instances are immutable after construction (arrays are made read-only).

    Attributes:
        xy: Vertices ``(N, 2)`` [m].
        heading: Unwrapped vertex headings ``(N,)`` [rad].
        s: Cumulative arc length at each vertex ``(N,)`` [m], ``s[0] = 0``.
    """

    __slots__ = ("__dict__", "heading", "s", "xy")

    def __init__(
        self,
        xy: npt.ArrayLike,
        heading: npt.ArrayLike | None = None,
        *,
        drop_duplicates: bool = True,
    ) -> None:
        """Build a path.

        Args:
            xy: Vertices ``(N, 2)``; N >= 1.
            heading: Optional vertex headings ``(N,)``; by default each vertex points to the next
                one and the last copies the previous one.
            drop_duplicates: Remove consecutive vertices closer than 1e-9 m, so that ``s`` is
                strictly increasing.
        """
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            raise ValueError("a Path needs at least one vertex")
        if not np.all(np.isfinite(pts)):
            raise ValueError("Path vertices must be finite")
        hdg = None if heading is None else np.asarray(heading, np.float64)
        if hdg is not None and hdg.shape != (len(pts),):
            raise ValueError(f"heading must have shape ({len(pts)},), got {hdg.shape}")
        if drop_duplicates and len(pts) > 1:
            step = np.hypot(*np.diff(pts, axis=0).T)
            keep = np.concatenate([[True], step > 1e-9])
            pts = pts[keep]
            hdg = None if hdg is None else hdg[keep]
        if hdg is None:  # after de-duplication, so zero-length segments give no bogus heading
            hdg = polyline_headings(pts)
        seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
        self.xy = pts
        self.heading = np.unwrap(hdg)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        for arr in (self.xy, self.heading, self.s):
            arr.setflags(write=False)

    def __len__(self) -> int:
        return len(self.xy)

    def __repr__(self) -> str:
        return f"Path(n={len(self)}, length={self.length:.2f} m)"

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.s[-1])

    @property
    def poses(self) -> FloatArray:
        """Vertex poses ``(N, 3)`` with wrapped headings."""
        return np.column_stack([self.xy, wrap_angle(self.heading)])

    @cached_property
    def linestring(self) -> shapely.LineString:
        """The path as a shapely line (a degenerate single vertex is doubled)."""
        pts = self.xy if len(self.xy) > 1 else np.vstack([self.xy, self.xy])
        return shapely.LineString(pts)

    def interpolate(self, s: npt.ArrayLike, *, clip_min: float = 0.0) -> FloatArray:
        """Poses ``(..., 3)`` at arc lengths ``s`` (clipped to ``[clip_min, length]``).

        x, y and the unwrapped heading are interpolated linearly in ``s``; the heading is then
        wrapped to (-pi, pi].
        """
        q = np.clip(np.asarray(s, dtype=np.float64), clip_min, self.length)
        if len(self.s) == 1:
            base = np.broadcast_to(self.poses[0], (*q.shape, 3)).copy()
            return base
        x = np.interp(q, self.s, self.xy[:, 0])
        y = np.interp(q, self.s, self.xy[:, 1])
        h = wrap_angle(np.interp(q, self.s, self.heading))
        out = np.stack([x, y, h], -1)
        return np.nan_to_num(out, nan=0.0)

    def project(self, points: npt.ArrayLike) -> FloatArray:
        """Arc length ``(...)`` of the nearest point on the path for each point ``(..., 2)``."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 2)
        s = shapely.line_locate_point(self.linestring, shapely.points(flat))
        return np.asarray(s, dtype=np.float64).reshape(p.shape[:-1])

    def frenet(self, points: npt.ArrayLike) -> FloatArray:
        """Frenet coordinates ``(..., 2)``: arc length and signed lateral offset (left +) [m].

        The lateral sign uses the direction of the segment holding the nearest point, not the
        interpolated vertex heading, so offsets are exact distances to the polyline.
        """
        p = np.asarray(points, dtype=np.float64)
        s = self.project(p)
        ref = self.interpolate(s)
        d = p - ref[..., :2]
        if len(self.s) > 1:
            seg = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
            direction = self.xy[seg + 1] - self.xy[seg]
            h = np.arctan2(direction[..., 1], direction[..., 0])
        else:
            h = ref[..., 2]
        lat = -np.sin(h) * d[..., 0] + np.cos(h) * d[..., 1]
        return np.stack([s, lat], -1)

    def from_frenet(self, s: npt.ArrayLike, lateral: npt.ArrayLike) -> FloatArray:
        """Poses ``(..., 3)`` at arc length ``s`` shifted ``lateral`` metres to the left."""
        ref = self.interpolate(s)
        lat = np.asarray(lateral, dtype=np.float64)
        out = ref.copy()
        out[..., 0] -= np.sin(ref[..., 2]) * lat
        out[..., 1] += np.cos(ref[..., 2]) * lat
        return out

    def offset(self, lateral_m: float) -> Path:
        """A parallel path ``lateral_m`` to the left (right if negative), same vertex headings."""
        pts = self.xy + lateral_m * np.column_stack([-np.sin(self.heading), np.cos(self.heading)])
        return Path(pts, self.heading)

    def substring(self, s0: float, s1: float) -> Path:
        """The part of the path between two arc lengths, with interpolated end points."""
        a, b = sorted((float(np.clip(s0, 0, self.length)), float(np.clip(s1, 0, self.length))))
        inner = (self.s > a) & (self.s < b)
        ends = self.interpolate(np.array([a, b]))
        xy = np.vstack([ends[:1, :2], self.xy[inner], ends[1:, :2]])
        return Path(xy)

    def curvature(self) -> FloatArray:
        """Signed curvature at the vertices ``(N,)`` [1/m], from heading change per arc length."""
        if len(self.s) < 3:
            return np.zeros(len(self.s))
        return np.gradient(self.heading, self.s)

    @staticmethod
    def concatenate(paths: list[Path]) -> Path:
        """Join paths end to end (duplicate joint vertices are dropped)."""
        if not paths:
            raise ValueError("nothing to concatenate")
        return Path(np.vstack([p.xy for p in paths]), np.concatenate([p.heading for p in paths]))
