"""Box kernels and PDMPath against shapely / SciPy (the reference's libraries)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.pdm.boxes import (
    OrientedBoxes,
    box_corners_from_rear_axle,
    box_distance_scalar,
    boxes_intersect,
    overlapping_aabb_pairs,
    segment_intersects_box,
)
from llm_assist.planners.pdm.paths import PDMPath


def test_ego_box_geometry_vector() -> None:
    """§12: rear axle at the origin, heading 0."""
    center, corners = box_corners_from_rear_axle(np.zeros(3), PACIFICA.rear_axle_to_center_m,
                                                 PACIFICA.half_length_m, PACIFICA.half_width_m)
    np.testing.assert_allclose(center, [1.461, 0.0], atol=1e-12)
    np.testing.assert_allclose(corners, [[4.049, 1.1485], [-1.127, 1.1485], [-1.127, -1.1485],
                                         [4.049, -1.1485]], atol=1e-12)


def _random_boxes(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(-3, 3, n)])
    return poses, rng.uniform(0.5, 5.0, n), rng.uniform(0.3, 2.5, n)


def test_box_predicates_equal_shapely() -> None:
    pa, la, wa = _random_boxes(4000, 1)
    pb, lb, wb = _random_boxes(4000, 2)
    ca, cb = box_corners(pa, la, wa), box_corners(pb, lb, wb)
    sa, sb = shapely.polygons(ca), shapely.polygons(cb)
    a = OrientedBoxes(pa[:, 0], pa[:, 1], pa[:, 2], la / 2, wa / 2)
    b = OrientedBoxes(pb[:, 0], pb[:, 1], pb[:, 2], lb / 2, wb / 2)
    want_hit = shapely.intersects(sa, sb)
    assert 0.05 < want_hit.mean() < 0.95
    np.testing.assert_array_equal(a.intersects(b), want_hit)
    np.testing.assert_array_equal(boxes_intersect(ca, cb), want_hit)
    want_d = shapely.distance(sa, sb)
    np.testing.assert_allclose(a.distance(b), want_d, atol=1e-12)
    scalar = [box_distance_scalar(pa[i, 0], pa[i, 1], np.cos(pa[i, 2]), np.sin(pa[i, 2]),
                                  la[i] / 2, wa[i] / 2, pb[i, 0], pb[i, 1], np.cos(pb[i, 2]),
                                  np.sin(pb[i, 2]), lb[i] / 2, wb[i] / 2) for i in range(300)]
    np.testing.assert_allclose(scalar, want_d[:300], atol=1e-12)
    seg = shapely.linestrings(np.stack([ca[:, 0], ca[:, 3]], 1))
    np.testing.assert_array_equal(segment_intersects_box(ca[:, 0], ca[:, 3], cb),
                                  shapely.intersects(seg, sb))


def test_broad_phases_find_every_overlap() -> None:
    rng = np.random.default_rng(4)
    pa, _, _ = _random_boxes(1500, 5)
    pb, lb, wb = _random_boxes(80, 6)
    layer_a, layer_b = rng.integers(0, 4, 1500), rng.integers(0, 4, 80)
    a = OrientedBoxes(pa[:, 0], pa[:, 1], pa[:, 2], 2.588, 1.1485)
    b = OrientedBoxes(pb[:, 0], pb[:, 1], pb[:, 2], lb / 2, wb / 2)
    sa = shapely.polygons(box_corners(pa, 5.176, 2.297))
    sb = shapely.polygons(box_corners(pb, lb, wb))
    truth = shapely.intersects(sa[:, None], sb[None, :]) & (layer_a[:, None] == layer_b[None, :])
    i, j = overlapping_aabb_pairs(a, layer_a, b, layer_b)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    assert set(zip(*np.nonzero(truth), strict=True)) <= got



def _wiggly_path(seed: int, duplicates: bool = True) -> PDMPath:
    rng = np.random.default_rng(seed)
    th = np.cumsum(rng.normal(0, 0.1, 200))
    xy = np.cumsum(np.stack([np.cos(th), np.sin(th)], -1) * rng.uniform(0.2, 2.0, (200, 1)), 0)
    h = np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0]))
    poses = np.column_stack([xy, np.append(h, h[-1])])
    if duplicates:  # joint vertices repeated with the next lane's heading, as in a centerline
        poses = np.insert(poses, [50, 120], poses[[50, 120]] + [0.0, 0.0, 0.3], axis=0)
    return PDMPath(poses)


def test_projection_equals_shapely() -> None:
    path = _wiggly_path(0)
    rng = np.random.default_rng(1)
    pts = np.vstack([path.poses[rng.integers(0, len(path), 3000), :2] + rng.normal(0, 3, (3000, 2)),
                     rng.uniform(-200, 300, (40, 2)), path.poses[:20, :2]])
    want = shapely.line_locate_point(path.linestring, shapely.points(pts))
    np.testing.assert_allclose(path.project(pts), want, atol=1e-9)
    _, d = path.project_with_distance(pts)
    np.testing.assert_allclose(d, shapely.distance(path.linestring, shapely.points(pts)),
                               atol=1e-9)


def test_interpolation_matches_scipy_interp1d_with_duplicate_vertices() -> None:
    from scipy.interpolate import interp1d

    path = _wiggly_path(2)
    f = interp1d(path.progress, path.unwrapped, axis=0)
    s = np.random.default_rng(3).uniform(0.0, path.length, 2000)
    got = path.interpolate(s)
    want = f(np.clip(s, 1e-5, path.length))
    want[:, 2] = np.arctan2(np.sin(want[:, 2]), np.cos(want[:, 2]))
    np.testing.assert_allclose(got, want, atol=1e-9)
    for q in s[:200]:
        np.testing.assert_allclose(path.interpolate_one(float(q)), path.interpolate(q), atol=1e-9)
    np.testing.assert_allclose(path.interpolate([-5.0, 1e9]),
                               [path.interpolate(1e-5), path.poses[-1]], atol=1e-12)


def test_substring_uses_path_vertices() -> None:
    path = PDMPath(np.column_stack([np.arange(11.0), np.zeros(11), np.zeros(11)]))
    assert np.asarray(path.substring(2.5, 6.5).coords)[:, 0].tolist() == [3.0, 4.0, 5.0, 6.0]
    short = path.substring(2.2, 2.8)  # fewer than 2 vertices: the exact substring
    assert np.asarray(short.coords)[:, 0].tolist() == pytest.approx([2.2, 2.8])
    off = path.offset(1.0)
    np.testing.assert_allclose(off.poses[:, 1], 1.0)
