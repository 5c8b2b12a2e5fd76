"""Exact, vectorised geometry of oriented boxes (the hot path of collision, TTC and lead search).

Every ego pose and every tracked object is an oriented rectangle, so the shapely predicates
PDM-Closed evaluates on them (``intersects``, polygon ``distance``, bumper-segment
``intersects``) reduce to closed-form tests that numpy evaluates over whole batches:

* :class:`OrientedBoxes` - batches of rectangles as centre, axis and half sizes, with the
  separating-axis test (touching counts as intersecting, as shapely) and the box distance (0 if
  the boxes intersect, else the smallest corner-to-box distance); :func:`box_distance_scalar`
  is the same distance in plain floats;
* :func:`boxes_intersect`, :func:`segment_intersects_box` - separating-axis tests on corners;
* :func:`overlapping_aabb_pairs` - broad phase: index pairs of boxes on the same integer "layer"
  (the forecast time) whose bounds overlap, found with a uniform grid.

Corners are ``(..., 4, 2)`` in the order FL, RL, RR, FR (``BoxCorner``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import box_corners
from llm_assist.core.jit import compiled_enabled
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm.kernels.scorer import (
    corner_boxes_intersect,
    rear_axle_boxes,
    rear_axle_centers,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]

__all__ = [
    "OrientedBoxes",
    "box_corners_from_rear_axle",
    "box_corners_from_rear_axle_at",
    "box_distance_scalar",
    "boxes_intersect",
    "ego_boxes_from_rear_axle",
    "ego_centers_from_rear_axle",
    "overlapping_aabb_pairs",
    "segment_intersects_box",
]


class OrientedBoxes:
    """A batch of rectangles as centre, unit axis and half sizes (``(B,)`` arrays each).

    The centre/axis form makes the separating-axis test and the box distance closed-form
    elementwise expressions, with no reductions over tiny corner axes.
    """

    __slots__ = ("cos", "half_length", "half_width", "sin", "x", "y")

    def __init__(self, x: FloatArray, y: FloatArray, heading: FloatArray | None,
                 half_length: FloatArray | float, half_width: FloatArray | float, *,
                 cos: FloatArray | None = None, sin: FloatArray | None = None) -> None:
        self.x, self.y = x, y
        if cos is None or sin is None:
            h = np.asarray(heading, np.float64)
            cos, sin = np.cos(h), np.sin(h)
        self.cos, self.sin = cos, sin
        self.half_length = half_length
        self.half_width = half_width

    @staticmethod
    def from_rear_axle(poses: FloatArray, rear_axle_to_center_m: float, half_length_m: float,
                       half_width_m: float) -> OrientedBoxes:
        """Ego boxes from rear-axle poses ``(B, 3)``."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        return OrientedBoxes(poses[:, 0] + rear_axle_to_center_m * c,
                             poses[:, 1] + rear_axle_to_center_m * s, None, half_length_m,
                             half_width_m, cos=c, sin=s)

    def intersects(self, other: OrientedBoxes) -> BoolArray:
        """Separating-axis test, elementwise (touching counts as intersecting)."""
        a, b = self, other
        dx, dy = b.x - a.x, b.y - a.y
        cd = np.abs(a.cos * b.cos + a.sin * b.sin)  # |cos(ha - hb)|
        sd = np.abs(a.sin * b.cos - a.cos * b.sin)  # |sin(ha - hb)|
        da1 = np.abs(dx * a.cos + dy * a.sin)
        da2 = np.abs(dy * a.cos - dx * a.sin)
        db1 = np.abs(dx * b.cos + dy * b.sin)
        db2 = np.abs(dy * b.cos - dx * b.sin)
        sep = da1 > a.half_length + b.half_length * cd + b.half_width * sd
        sep |= da2 > a.half_width + b.half_length * sd + b.half_width * cd
        sep |= db1 > b.half_length + a.half_length * cd + a.half_width * sd
        sep |= db2 > b.half_width + a.half_length * sd + a.half_width * cd
        return ~sep

    def distance(self, other: OrientedBoxes) -> FloatArray:
        """Elementwise Euclidean distance (0 where the boxes intersect).

        For separated rectangles the closest pair of points involves a corner, so the distance
        is the smallest corner-to-box distance, taken both ways.
        """
        d = np.minimum(_corners_to_box(self, other), _corners_to_box(other, self))
        return np.where(self.intersects(other), 0.0, d)


def box_distance_scalar(
    ax: float, ay: float, ac: float, as_: float, al: float, aw: float,
    bx: float, by: float, bc: float, bs: float, bl: float, bw: float,
) -> float:
    """:meth:`OrientedBoxes.distance` of one pair in plain floats (for single-row loops)."""
    dx, dy = bx - ax, by - ay
    cos_d = ac * bc + as_ * bs
    sin_d = as_ * bc - ac * bs
    cd, sd = abs(cos_d), abs(sin_d)
    if not (abs(dx * ac + dy * as_) > al + bl * cd + bw * sd
            or abs(dy * ac - dx * as_) > aw + bl * sd + bw * cd
            or abs(dx * bc + dy * bs) > bl + al * cd + aw * sd
            or abs(dy * bc - dx * bs) > bw + al * sd + aw * cd):
        return 0.0
    best = math.inf
    # Corners of a in b's frame, then corners of b in a's frame (relative heading negated).
    for (px, py, pc, ps, ql, qw, rl, rw, cdn, sdn) in (
        (-dx, -dy, bc, bs, al, aw, bl, bw, cos_d, sin_d),
        (dx, dy, ac, as_, bl, bw, al, aw, cos_d, -sin_d),
    ):
        du = px * pc + py * ps
        dw = py * pc - px * ps
        for sl, sw in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
            u = du + sl * ql * cdn - sw * qw * sdn
            w = dw + sl * ql * sdn + sw * qw * cdn
            eu = max(abs(u) - rl, 0.0)
            ew = max(abs(w) - rw, 0.0)
            d = math.sqrt(eu * eu + ew * ew)
            if d < best:
                best = d
    return best


_SL = np.array([1.0, -1.0, -1.0, 1.0])  # FL, RL, RR, FR along the heading
_SW = np.array([1.0, 1.0, -1.0, -1.0])  # ... and to the left


def _corners_to_box(a: OrientedBoxes, b: OrientedBoxes) -> FloatArray:
    """Smallest distance from a corner of ``a`` to box ``b`` (elementwise)."""
    dx, dy = a.x - b.x, a.y - b.y
    du = dx * b.cos + dy * b.sin
    dw = dy * b.cos - dx * b.sin
    cos_d = a.cos * b.cos + a.sin * b.sin
    sin_d = a.sin * b.cos - a.cos * b.sin
    hl = np.asarray(a.half_length)[..., None] * _SL
    hw = np.asarray(a.half_width)[..., None] * _SW
    u = du[:, None] + hl * cos_d[:, None] - hw * sin_d[:, None]
    w = dw[:, None] + hl * sin_d[:, None] + hw * cos_d[:, None]
    eu = np.maximum(np.abs(u) - np.asarray(b.half_length)[..., None], 0.0)
    ew = np.maximum(np.abs(w) - np.asarray(b.half_width)[..., None], 0.0)
    out: FloatArray = np.sqrt(eu * eu + ew * ew).min(axis=1)
    return out


def box_corners_from_rear_axle(
    poses: FloatArray, rear_axle_to_center_m: float, half_length_m: float, half_width_m: float
) -> tuple[FloatArray, FloatArray]:
    """Ego box centres ``(..., 2)`` and corners ``(..., 4, 2)`` from rear-axle poses ``(..., 3)``.

    Same arithmetic as the reference ``state_array_to_coords_array``.
    """
    centers, corners, _, _ = ego_boxes_from_rear_axle(poses, rear_axle_to_center_m,
                                                      half_length_m, half_width_m)
    return centers, corners


def ego_boxes_from_rear_axle(
    poses: FloatArray, rear_axle_to_center_m: float, half_length_m: float, half_width_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`box_corners_from_rear_axle` with the heading cos and sin ``(...)`` it used
    (``np.cos`` / ``np.sin`` of ``poses[..., 2]``)."""
    h = poses[..., 2]
    c, s = np.cos(h), np.sin(h)
    if compiled_enabled():
        # numpy's trig of the headings serves both of the reference's evaluations (same
        # values, elementwise); the kernel does the arithmetic.
        shape = h.shape
        centers, corners = rear_axle_boxes(
            poses.reshape(-1, poses.shape[-1]), c.reshape(-1), s.reshape(-1),
            float(rear_axle_to_center_m), float(half_length_m), float(half_width_m))
        return centers.reshape(*shape, 2), corners.reshape(*shape, 4, 2), c, s
    cx = poses[..., 0] + rear_axle_to_center_m * c
    cy = poses[..., 1] + rear_axle_to_center_m * s
    corners = box_corners(np.stack([cx, cy, h], -1), 2.0 * half_length_m, 2.0 * half_width_m)
    return np.stack([cx, cy], -1), corners, c, s


def ego_centers_from_rear_axle(poses: FloatArray, cos_h: FloatArray, sin_h: FloatArray,
                               rear_axle_to_center_m: float) -> FloatArray:
    """The centres ``(..., 2)`` of :func:`ego_boxes_from_rear_axle` from the heading cos and sin
    ``(...)`` of rear-axle poses ``(..., >= 2)``, compiled (its corners not made)."""
    shape = poses.shape[:-1]
    centers = rear_axle_centers(poses.reshape(-1, poses.shape[-1]),
                                np.ascontiguousarray(cos_h, np.float64).reshape(-1),
                                np.ascontiguousarray(sin_h, np.float64).reshape(-1),
                                float(rear_axle_to_center_m))
    out: FloatArray = centers.reshape(*shape, 2)
    return out


def box_corners_from_rear_axle_at(poses: FloatArray, cos_h: FloatArray, sin_h: FloatArray,
                                  vehicle: VehicleParameters) -> FloatArray:
    """Corners ``(M, 4, 2)`` of ego boxes at rear-axle poses ``(M, >= 2)`` with their heading
    cos / sin ``(M,)`` (compiled ``box_corners_from_rear_axle``, on given trig values)."""
    _, corners = rear_axle_boxes(np.ascontiguousarray(poses, np.float64),
                                 np.ascontiguousarray(cos_h, np.float64),
                                 np.ascontiguousarray(sin_h, np.float64),
                                 vehicle.rear_axle_to_center_m, vehicle.half_length_m,
                                 vehicle.half_width_m)
    out: FloatArray = corners
    return out


def _separated_on(axis: FloatArray, a: FloatArray, b: FloatArray) -> BoolArray:
    """Whether the projections of point sets ``a (..., n, 2)``, ``b (..., m, 2)`` on ``axis
    (..., 2)`` are disjoint."""
    pa = a[..., 0] * axis[..., None, 0] + a[..., 1] * axis[..., None, 1]
    pb = b[..., 0] * axis[..., None, 0] + b[..., 1] * axis[..., None, 1]
    return (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))


def boxes_intersect(a: FloatArray, b: FloatArray) -> BoolArray:
    """Whether boxes ``a`` and ``b`` (``(..., 4, 2)``, broadcast) share at least one point."""
    a, b = np.broadcast_arrays(a, b)
    if compiled_enabled():
        shape = a.shape[:-2]
        hit: BoolArray = corner_boxes_intersect(
            np.ascontiguousarray(a, np.float64).reshape(-1, 4, 2),
            np.ascontiguousarray(b, np.float64).reshape(-1, 4, 2))
        return hit.reshape(shape)
    sep = np.zeros(a.shape[:-2], dtype=bool)
    for box in (a, b):
        for i, j in ((0, 1), (1, 2)):
            edge = box[..., j, :] - box[..., i, :]
            sep |= _separated_on(edge, a, b)
    return ~sep


def segment_intersects_box(p0: FloatArray, p1: FloatArray, box: FloatArray) -> BoolArray:
    """Whether segments ``p0 -> p1`` (``(..., 2)``) touch boxes ``(..., 4, 2)`` (same shape)."""
    seg = np.stack([p0, p1], -2)
    d = p1 - p0
    normal = np.stack([-d[..., 1], d[..., 0]], -1)
    sep = _separated_on(normal, seg, box)
    for i, j in ((0, 1), (1, 2)):
        sep |= _separated_on(box[..., j, :] - box[..., i, :], seg, box)
    return ~sep


def overlapping_aabb_pairs(
    a: OrientedBoxes,
    layer_a: npt.NDArray[np.integer],
    b: OrientedBoxes,
    layer_b: npt.NDArray[np.integer],
    cell_m: float = 2.0,
) -> tuple[IntArray, IntArray]:
    """Index pairs ``(i, j)`` of boxes on the same layer whose axis-aligned bounds overlap.

    Broad phase for many ``a`` boxes against few ``b`` boxes: every ``b`` box is registered in
    the cells of a uniform grid (per layer) that its bounds, grown by the largest ``a`` half
    extents, cover; each ``a`` box then looks up the one cell holding its centre. The candidate
    pairs are finally filtered by the exact bounds overlap, so the result is exact (touching
    bounds count) and costs ``O(A + registrations + pairs)``.

    Returns:
        ``(i, j)`` index arrays ordered by ``i``.
    """
    empty = np.zeros(0, np.intp)
    if len(a.x) == 0 or len(b.x) == 0:
        return empty, empty
    ahx = a.half_length * np.abs(a.cos) + a.half_width * np.abs(a.sin)
    ahy = a.half_length * np.abs(a.sin) + a.half_width * np.abs(a.cos)
    bhx = b.half_length * np.abs(b.cos) + b.half_width * np.abs(b.sin)
    bhy = b.half_length * np.abs(b.sin) + b.half_width * np.abs(b.cos)
    gx = float(np.max(ahx)) + 1e-9
    gy = float(np.max(ahy)) + 1e-9
    lo_x, hi_x = b.x - bhx - gx, b.x + bhx + gx
    lo_y, hi_y = b.y - bhy - gy, b.y + bhy + gy
    ox, oy = float(lo_x.min()), float(lo_y.min())
    nx = int(np.floor((hi_x.max() - ox) / cell_m)) + 1
    ny = int(np.floor((hi_y.max() - oy) / cell_m)) + 1
    n_layers = int(max(layer_a.max(), layer_b.max())) + 1
    c0x = np.floor((lo_x - ox) / cell_m).astype(np.intp)
    c1x = np.floor((hi_x - ox) / cell_m).astype(np.intp)
    c0y = np.floor((lo_y - oy) / cell_m).astype(np.intp)
    c1y = np.floor((hi_y - oy) / cell_m).astype(np.intp)
    wx, wy = c1x - c0x + 1, c1y - c0y + 1
    count = wx * wy
    jb = np.repeat(np.arange(len(b.x)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    cx = c0x[jb] + k // wy[jb]
    cy = c0y[jb] + k % wy[jb]
    cell = (layer_b[jb].astype(np.intp) * nx + cx) * ny + cy
    n_cells = n_layers * nx * ny
    order = np.argsort(cell, kind="stable")
    reg_b = jb[order]
    table = np.zeros(n_cells + 1, np.intp)  # CSR: registrations of cell c at [table[c], table[c+1])
    np.cumsum(np.bincount(cell, minlength=n_cells), out=table[1:])
    # Look up the cell of every a centre.
    ax_c = np.floor((a.x - ox) / cell_m).astype(np.intp)
    ay_c = np.floor((a.y - oy) / cell_m).astype(np.intp)
    inside = (ax_c >= 0) & (ax_c < nx) & (ay_c >= 0) & (ay_c < ny) & (layer_a < n_layers)
    ia = np.flatnonzero(inside)
    if len(ia) == 0:
        return empty, empty
    key = (layer_a[ia].astype(np.intp) * nx + ax_c[ia]) * ny + ay_c[ia]
    lo = table[key]
    cnt = table[key + 1] - lo
    total = int(cnt.sum())
    if total == 0:
        return empty, empty
    i = np.repeat(ia, cnt)
    pos = np.repeat(lo, cnt) + (np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    j = reg_b[pos]
    keep = (np.abs(a.x[i] - b.x[j]) <= ahx[i] + bhx[j]) & (
        np.abs(a.y[i] - b.y[j]) <= ahy[i] + bhy[j])
    return i[keep], j[keep]
