"""``PDMPath``: the centerline and its parallel offsets, as the reference's ``PDMPath`` (spec §2.4).

Unlike :class:`llm_assist.core.path.Path` it keeps the raw vertex list, zero-length segments
included (consecutive lanes share their joint vertex, each copy with its own lane's heading), so
interpolation between the joint copies and offsetting reproduce the reference exactly:
``np.interp`` picks the same segment as SciPy's ``interp1d`` for every non-knot arc length.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import SE2Index

FloatArray = npt.NDArray[np.float64]

__all__ = ["PDMPath", "parallel_poses"]

MIN_PROGRESS_M = 1e-5
"""Lower clip of interpolation arc lengths (reference value)."""


def parallel_poses(poses: FloatArray, offset_m: float) -> FloatArray:
    """Shift every pose ``(K, 3)`` by ``offset_m`` to its left (+) or right (-); headings kept.

    This is the reference ``parallel_discrete_path``: no smoothing, kinks kept.
    """
    p = np.asarray(poses, dtype=np.float64)
    h = p[:, SE2Index.HEADING]
    out = p.copy()
    out[:, SE2Index.X] += offset_m * np.cos(h + np.pi / 2)
    out[:, SE2Index.Y] += offset_m * np.sin(h + np.pi / 2)
    return out


class PDMPath:
    """A path through raw vertex poses, parameterised by cumulative xy distance.

    Attributes:
        poses: The raw vertex poses ``(K, 3)`` (wrapped headings, duplicates kept).
        unwrapped: Vertex poses with headings unwrapped along the path ``(K, 3)``.
        progress: Cumulative arc length at each vertex ``(K,)`` [m], starting at 0.
    """

    __slots__ = ("__dict__", "poses", "progress", "unwrapped")

    def __init__(self, poses: npt.ArrayLike) -> None:
        """Build a path from vertex poses ``(K, 3)``, K >= 1, all finite."""
        p = np.array(poses, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            raise ValueError("a PDMPath needs at least one pose")
        if not np.all(np.isfinite(p)):
            raise ValueError("PDMPath poses must be finite")
        self.poses = p
        self.unwrapped = p.copy()
        self.unwrapped[:, SE2Index.HEADING] = np.unwrap(p[:, SE2Index.HEADING])
        step = np.sqrt(np.sum(np.diff(p[:, :2], axis=0) ** 2, axis=-1))
        self.progress = np.concatenate([[0.0], np.cumsum(step)])
        for arr in (self.poses, self.unwrapped, self.progress):
            arr.setflags(write=False)

    def __len__(self) -> int:
        return len(self.poses)

    def __repr__(self) -> str:
        return f"PDMPath(n={len(self)}, length={self.length:.2f} m)"

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.progress[-1])

    @cached_property
    def linestring(self) -> shapely.LineString:
        """The vertices as a shapely line (a single vertex is doubled)."""
        xy = self.poses[:, :2]
        return shapely.LineString(xy if len(xy) > 1 else np.vstack([xy, xy]))

    def offset(self, offset_m: float) -> PDMPath:
        """The parallel path ``offset_m`` to the left (right if negative)."""
        return PDMPath(parallel_poses(self.poses, offset_m))

    def interpolate(self, s: npt.ArrayLike) -> FloatArray:
        """Poses ``(..., 3)`` at arc lengths ``s`` clipped to ``[1e-5, length]``.

        x, y and the unwrapped heading are linear in arc length; headings are wrapped to
        (-pi, pi]; NaNs (degenerate paths) become 0 as in the reference.
        """
        q = np.clip(np.asarray(s, dtype=np.float64), MIN_PROGRESS_M, self.length)
        if len(self.progress) == 1:
            return np.broadcast_to(self.poses[0], (*q.shape, 3)).copy()
        u = self.unwrapped
        out = np.empty((*q.shape, 3))
        out[..., 0] = np.interp(q, self.progress, u[:, 0])
        out[..., 1] = np.interp(q, self.progress, u[:, 1])
        out[..., 2] = wrap_angle(np.interp(q, self.progress, u[:, 2]))
        out[np.isnan(out)] = 0.0
        return out

    def project(self, points: npt.ArrayLike) -> FloatArray:
        """Arc length ``(...)`` of the nearest path point for each point ``(..., 2)``."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 2)
        if len(flat) == 0:
            return np.zeros(p.shape[:-1])
        s = shapely.line_locate_point(self.linestring, shapely.points(flat))
        return np.asarray(s, dtype=np.float64).reshape(p.shape[:-1])

    def substring(self, start_m: float, end_m: float) -> shapely.LineString:
        """The vertices whose progress lies in ``[start, end]`` (clipped to the path).

        End points are not interpolated; with fewer than two such vertices the exact shapely
        substring is returned instead (reference behaviour).
        """
        a = float(np.clip(start_m, 0.0, self.length))
        b = float(np.clip(end_m, 0.0, self.length))
        inside = (a <= self.progress) & (self.progress <= b)
        if np.count_nonzero(inside) > 1:
            return shapely.LineString(self.poses[inside, :2])
        from shapely.ops import substring

        return substring(self.linestring, a, b)
