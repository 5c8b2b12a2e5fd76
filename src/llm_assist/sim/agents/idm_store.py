"""Array side of the reactive IDM agents: box helpers, every agent's path in flat arrays
(:class:`PathStore`) and the occupancy entries (:class:`Occupancy`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import principal_angle
from llm_assist.sim.agents.idm_path import AgentPath

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
ObjArray = npt.NDArray[np.object_]

SMALL_BATCH = 6
"""Below this many footprints, polygons are set up one by one instead of with arrays."""

BUFFER_SLACK = 1.05
"""GEOS may simplify a buffered line by up to 1 % of the distance; bounds allow 5 %."""

EMPTY = shapely.Polygon()


def clip(x: Any, lo: Any, hi: Any) -> Any:
    """``np.clip`` without its Python-level wrapper (this runs hundreds of times per step)."""
    return np.minimum(np.maximum(x, lo), hi)



# ------------------------------------------------------------------------------ box helpers
def box_bounds(pose: FloatArray, length: FloatArray, width: FloatArray) -> FloatArray:
    """Bounding boxes ``(n, 4)`` (xmin, ymin, xmax, ymax) of oriented boxes ``(n, 3)``."""
    c, s = np.abs(np.cos(pose[:, 2])), np.abs(np.sin(pose[:, 2]))
    ex = length / 2.0 * c + width / 2.0 * s
    ey = length / 2.0 * s + width / 2.0 * c
    return cols(pose[:, 0] - ex, pose[:, 1] - ey, pose[:, 0] + ex, pose[:, 1] + ey)


def max_abs_cos_sin(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """max |cos h| and max |sin h| over each heading interval ``[lo, hi]``."""
    wide = hi - lo >= math.pi
    has_cos_peak = np.floor(hi / math.pi) > np.floor(lo / math.pi) - (np.mod(lo, math.pi) == 0)
    slo, shi = lo - math.pi / 2, hi - math.pi / 2
    has_sin_peak = np.floor(shi / math.pi) > np.floor(slo / math.pi) - (np.mod(slo, math.pi) == 0)
    cmax = np.where(wide | has_cos_peak, 1.0, np.maximum(np.abs(np.cos(lo)), np.abs(np.cos(hi))))
    smax = np.where(wide | has_sin_peak, 1.0, np.maximum(np.abs(np.sin(lo)), np.abs(np.sin(hi))))
    return cmax, smax


def cols(first: FloatArray, *rest: Any) -> FloatArray:
    """Columns ``(n,)`` side by side as ``(n, k)`` (cheaper than ``column_stack``); the first must
    be an array, the others may be scalars."""
    out = np.empty((len(first), 1 + len(rest)))
    out[:, 0] = first
    for i, c in enumerate(rest, start=1):
        out[:, i] = c
    return out


def lines(pieces: list[FloatArray]) -> ObjArray:
    """Shapely line strings from vertex arrays, in one call."""
    lengths = [len(p) for p in pieces]
    return np.asarray(shapely.linestrings(np.vstack(pieces),
                                          indices=np.repeat(np.arange(len(pieces)), lengths)))


def rectangles(a: FloatArray, b: FloatArray, radius: FloatArray) -> FloatArray:
    """Corners ``(n, 4, 2)`` of the flat-capped buffers of segments ``a -> b`` ``(n, 2)``."""
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(length > 0, length, 1.0)
    nx, ny = -d[:, 1] / safe * radius, d[:, 0] / safe * radius
    out = np.empty((len(a), 4, 2))
    out[:, 0, 0], out[:, 0, 1] = a[:, 0] + nx, a[:, 1] + ny
    out[:, 1, 0], out[:, 1, 1] = a[:, 0] - nx, a[:, 1] - ny
    out[:, 2, 0], out[:, 2, 1] = b[:, 0] - nx, b[:, 1] - ny
    out[:, 3, 0], out[:, 3, 1] = b[:, 0] + nx, b[:, 1] + ny
    return out


# ------------------------------------------------------------------------------ path store
class PathStore:
    """Every agent's path concatenated into flat arrays, for vectorised poses, bounds and
    straight pieces: arc lengths, coordinates, unwrapped headings and the straight-run id of each
    vertex's outgoing segment. A row's vertices are found by ``searchsorted`` on a global key
    (arc length + a per-row base), so queries cost O(agents · log vertices). The store is rebuilt
    whenever a path changes (route extensions, rare)."""

    def __init__(self, paths: list[AgentPath]) -> None:
        self.paths = list(paths)
        self.version = np.zeros(len(paths), dtype=np.int64)
        self._rebuild()

    def set(self, k: int, path: AgentPath) -> None:
        self.paths[k] = path
        self.version[k] += 1
        self._dirty = True

    def _rebuild(self) -> None:
        paths = self.paths
        n = np.array([len(p.s) for p in paths], dtype=np.int64)
        self.n_vertices = n
        self.offset = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        span = max((p.end - p.start for p in paths), default=0.0) + 1.0
        self.base = span * np.arange(len(paths), dtype=np.float64)
        # One padding element at the end keeps every reduceat index in range.
        def cat(values: list[np.ndarray], pad: float) -> np.ndarray:
            return np.concatenate([*values, [pad]]) if values else np.array([pad])
        self.s = cat([p.s for p in paths], np.inf)
        self.key = cat([p.s + self.base[k] for k, p in enumerate(paths)], np.inf)
        self.x = cat([p.x for p in paths], 0.0)
        self.y = cat([p.y for p in paths], 0.0)
        self.h = cat([p.heading_unwrapped for p in paths], 0.0)
        self.run = cat([np.append(p.runs, -1) for p in paths], -1).astype(np.int64)
        self.table = np.vstack([self.s, self.x, self.y, self.h])
        # Per vertex, the extremes of its row from there to the row's end (min x, min y, max x,
        # max y): the boxes of pieces that run to the end.
        def tail(values: FloatArray, acc: Any) -> FloatArray:
            return acc.accumulate(values[::-1])[::-1]
        self.suffix = np.vstack([
            cat([tail(p.x, np.minimum) for p in paths], 0.0),
            cat([tail(p.y, np.minimum) for p in paths], 0.0),
            cat([tail(p.x, np.maximum) for p in paths], 0.0),
            cat([tail(p.y, np.maximum) for p in paths], 0.0)])
        self._dirty = False

    def _fresh(self) -> None:
        if self._dirty:
            self._rebuild()

    def kernel_arrays(self) -> tuple[FloatArray, IntArray, IntArray, IntArray]:
        """``(4, total)`` arc length, x, y, unwrapped heading; run ids; each row's first vertex
        and vertex count (the compiled update's path table)."""
        self._fresh()
        return self.table, self.run, self.offset, self.n_vertices

    def bound_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
                                    IntArray, IntArray]:
        """Global search key, each row's base, x, y, unwrapped heading, each row's first vertex
        and vertex count (the compiled box bounds' path arrays)."""
        self._fresh()
        return self.key, self.base, self.x, self.y, self.h, self.offset, self.n_vertices

    def suffix_bounds(self) -> FloatArray:
        """``(4, total)``: per vertex, min x, min y, max x, max y of its row's vertices from
        there to the row's end."""
        self._fresh()
        return self.suffix

    def count(self, rows: IntArray, p: FloatArray, *, strict: bool = False) -> IntArray:
        """Vertices of each row with ``s <= p`` (``strict``: ``s < p``): bisect right / left."""
        self._fresh()
        found = np.searchsorted(self.key, p + self.base[rows], side="left" if strict else "right")
        return clip(found - self.offset[rows], 0, self.n_vertices[rows])

    def _ranges(self, rows: IntArray, lo: FloatArray, hi: FloatArray) -> tuple[IntArray, IntArray]:
        """Flat index ranges ``[a, b)`` of the vertices of ``[lo, hi]`` and the ones bracketing it."""
        self._fresh()
        n = self.n_vertices[rows]
        first = np.maximum(self.count(rows, lo, strict=True) - 1, 0)
        last = np.minimum(self.count(rows, hi), n - 1)
        return self.offset[rows] + first, self.offset[rows] + np.maximum(last, first) + 1

    def bounds(self, rows: IntArray, lo: FloatArray, hi: FloatArray, *,
               headings: bool = False) -> FloatArray:
        """Bounding boxes ``(n, 4)`` (xmin, ymin, xmax, ymax) of the path pieces ``[lo, hi]``
        (with bracketing vertices); with ``headings``, two more columns: the smallest and largest
        unwrapped heading over the piece."""
        a, b = self._ranges(rows, lo, hi)
        idx = np.empty(2 * len(a), dtype=np.int64)
        idx[0::2], idx[1::2] = a, b
        out = np.empty((len(a), 6 if headings else 4))
        out[:, 0] = np.minimum.reduceat(self.x, idx)[0::2]
        out[:, 1] = np.minimum.reduceat(self.y, idx)[0::2]
        out[:, 2] = np.maximum.reduceat(self.x, idx)[0::2]
        out[:, 3] = np.maximum.reduceat(self.y, idx)[0::2]
        if headings:
            out[:, 4] = np.minimum.reduceat(self.h, idx)[0::2]
            out[:, 5] = np.maximum.reduceat(self.h, idx)[0::2]
        return out

    def poses(self, rows: IntArray, p: FloatArray) -> FloatArray:
        """Poses ``(n, 3)`` at arc lengths inside the paths (``AgentPath.state`` arithmetic)."""
        self._fresh()
        n = self.n_vertices[rows]
        i = self.offset[rows] + clip(self.count(rows, p) - 1, 0, n - 2)
        last = self.offset[rows] + n - 1
        s0 = self.s[i]
        dp, ds = p - s0, self.s[i + 1] - s0
        at_end = p >= self.s[last]
        out = np.empty((len(rows), 3))
        for col, arr in enumerate((self.x, self.y, self.h)):
            v0 = arr[i]
            out[:, col] = np.where(at_end, arr[last], (arr[i + 1] - v0) / ds * dp + v0)
        out[:, 2] = principal_angle(out[:, 2])
        return out

    def vertex(self, rows: IntArray, idx: IntArray) -> FloatArray:
        """Vertices ``(n, 2)`` by index within their row."""
        self._fresh()
        f = self.offset[rows] + idx
        return cols(self.x[f], self.y[f])

    def runs(self, rows: IntArray, idx: IntArray) -> IntArray:
        """Straight-run ids of segments by index within their row."""
        self._fresh()
        return self.run[self.offset[rows] + idx]


# ------------------------------------------------------------------------------- occupancy
class Occupancy:
    """Every agent's occupancy entry: its snapped box (before its first update) or its projected
    footprint, as parameters with lazily built polygons (``part0`` the footprint's path piece or
    the box, ``part1`` the footprint's box or empty) and a bounding box."""

    def __init__(self, n: int) -> None:
        self.is_footprint = np.zeros(n, dtype=bool)
        self.start = np.zeros(n)
        self.end = np.zeros(n)
        self.pose = np.zeros((n, 3))
        self.version = np.zeros(n, dtype=np.int64)  # path version the footprint was made on
        self.paths: list[AgentPath | None] = [None] * n
        self.part0: ObjArray = np.full(n, None, dtype=object)
        self.part1: ObjArray = np.full(n, None, dtype=object)
        self.bbox = np.zeros((n, 4))

    def copy(self) -> Occupancy:
        out = Occupancy.__new__(Occupancy)
        for name in ("is_footprint", "start", "end", "pose", "version", "part0", "part1", "bbox"):
            setattr(out, name, getattr(self, name).copy())
        out.paths = list(self.paths)
        return out


def box_gap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance between axis-aligned boxes ``(n, 4)`` (0 where they overlap): a lower bound of
    the distance between any shapes inside them."""
    gx = np.maximum(0.0, np.maximum(b[:, 0] - a[:, 2], a[:, 0] - b[:, 2]))
    gy = np.maximum(0.0, np.maximum(b[:, 1] - a[:, 3], a[:, 1] - b[:, 3]))
    return np.hypot(gx, gy)
