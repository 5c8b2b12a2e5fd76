"""The compiled strict point-in-ring test (``core.ring_kernels``) against shapely's
``contains_xy``, and the drivable-area masks with it against the masks from shapely alone
(``drivable.EXACT_IN_KERNEL``), bit for bit.

The points are where the test is hard: on and next to edges (offsets down to 1e-12 m and below
the orientation filter's reach), on vertices, at a vertex's y (the half-open edge rule), on
horizontal and vertical edges, on lanes and car parks of built-in maps, and on zigzag rings
with repeated vertices.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.core.jit import compiled_enabled
from llm_assist.core.ring_kernels import INSIDE, UNDECIDED, locate_in_ring, ring_strips
from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner, drivable
from llm_assist.planners.pdm.drivable import DrivableAreaMap
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.simulator import run_simulation
from tests.planners.pdm.test_kernels import _box_points, _truncate

MAP_SCENES = ("near_multiple_vehicles", "starting_left_turn", "changing_lane",
              "starting_straight_traffic_light_intersection_traversal")


def _zigzag(rng: np.random.Generator) -> shapely.Polygon:
    """A star-shaped ring with repeated vertices and exactly horizontal / vertical edges."""
    n = int(rng.integers(5, 40))
    angle = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    radius = rng.uniform(2.0, 30.0, n)
    xy = np.stack([radius * np.cos(angle), radius * np.sin(angle)], -1) + rng.uniform(-500, 500, 2)
    xy = np.round(xy, int(rng.integers(0, 4)))  # coarse coordinates: axis-parallel edges
    xy = np.insert(xy, int(rng.integers(0, n)), xy[int(rng.integers(0, n))], axis=0)[: n + 1]
    return shapely.Polygon(xy)


def _polygons() -> list[shapely.Polygon]:
    rng = np.random.default_rng(11)
    out = [shapely.box(30, -5, 60, 4), shapely.Polygon([(0, 0), (40, 2), (38, 9), (1, 7)]),
           shapely.Point(20, 5).buffer(6.0), shapely.Polygon([(0, 0), (4, 0), (4, 0), (4, 3),
                                                             (2, 3), (2, 1), (0, 1)])]
    out += [p for p in (_zigzag(rng) for _ in range(40)) if p.is_valid]
    for scene in MAP_SCENES:
        m = generate_scenario(scene, 0, seed=100).map
        out += [lane.polygon for lane in m.lanes.values()][:60]
        out += [a.polygon for areas in m.areas.values() for a in areas.values()][:20]
    return [p for p in out if shapely.get_type_id(p) == shapely.GeometryType.POLYGON
            and shapely.get_num_interior_rings(p) == 0]


def _hard_points(poly: shapely.Polygon, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points on, next to and far from the ring's edges and vertices."""
    ring = shapely.get_coordinates(poly.exterior)
    a, b = ring[:-1], ring[1:]
    i = rng.integers(0, len(a), n)
    t = rng.choice([0.0, 0.5, 1.0, *rng.uniform(0, 1, 5)], n)
    on = a[i] + t[:, None] * (b[i] - a[i])
    d = b[i] - a[i]
    normal = np.stack([-d[:, 1], d[:, 0]], -1) / np.maximum(np.hypot(*d.T), 1e-300)[:, None]
    offset = rng.choice([0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-3, 0.05, -0.5],
                        n)
    pts = on + offset[:, None] * normal
    same_y = np.stack([rng.uniform(*poly.bounds[0::2], n), ring[rng.integers(0, len(ring), n), 1]],
                      -1)  # a vertex's y: the half-open rule
    minx, miny, maxx, maxy = poly.bounds
    inner = rng.uniform([minx, miny], [maxx, maxy], (n, 2))
    return np.concatenate([pts, np.nextafter(pts, np.inf), same_y, ring, inner])


def test_point_in_ring_equals_shapely_contains() -> None:
    rng = np.random.default_rng(3)
    polys = _polygons()
    assert len(polys) > 80
    decided = undecided = inside_count = 0
    for poly in polys:
        ring = np.ascontiguousarray(shapely.get_coordinates(poly.exterior))
        table = ring_strips(ring)
        pts = _hard_points(poly, rng, 400)
        ref = shapely.contains_xy(poly, pts[:, 0], pts[:, 1])
        shapely.prepare(poly)
        np.testing.assert_array_equal(shapely.contains_xy(poly, pts[:, 0], pts[:, 1]), ref)
        got = np.array([locate_in_ring(x, y, *table) for x, y in pts])
        known = got != UNDECIDED
        np.testing.assert_array_equal(got[known] == INSIDE, ref[known])
        decided += int(known.sum())
        undecided += int((~known).sum())
        inside_count += int(ref.sum())
    # Nearly everything is decided, both answers often; the rest goes to GEOS.
    assert undecided < 0.01 * decided and 0.2 * decided < inside_count < 0.8 * decided


def test_strip_table_lists_every_edge_a_point_may_read() -> None:
    rng = np.random.default_rng(5)
    for poly in _polygons()[:80]:
        ring = np.ascontiguousarray(shapely.get_coordinates(poly.exterior))
        y0, scale, starts, edges = ring_strips(ring)
        k = len(starts) - 1
        for i in range(len(ring) - 1):
            lo, hi = sorted((ring[i, 1], ring[i + 1, 1]))
            for y in (lo, hi, *rng.uniform(lo, hi, 3)):
                s = min(int((y - y0) * scale), k - 1) if y > y0 else 0
                listed = edges[starts[s]:starts[s + 1]]
                assert (listed == [*ring[i], *ring[i + 1]]).all(1).any()


def _masks(area: DrivableAreaMap, monkeypatch: pytest.MonkeyPatch, *args: object
           ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    fast = list(area.box_point_masks(*args))  # type: ignore[arg-type]
    monkeypatch.setattr(drivable, "EXACT_IN_KERNEL", False)
    ref = list(area.box_point_masks(*args))  # type: ignore[arg-type]
    monkeypatch.setattr(drivable, "EXACT_IN_KERNEL", True)
    return fast, ref


def test_box_point_masks_equal_the_shapely_masks(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(9)
    polys = np.empty(5, object)
    polys[:] = [shapely.Polygon([(0, 0), (40, 2), (38, 9), (1, 7)]),
                shapely.Point(20, 5).buffer(6.0), shapely.box(30, -5, 60, 4),
                shapely.box(0, 0, 20, 3.5).difference(shapely.box(5, 1, 6, 2)),  # a hole
                shapely.box(40, 0, 60, 3.5)]
    areas = [DrivableAreaMap(tuple("abcde"), polys, np.asarray(shapely.bounds(polys)))]
    for scene in MAP_SCENES[:2]:
        m = generate_scenario(scene, 0, seed=100).map
        ids = list(m.lanes)[:80]
        arr = np.empty(len(ids), object)
        arr[:] = [m.lanes[i].polygon for i in ids]
        areas.append(DrivableAreaMap(tuple(ids), arr,
                                     np.asarray(shapely.bounds(arr))))
    for area in areas:
        minx, miny = area.bounds[:, :2].min(0)
        maxx, maxy = area.bounds[:, 2:].max(0)
        for n_boxes in (50, 3000):
            centers = rng.uniform([minx, miny], [maxx, maxy], (n_boxes, 2))
            heading = rng.choice([0.0, np.pi / 2, *rng.uniform(-np.pi, np.pi, 8)], n_boxes)
            # Box points on polygon vertices and edges: centres offset from ring points.
            ring = shapely.get_coordinates(area.polygons[0].exterior)
            centers[:len(ring)] = ring[:n_boxes] - [2.5, 1.25]
            heading[:len(ring)] = 0.0
            cos_h, sin_h = np.cos(heading), np.sin(heading)
            fast, ref = _masks(area, monkeypatch, centers, cos_h, sin_h, 2.5, 1.25)
            for a, b in zip(fast, ref, strict=True):
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
            assert np.unpackbits(ref[2]).sum() > 0
            # And the numpy path's containment of the same points.
            pts = _box_points(centers, cos_h, sin_h, 2.5, 1.25).reshape(-1, 2)
            assert sum(len(hit) for _, hit in area.containment(pts)) == np.unpackbits(
                fast[2]).sum()


@pytest.mark.parametrize("scene", MAP_SCENES[:3])
def test_closed_loop_equals_the_shapely_path(scene: str, monkeypatch: pytest.MonkeyPatch) -> None:
    assert compiled_enabled()
    s = _truncate(generate_scenario(scene, 0, seed=100), 12)
    fast = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode="nonreactive").history
    monkeypatch.setattr(drivable, "EXACT_IN_KERNEL", False)
    ref = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode="nonreactive").history
    assert fast.ego_states.tobytes() == ref.ego_states.tobytes()
    for a, b in zip(fast.trajectories, ref.trajectories, strict=True):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert fast.planner_reports == ref.planner_reports
