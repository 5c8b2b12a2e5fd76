"""``PDMPath``: the centerline and its parallel offsets, as the reference's ``PDMPath`` (reference ``utils/pdm_path.py``).

Unlike :class:`llm_assist.core.path.Path` it keeps the raw vertex list, zero-length segments
included (consecutive lanes share their joint vertex, each copy with its own lane's heading), so
interpolation between the joint copies and offsetting reproduce the reference exactly:
``np.interp`` picks the same segment as SciPy's ``interp1d`` for every non-knot arc length.
"""

from __future__ import annotations

from bisect import bisect_right
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle, wrap_angle_scalar
from llm_assist.core.indices import SE2Index
from llm_assist.core.jit import compiled_enabled
from llm_assist.planners.pdm.kernels.paths import project_points

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
GridTables = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
                   FloatArray, FloatArray, float, IntArray, IntArray, IntArray, float]
"""A segment grid's arrays and constants, as ``kernels.paths.project_points`` takes them."""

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

    def interpolate_one(self, s: float) -> tuple[float, float, float]:
        """:meth:`interpolate` of one arc length in plain floats (np.interp's segment choice)."""
        prog, ux, uy, uh = self._lists
        q = min(max(s, MIN_PROGRESS_M), prog[-1])
        if len(prog) == 1:
            return ux[0], uy[0], wrap_angle_scalar(uh[0])
        i = bisect_right(prog, q) - 1
        if i >= len(prog) - 1:
            x, y, h = ux[-1], uy[-1], uh[-1]
        else:
            f = q - prog[i]
            span = prog[i + 1] - prog[i]
            x = (ux[i + 1] - ux[i]) / span * f + ux[i]
            y = (uy[i + 1] - uy[i]) / span * f + uy[i]
            h = (uh[i + 1] - uh[i]) / span * f + uh[i]
        return x, y, wrap_angle_scalar(h)

    @cached_property
    def _lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        u = self.unwrapped
        return (self.progress.tolist(), u[:, 0].tolist(), u[:, 1].tolist(), u[:, 2].tolist())

    def project(self, points: npt.ArrayLike) -> FloatArray:
        """Arc length ``(...)`` of the nearest path point for each point ``(..., 2)``.

        Same result as shapely's ``line_locate_point`` (the first segment at minimal distance,
        the clamped projection factor along it), computed in numpy with a segment grid.
        """
        return self.project_with_distance(points)[0]

    def project_with_distance(self, points: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Arc length and distance ``(...)`` to the path of each point ``(..., 2)``."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 2)
        if len(flat) == 0 or len(self.progress) == 1:
            d = np.hypot(flat[:, 0] - self.poses[0, 0], flat[:, 1] - self.poses[0, 1])
            return np.zeros(p.shape[:-1]), d.reshape(p.shape[:-1])
        s, d = self._grid.project(flat)
        return s.reshape(p.shape[:-1]), d.reshape(p.shape[:-1])

    @cached_property
    def _grid(self) -> _SegmentGrid:
        return _SegmentGrid(self.poses[:, :2], self.progress)

    def grid_tables(self) -> GridTables:
        """The segment grid in ``kernels.paths.project_points``'s argument order (paths with
        more than one vertex)."""
        return self._grid.tables()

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


class _SegmentGrid:
    """Uniform grid over a polyline's segments for exact nearest-point queries.

    Every segment is registered in each cell its bounding box, grown by ``reach``, overlaps. A
    query point therefore finds every segment within ``reach`` of it among its cell's entries; a
    point farther than ``reach`` from all of them (or outside the grid) is answered by brute force.
    """

    def __init__(self, xy: FloatArray, progress: FloatArray, cell_m: float = 2.5,
                 reach_m: float = 5.0) -> None:
        seg_len = np.diff(progress)
        keep = np.flatnonzero(seg_len > 0)  # zero-length segments never win a strict minimum
        if len(keep) == 0:
            keep = np.array([0])
        a, b = xy[keep], xy[keep + 1]
        self.ax, self.ay = a[:, 0].copy(), a[:, 1].copy()
        self.dx, self.dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        self.len2 = np.maximum(self.dx**2 + self.dy**2, 1e-300)
        self.seg_len = seg_len[keep]
        self.start = progress[keep]
        self.cell = cell_m
        self.reach = reach_m
        lo = np.minimum(a, b) - reach_m
        hi = np.maximum(a, b) + reach_m
        self.origin = lo.min(0)
        top = hi.max(0)
        self.shape = np.maximum(np.ceil((top - self.origin) / cell_m).astype(np.intp), 1)
        c_lo = np.floor((lo - self.origin) / cell_m).astype(np.intp)
        c_hi = np.minimum(np.floor((hi - self.origin) / cell_m).astype(np.intp), self.shape - 1)
        nx = c_hi[:, 0] - c_lo[:, 0] + 1
        ny = c_hi[:, 1] - c_lo[:, 1] + 1
        count = nx * ny
        seg = np.repeat(np.arange(len(keep)), count)
        k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        cx = c_lo[seg, 0] + k // ny[seg]
        cy = c_lo[seg, 1] + k % ny[seg]
        cell_id = cx * self.shape[1] + cy
        order = np.lexsort((seg, cell_id))
        self.cell_segs = seg[order]
        n_cells = int(self.shape[0] * self.shape[1])
        self.cell_start = np.searchsorted(cell_id[order], np.arange(n_cells + 1))

    def _closest(self, pts: FloatArray, seg: IntArray) -> tuple[FloatArray, FloatArray]:
        """Distance and arc length of the closest point of segment ``seg`` to ``pts``."""
        dx, dy = self.dx[seg], self.dy[seg]
        px, py = pts[:, 0] - self.ax[seg], pts[:, 1] - self.ay[seg]
        frac = np.minimum(np.maximum((px * dx + py * dy) / self.len2[seg], 0.0), 1.0)
        ex, ey = px - frac * dx, py - frac * dy
        return np.sqrt(ex * ex + ey * ey), self.start[seg] + frac * self.seg_len[seg]

    def tables(self) -> GridTables:
        """The arrays and constants :func:`project_points` takes after the points."""
        return (self.ax, self.ay, self.dx, self.dy, self.len2, self.seg_len, self.start,
                self.origin, self.cell, self.shape, self.cell_start, self.cell_segs, self.reach)

    def project(self, pts: FloatArray) -> tuple[FloatArray, FloatArray]:
        if compiled_enabled():
            out: tuple[FloatArray, FloatArray] = project_points(
                np.ascontiguousarray(pts, np.float64), *self.tables())
            return out
        n = len(pts)
        s_out = np.zeros(n)
        d_out = np.full(n, np.inf)
        cx = np.floor((pts[:, 0] - self.origin[0]) / self.cell).astype(np.intp)
        cy = np.floor((pts[:, 1] - self.origin[1]) / self.cell).astype(np.intp)
        inside = (cx >= 0) & (cx < self.shape[0]) & (cy >= 0) & (cy < self.shape[1])
        idx = np.flatnonzero(inside)
        if len(idx):
            cid = cx[idx] * self.shape[1] + cy[idx]
            lo, hi = self.cell_start[cid], self.cell_start[cid + 1]
            cnt = hi - lo
            tot = int(cnt.sum())
            if tot:
                q = np.repeat(np.arange(len(idx)), cnt)
                pos = lo[q] + (np.arange(tot) - np.repeat(np.cumsum(cnt) - cnt, cnt))
                seg = self.cell_segs[pos]
                dist, s = self._closest(pts[idx[q]], seg)
                # Per point the smallest distance; entries of a cell are sorted by segment, so
                # the first minimum is the lowest segment index (shapely's choice on ties).
                starts = np.flatnonzero(cnt)
                low = np.minimum.reduceat(dist, np.cumsum(cnt)[starts] - cnt[starts])
                at_min = np.flatnonzero(dist == np.repeat(low, cnt[starts]))
                first = np.ones(len(at_min), bool)
                first[1:] = q[at_min][1:] != q[at_min][:-1]
                best = at_min[first]
                d_out[idx[q[best]]] = dist[best]
                s_out[idx[q[best]]] = s[best]
        far = np.flatnonzero(~(d_out <= self.reach))
        for i in far:  # rare: points far from the path
            all_seg = np.arange(len(self.ax))
            dist, s = self._closest(np.broadcast_to(pts[i], (len(all_seg), 2)), all_seg)
            j = int(np.argmin(dist))
            d_out[i], s_out[i] = dist[j], s[j]
        return s_out, d_out
