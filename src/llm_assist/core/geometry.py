"""Vectorised SE2 geometry: angles, frames, oriented boxes and their shapely polygons."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.indices import SE2Index

FloatArray = npt.NDArray[np.float64]


def wrap_angle(angle: npt.ArrayLike) -> FloatArray:
    """Wrap angles to (-pi, pi] with ``atan2(sin, cos)``."""
    a = np.asarray(angle, dtype=np.float64)
    return np.arctan2(np.sin(a), np.cos(a))


def principal_angle(angle: npt.ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi) with ``((a + pi) mod 2pi) - pi`` (nuPlan's ``principal_value``)."""
    a = np.asarray(angle, dtype=np.float64)
    return np.mod(a + np.pi, 2.0 * np.pi) - np.pi


def wrap_angle_scalar(angle: float) -> float:
    """:func:`wrap_angle` of one angle, as a Python float."""
    return float(wrap_angle(angle))


def principal_angle_scalar(angle: float) -> float:
    """:func:`principal_angle` of one angle, as a Python float."""
    return float(principal_angle(angle))


def rotation_matrices(heading: npt.ArrayLike) -> FloatArray:
    """Rotation matrices ``(..., 2, 2)`` for headings ``(...)``."""
    h = np.asarray(heading, dtype=np.float64)
    c, s = np.cos(h), np.sin(h)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def to_local(points: npt.ArrayLike, origin: npt.ArrayLike) -> FloatArray:
    """Express global points ``(..., 2)`` in the frame of one pose ``origin`` (3,)."""
    p = np.asarray(points, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    d = p - o[:2]
    c, s = np.cos(o[SE2Index.HEADING]), np.sin(o[SE2Index.HEADING])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def to_global(points: npt.ArrayLike, origin: npt.ArrayLike) -> FloatArray:
    """Express local points ``(..., 2)`` of the frame ``origin`` (3,) in the global frame."""
    p = np.asarray(points, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    c, s = np.cos(o[SE2Index.HEADING]), np.sin(o[SE2Index.HEADING])
    return np.stack(
        [o[0] + c * p[..., 0] - s * p[..., 1], o[1] + s * p[..., 0] + c * p[..., 1]], -1
    )


def poses_to_local(poses: npt.ArrayLike, origin: npt.ArrayLike) -> FloatArray:
    """Express global poses ``(..., 3)`` in the frame of ``origin`` (3,)."""
    p = np.asarray(poses, dtype=np.float64)
    xy = to_local(p[..., :2], origin)
    h = wrap_angle(p[..., SE2Index.HEADING] - np.asarray(origin, dtype=np.float64)[2])
    return np.concatenate([xy, h[..., None]], -1)


_CORNER_LON = np.array([1.0, -1.0, -1.0, 1.0])[:, None]
_CORNER_LAT = np.array([1.0, 1.0, -1.0, -1.0])[:, None]
"""Signs of the half-length and half-width vectors at the corners FL, RL, RR, FR ``(4, 1)``."""


def box_corners(
    poses: npt.ArrayLike, length_m: npt.ArrayLike, width_m: npt.ArrayLike
) -> FloatArray:
    """Corners ``(..., 4, 2)`` of oriented boxes, in the order FL, RL, RR, FR.

    Args:
        poses: Box **centre** poses ``(..., 3)``.
        length_m: Box lengths, broadcastable to ``poses[..., 0]``.
        width_m: Box widths, broadcastable to ``poses[..., 0]``.
    """
    p = np.asarray(poses, dtype=np.float64)
    half_l = np.asarray(length_m, dtype=np.float64) / 2.0
    half_w = np.asarray(width_m, dtype=np.float64) / 2.0
    h = p[..., SE2Index.HEADING]
    c, s = np.cos(h), np.sin(h)
    # Half-extent vectors along the heading (lon) and to its left (lat), each (..., 1, 2).
    shape = np.broadcast_shapes(h.shape, half_l.shape, half_w.shape)
    lon = np.empty((*shape, 1, 2))
    lat = np.empty((*shape, 1, 2))
    np.multiply(c, half_l, out=lon[..., 0, 0])
    np.multiply(s, half_l, out=lon[..., 0, 1])
    np.multiply(-s, half_w, out=lat[..., 0, 0])
    np.multiply(c, half_w, out=lat[..., 0, 1])
    # (centre +- lon) +- lat per corner; multiplying by +-1 is exact, so these are the floats
    # of the four explicit sums.
    return (p[..., None, :2] + _CORNER_LON * lon) + _CORNER_LAT * lat


def corners_to_polygons(corners: npt.ArrayLike) -> npt.NDArray[np.object_]:
    """Shapely polygons ``(...)`` from corner arrays ``(..., 4, 2)`` (shapely 2, vectorised)."""
    return shapely.polygons(np.asarray(corners, dtype=np.float64))


def box_polygons(
    poses: npt.ArrayLike, length_m: npt.ArrayLike, width_m: npt.ArrayLike
) -> npt.NDArray[np.object_]:
    """Shapely polygons ``(...)`` of oriented boxes given centre poses ``(..., 3)``."""
    return corners_to_polygons(box_corners(poses, length_m, width_m))


def polyline_headings(points: npt.ArrayLike) -> FloatArray:
    """Vertex headings of a polyline ``(N, 2)``: each points to the next vertex, the last copies
    the previous one (nuPlan's ``compute_linestring_heading``)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return np.zeros(len(p))
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.append(h, h[-1])


def relative_angle(poses: npt.ArrayLike, points: npt.ArrayLike) -> FloatArray:
    """Angle in [0, pi] between each pose's heading and the direction to a point (broadcast)."""
    p = np.asarray(poses, dtype=np.float64)
    q = np.asarray(points, dtype=np.float64)
    d = q[..., :2] - p[..., :2]
    norm = np.hypot(d[..., 0], d[..., 1])
    h = p[..., SE2Index.HEADING]
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = (np.cos(h) * d[..., 0] + np.sin(h) * d[..., 1]) / norm
    return np.arccos(np.clip(np.nan_to_num(cosang, nan=1.0), -1.0, 1.0))
