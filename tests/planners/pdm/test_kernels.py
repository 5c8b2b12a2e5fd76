"""Compiled kernels against their numpy reference (``LLM_ASSIST_NUMPY_REFERENCE``).

The closed-loop check runs the first steps of one scenario of every built-in type in both
simulation modes twice, once per path, and asks for the same ego trajectory (<= 1e-9 m), the
same planned trajectories and the same selected proposal at every step.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from llm_assist.core.jit import NUMPY_REFERENCE_ENV, cache_dir, compiled_enabled, numpy_reference
from llm_assist.planners.pdm import FAITHFUL, PDMClosedPlanner
from llm_assist.planners.pdm.boxes import box_distance_scalar
from llm_assist.planners.pdm.kernels.leads import box_distance, polygon_distance
from llm_assist.scenarios.builtin.suite import ALL_TYPES, generate_scenario
from llm_assist.sim.history import SimulationHistory
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from tests.planners.pdm.leads_check import compare_candidates

ITERATIONS = 5
"""Closed-loop steps per scenario (each planned over the full 8 s horizon)."""


def _truncate(s: Scenario, iterations: int) -> Scenario:
    n = min(s.num_history + iterations, s.num_samples)
    tr, tl = s.tracks, s.traffic_lights
    return dataclasses.replace(
        s, time_us=s.time_us[:n], ego_states=s.ego_states[:n],
        tracks=Tracks(tr.tokens, tr.types, tr.states[:n], tr.valid[:n]),
        traffic_lights=TrafficLights(tl.connector_ids, tl.status[:n]))


@functools.cache
def _sample(scenario_type: str) -> Scenario:
    return _truncate(generate_scenario(scenario_type, 0, seed=100), ITERATIONS)


def _simulate(s: Scenario, mode: str) -> SimulationHistory:
    result = run_simulation(s, PDMClosedPlanner(FAITHFUL), mode=mode)
    assert result.ok, result.error
    return result.history


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["nonreactive", "reactive"])
def test_compiled_matches_numpy_on_the_builtin_suite(mode: str) -> None:
    assert compiled_enabled()
    for scenario_type in ALL_TYPES:
        s = _sample(scenario_type)
        fast = _simulate(s, mode)
        with numpy_reference():
            ref = _simulate(s, mode)
        assert fast.num_samples == ref.num_samples
        np.testing.assert_allclose(fast.ego_states, ref.ego_states, rtol=0, atol=1e-9,
                                   err_msg=scenario_type)
        for a, b in zip(fast.trajectories, ref.trajectories, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=scenario_type)
        picks = [r["best_proposal"] for r in fast.planner_reports]
        assert picks == [r["best_proposal"] for r in ref.planner_reports], scenario_type
        np.testing.assert_allclose(fast.tracks.states[fast.tracks.valid],
                                   ref.tracks.states[ref.tracks.valid], rtol=0, atol=1e-9)


def test_box_distance_kernel_equals_the_scalar_reference() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        a = [*rng.normal(0, 3, 2), rng.uniform(-np.pi, np.pi), *rng.uniform(0.3, 3, 2)]
        b = [*rng.normal(0, 3, 2), rng.uniform(-np.pi, np.pi), *rng.uniform(0.3, 3, 2)]
        args = (a[0], a[1], np.cos(a[2]), np.sin(a[2]), a[3], a[4],
                b[0], b[1], np.cos(b[2]), np.sin(b[2]), b[3], b[4])
        assert box_distance(*args) == box_distance_scalar(*args)


def test_polygon_distance_kernel_matches_shapely() -> None:
    import shapely

    rng = np.random.default_rng(4)
    for _ in range(200):
        ring_a = rng.normal(0, 2, (4, 2)) + rng.normal(0, 4, 2)
        box_a = shapely.Polygon(ring_a).convex_hull
        angles = np.sort(rng.uniform(0, 2 * np.pi, 7))
        radius = rng.uniform(0.5, 3, 7)
        ring_b = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])
        poly_b = shapely.Polygon(ring_b)
        if not box_a.is_valid or not poly_b.is_valid or box_a.geom_type != "Polygon":
            continue
        got = polygon_distance(np.asarray(box_a.exterior.coords), np.asarray(poly_b.exterior.coords))
        assert got == pytest.approx(shapely.distance(box_a, poly_b), abs=1e-12)


def test_workers_load_the_compiled_cache(tmp_path: Path) -> None:
    """A fresh process finds every kernel in the on-disk cache (no recompilation)."""
    code = (
        "from tests.planners.pdm.test_kernels import _warm; import sys; sys.exit(_warm())"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir().parent)}  # the child adds the key
    env.pop(NUMPY_REFERENCE_ENV, None)
    root = Path(__file__).resolve().parents[3]
    env["PYTHONPATH"] = os.pathsep.join([str(root / "src"), str(root)])
    for _attempt in range(2):  # the first run may compile (a cold cache)
        done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=600)
        if done.returncode == 0:
            break
        assert done.returncode == 3, done.stderr
    assert done.returncode == 0, done.stdout + done.stderr


def _record_calls(monkeypatch: pytest.MonkeyPatch, module: Any, name: str
                  ) -> list[tuple[Any, ...]]:
    """Replace ``module.name`` by a wrapper that records each call's arguments (the list fills
    as the code under test runs) and returns what the original returns."""
    calls: list[tuple[Any, ...]] = []
    original = getattr(module, name)

    def spy(*args: Any) -> Any:
        calls.append(args)
        return original(*args)

    monkeypatch.setattr(module, name, spy)
    return calls


def _both_paths(fn: Callable[..., Any], *args: Any) -> tuple[Any, Any]:
    """``fn(*args)`` on the compiled path, then on the numpy reference."""
    fast = fn(*args)
    with numpy_reference():
        ref = fn(*args)
    return fast, ref


def _warm() -> int:
    """Plan one step; 0 when no kernel compiled in this process, 3 when one did."""
    from llm_assist.core import jit

    s = _truncate(generate_scenario("stopping_with_lead", 0, seed=100), 3)
    _simulate(s, "reactive")
    misses = jit.compile_misses()
    print(misses)
    return 0 if not misses else 3


def _box_forecast(rng: np.random.Generator, xy: np.ndarray, heading: np.ndarray,
                  hl: np.ndarray, hw: np.ndarray, stride: int) -> Any:
    """A forecast of ``len(xy)`` random boxes (half lengths ``hl``, half widths ``hw``) for the
    scorer's pair kernels; the velocities are drawn from ``rng``."""
    from llm_assist.planners.pdm.observation import Forecast

    k = len(xy)
    return Forecast(tuple(f"o{i}" for i in range(k)), np.zeros(k, np.int8), np.ones(k, bool),
                    np.zeros((k, 4, 2)), xy, heading, np.hypot(hl, hw), hl, hw,
                    np.cos(heading), np.sin(heading), np.full(k, 3.0),
                    rng.normal(0, 3, (k, 2)), (), np.zeros(0, object), 0.1, stride)


def test_collision_pairs_kernel_equals_numpy() -> None:
    from llm_assist.core.vehicle import VehicleParameters
    from llm_assist.planners.pdm.scorer import _collision_pairs

    rng = np.random.default_rng(5)
    k = 40
    heading = rng.uniform(-np.pi, np.pi, k)
    centers = rng.uniform(-30, 30, (k, 2))
    hl, hw = rng.uniform(0.3, 3, k), rng.uniform(0.3, 1.2, k)
    valid = rng.random(k) < 0.8
    for stride in (1, 2):
        fc = _box_forecast(rng, centers, heading, hl, hw, stride)
        n, t1 = 80, 41
        h = rng.uniform(-np.pi, np.pi, (n, t1))
        ego = rng.uniform(-30, 30, (n, t1, 2))
        speed = rng.uniform(0, 10, (n, t1))
        args = (ego, np.cos(h), np.sin(h), speed, fc, valid, VehicleParameters())
        fast, ref = _both_paths(_collision_pairs, *args)
        assert len(ref[0]) > 50
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_array_equal(a, b)


def test_path_projection_kernel_equals_numpy() -> None:
    from llm_assist.planners.pdm.paths import PDMPath

    rng = np.random.default_rng(6)
    s = np.cumsum(rng.uniform(0.0, 1.0, 300))
    h = np.cumsum(rng.normal(0, 0.05, 300))
    path = PDMPath(np.column_stack([np.cumsum(np.cos(h)), np.cumsum(np.sin(h)), h + 0 * s]))
    pts = rng.uniform(-20, 80, (2000, 2))
    fast = path.project_with_distance(pts)
    with numpy_reference():
        ref = path.project_with_distance(pts)
    np.testing.assert_array_equal(fast[0], ref[0])
    np.testing.assert_array_equal(fast[1], ref[1])


def _box_points(centers: np.ndarray, cos_h: np.ndarray, sin_h: np.ndarray, half_l: float,
                half_w: float) -> np.ndarray:
    """Corners FL, RL, RR, FR and centre ``(..., 5, 2)`` with the rear-axle box arithmetic."""
    lon = np.stack([cos_h, sin_h], -1) * half_l
    lat = np.stack([-sin_h, cos_h], -1) * half_w
    return np.stack([centers + lon + lat, centers - lon + lat, centers - lon - lat,
                     centers + lon - lat, centers], -2)


def test_drivable_containment_kernels_equal_numpy() -> None:
    import shapely

    from llm_assist.planners.pdm.drivable import RASTER_MIN_POINTS, DrivableAreaMap

    polys = np.empty(3, object)
    polys[:] = [shapely.Polygon([(0, 0), (40, 2), (38, 9), (1, 7)]),
                shapely.Point(20, 5).buffer(6.0),
                shapely.box(30, -5, 60, 4)]
    area = DrivableAreaMap(("a", "b", "c"), polys, np.asarray(shapely.bounds(polys)))
    rng = np.random.default_rng(7)
    half_l, half_w = 2.5, 1.25
    for n_boxes in (40, RASTER_MIN_POINTS // 2):  # shapely only; rasters for two
        centers = rng.uniform([-5, -8], [65, 12], (n_boxes, 2))
        heading = rng.uniform(-np.pi, np.pi, n_boxes)
        centers[:3], heading[:3] = [57.5, 2.75], 0.0  # a corner on the vertex (60, 4)
        centers[3] = [31.0, 1.25]  # a centre off the edge x = 30 by a corner's offset
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        offsets, polygon, mask = area.box_point_masks(centers, cos_h, sin_h, half_l, half_w)
        # Weighted (boxes standing for many): the rasters' path, the same masks.
        weighted = area.box_point_masks(centers, cos_h, sin_h, half_l, half_w,
                                        np.full(n_boxes, RASTER_MIN_POINTS))
        for a, b in zip((offsets, polygon, mask), weighted, strict=True):
            np.testing.assert_array_equal(a, b)
        pts = _box_points(centers, cos_h, sin_h, half_l, half_w).reshape(-1, 2)
        ref = area.containment(pts)  # the numpy path
        box = np.repeat(np.arange(n_boxes), np.diff(offsets))
        found = []
        for p in range(3):
            bits = (mask[polygon == p, None] >> np.arange(5)) & 1
            found.append((p, (5 * box[polygon == p, None] + np.arange(5))[bits == 1]))
        assert [p for p, _ in ref] == [0, 1, 2]
        for (p, a), (q, b) in zip(found, ref, strict=True):
            assert p == q
            np.testing.assert_array_equal(np.sort(a), b)
        assert 0 not in ref[2][1] and 4 in ref[2][1]  # the corner on the vertex is not inside


def test_corridor_candidates_kernel_equals_numpy() -> None:
    from llm_assist.core.geometry import box_corners
    from llm_assist.planners.pdm.corridor_leads import CorridorLeads
    from llm_assist.planners.pdm.observation import Forecast
    from llm_assist.planners.pdm.paths import PDMPath

    rng = np.random.default_rng(8)
    h = np.cumsum(rng.normal(0, 0.03, 200))
    center = PDMPath(np.column_stack([np.cumsum(np.cos(h)), np.cumsum(np.sin(h)), h]))
    paths = (center, center.offset(3.5), center.offset(-3.5))
    k = 300
    poses = np.column_stack([rng.uniform(-5, 120, k), rng.uniform(-15, 40, k),
                             rng.uniform(-np.pi, np.pi, k)])
    length, width = rng.uniform(0.5, 5, k), rng.uniform(0.5, 2.2, k)
    corners = box_corners(poses, length, width)
    speed = rng.uniform(0, 8, k) * (rng.random(k) < 0.7)
    dxy = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])]) * speed[:, None]
    fc = Forecast(tuple(f"o{i}" for i in range(k)), np.zeros(k, np.int8), speed > 0, corners,
                  poses[:, :2].copy(), poses[:, 2].copy(), np.hypot(length, width) / 2,
                  length / 2, width / 2, np.cos(poses[:, 2]), np.sin(poses[:, 2]), speed, dxy,
                  (), np.zeros(0, object), 0.1, 2)
    start = np.array([float(p.project(np.array([2.0, 0.0]))) for p in paths])

    def leads() -> CorridorLeads:
        return CorridorLeads(paths, start, fc, {"o3", "o7"}, 12.0, 1.1485,
                             FAITHFUL.sampling, FAITHFUL.idm, FAITHFUL.quirks)

    found, _ = compare_candidates(leads, len(paths))
    assert found > 100


def test_ego_area_kernels_equal_numpy() -> None:
    import shapely

    from llm_assist.core.vehicle import VehicleParameters
    from llm_assist.planners.pdm.drivable import DrivableAreaMap
    from llm_assist.planners.pdm.scorer import ego_areas, ego_box_areas

    polys = np.empty(4, object)
    polys[:] = [shapely.box(0, 0, 50, 3.5), shapely.box(0, 3.5, 50, 7),
                shapely.Polygon([(40, -2), (70, -2), (70, 9), (45, 9)]),
                shapely.Point(25, 3.5).buffer(4.0)]
    area = DrivableAreaMap(("a", "b", "c", "d"), polys, np.asarray(shapely.bounds(polys)))
    vehicle = VehicleParameters()
    half_l, half_w = vehicle.half_length_m, vehicle.half_width_m
    rng = np.random.default_rng(9)
    for n in (7, 5000):  # shapely only; the raster for the large sets
        centers = np.stack([rng.uniform(-5, 75, (n, 11)), rng.uniform(-3, 10, (n, 11))], -1)
        heading = rng.normal(0, 0.3, (n, 11)) + np.pi * (rng.random((n, 11)) < 0.2)
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        on_route = np.array([True, False, True, False])
        fast = ego_box_areas(centers, cos_h, sin_h, vehicle, area, on_route)
        pts = _box_points(centers, cos_h, sin_h, half_l, half_w)
        ref = ego_areas(pts[..., :4, :], centers, area, on_route)  # the numpy path
        np.testing.assert_array_equal(fast, ref)
        assert fast.any(axis=(0, 1)).all() and not fast.all(axis=(0, 1)).any()


def test_ttc_pairs_kernel_equals_numpy() -> None:
    from llm_assist.core.vehicle import VehicleParameters
    from llm_assist.planners.pdm.scorer import _ttc_pairs

    rng = np.random.default_rng(10)
    k = 30
    heading = rng.uniform(-np.pi, np.pi, k)
    hl, hw = rng.uniform(0.3, 3, k), rng.uniform(0.3, 1.2, k)
    n, t1 = 40, 41
    states = np.zeros((n, t1, 11))
    states[..., 2] = rng.uniform(-np.pi, np.pi, (n, t1))
    speed = rng.uniform(0, 10, (n, t1)) * (rng.random((n, t1)) < 0.9)
    centers = rng.uniform(-30, 30, (n, t1, 2))
    cos_h, sin_h = np.cos(states[..., 2]), np.sin(states[..., 2])
    offsets = np.asarray(FAITHFUL.scorer.ttc_future_steps, np.intp)
    valid = rng.random(k) < 0.8
    for spread_y in (30.0, 4.0):  # objects everywhere, or in a band the far boxes skip
        xy = rng.uniform([-30, -spread_y], [30, spread_y], (k, 2))
        fc = _box_forecast(rng, xy, heading, hl, hw, 2)
        args = (states, centers, speed, cos_h, sin_h, offsets, fc, valid, VehicleParameters(),
                FAITHFUL.scorer, 0.1)
        fast, ref = _both_paths(_ttc_pairs, *args)
        assert len(ref[0]) > 50
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_array_equal(a, b)


def test_driving_direction_kernel_equals_numpy() -> None:
    from llm_assist.planners.pdm.scorer import driving_direction_scores

    rng = np.random.default_rng(13)
    n, t1 = 400, 41
    centers = np.cumsum(rng.normal(0, 1.2, (n, t1, 2)), axis=1)
    oncoming = rng.random((n, t1)) < rng.uniform(0, 1, (n, 1))  # from never to always
    oncoming[:20] = True
    oncoming[20:40] = False
    centers[40, 7, 0] = np.nan  # NaN step: worst NaN, score 0
    seen: set[float] = set()
    for c, o in ((centers, oncoming), (centers[:, :1], oncoming[:, :1])):
        fast, ref = _both_paths(driving_direction_scores, c, o, FAITHFUL.scorer)
        np.testing.assert_array_equal(fast, ref)
        seen |= set(fast.tolist())
    assert seen == {0.0, 0.5, 1.0}


def test_unique_rows_kernel_equals_numpy() -> None:
    from llm_assist.planners.pdm.kernels.scorer import unique_rows

    rng = np.random.default_rng(14)
    rows = rng.normal(0, 1, (300, 7))[rng.integers(0, 60, 300)]
    rows[5, 2] = -0.0 * rows[5, 2]  # bitwise distinct from its twins (signed zero, NaN)
    rows[7] = np.nan
    first, inverse = unique_rows(rows.view(np.uint64))
    _, ref_first, ref_inverse = np.unique(rows.view(np.uint64), axis=0, return_index=True,
                                          return_inverse=True)
    order = np.argsort(ref_first)  # distinct rows in order of their first occurrence
    np.testing.assert_array_equal(first, ref_first[order])
    np.testing.assert_array_equal(inverse, np.argsort(order)[ref_inverse.ravel()])


def test_sweep_scores_with_repeated_proposals_equal_numpy() -> None:
    from llm_assist.planners.pdm.sweep import SweepSpec, evaluate_sweep
    from tests.planners.pdm.roads import ego_state, planner_input, straight_road, traffic

    road = straight_road(length_a_m=300.0, length_b_m=300.0)
    planner = PDMClosedPlanner(FAITHFUL)
    planner.initialize(road.initialization())
    inp = planner_input(ego_state(60.0), traffic(30, 60.0, seed=3))
    spec = SweepSpec(lateral_offsets=(-1.0, 1.0), speed_limit_fraction=(0.4, 1.0),
                     min_gap_to_lead_agent=(0.5, 1.0, 2.0), headway_time=(1.0, 2.0),
                     accel_max=(1.0, 2.0))
    fast = evaluate_sweep(planner, inp, spec).scores
    with numpy_reference():
        ref = evaluate_sweep(planner, inp, spec).scores
    states = np.ascontiguousarray(evaluate_sweep(planner, inp, spec).simulated)
    assert len(np.unique(states.reshape(len(states), -1), axis=0)) < len(states)  # repeats
    for f in dataclasses.fields(ref):
        np.testing.assert_array_equal(getattr(fast, f.name), getattr(ref, f.name), f.name)


def test_tracker_kernel_copies_repeated_proposals(monkeypatch: pytest.MonkeyPatch) -> None:
    from llm_assist.planners.pdm import kernels
    from llm_assist.planners.pdm.config import BicycleConfig, TrackerConfig
    from llm_assist.planners.pdm.kernels import tracker
    from llm_assist.planners.pdm.simulation import simulate_proposals

    monkeypatch.setattr(kernels, "DEDUPLICATE", False)  # the repeats reach the kernel
    rng = np.random.default_rng(15)
    heading = np.cumsum(rng.normal(0, 0.02, (12, 41)), axis=1)
    speed = rng.uniform(2, 12, (12, 1))
    xy = np.cumsum(0.1 * speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1),
                   axis=1)
    ref = np.concatenate([xy, heading[..., None]], -1)[rng.integers(0, 12, 40)]
    calls = []
    run = tracker.track_proposals
    monkeypatch.setattr(tracker, "track_proposals", lambda *a: calls.append(a) or run(*a))
    x0 = np.zeros(11)
    x0[3] = 8.0
    got = simulate_proposals(ref, x0, 0.1, 3.089, TrackerConfig(), BicycleConfig())
    ref_b, v_ref, ksum, stop_ref, x0_, consts, _ = calls[0]
    for b in range(len(ref)):  # each proposal alone: nothing to copy
        one = np.zeros((1, *got.shape[1:]))
        one[:, 0] = x0_
        run(ref_b[b:b + 1].copy(), v_ref[:, b:b + 1].copy(), ksum[:, :, b:b + 1].copy(),
            stop_ref[:, b:b + 1].copy(), x0_, consts, one)
        np.testing.assert_array_equal(got[b], one[0])
    assert (tracker._repeats(ref_b, v_ref, ksum, stop_ref) >= 0).sum() > 10  # copies made


def test_corner_box_intersection_kernel_equals_numpy() -> None:
    from llm_assist.core.geometry import box_corners
    from llm_assist.planners.pdm.boxes import boxes_intersect

    rng = np.random.default_rng(11)
    poses = np.column_stack([rng.uniform(-8, 8, (400, 2)), rng.uniform(-np.pi, np.pi, 400)])
    b = box_corners(poses, rng.uniform(0.5, 5, 400), rng.uniform(0.5, 2.5, 400))
    a = box_corners(np.array([[0.0, 0.0, 0.3]]), 4.6, 1.9)
    b[0] = box_corners(np.array([[4.6 * np.cos(0.3), 4.6 * np.sin(0.3), 0.3]]), 4.6, 1.9)[0]
    for pair in ((a, b), (b, b[::-1]), (b[:, None], b[None, :50])):
        fast, ref = _both_paths(boxes_intersect, *pair)
        np.testing.assert_array_equal(fast, ref)
        assert fast.any() and not fast.all()


def test_rear_axle_box_kernel_equals_numpy() -> None:
    from llm_assist.planners.pdm.boxes import box_corners_from_rear_axle

    rng = np.random.default_rng(12)
    states = rng.normal(0, 30, (20, 41, 11))
    for poses in (states[..., :3], states[3, 7, :3].copy()):
        fast, ref = _both_paths(box_corners_from_rear_axle, poses, 1.461, 2.588, 1.1485)
        for a, b in zip(fast, ref, strict=True):
            assert a.shape == b.shape
            np.testing.assert_array_equal(a, b)


def test_collision_scores_kernel_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The collision verdict kernel against the numpy tail it replaced, bit for bit: on random
    boxes (every verdict branch) and on the first hits of a built-in scenario's and the dense
    test road's planning steps."""
    from llm_assist.core.vehicle import VehicleParameters
    from llm_assist.planners.pdm import scorer
    from llm_assist.planners.pdm.config import ScorerConfig
    from tests.planners.pdm.roads import ego_state, planner_input, straight_road, traffic

    original = scorer._collision_scores
    calls = _record_calls(monkeypatch, scorer, "_collision_scores")
    _simulate(_truncate(generate_scenario("near_multiple_vehicles", 0, seed=100), 3), "reactive")
    road = straight_road(length_a_m=300.0, length_b_m=300.0)
    planner = PDMClosedPlanner(FAITHFUL)
    planner.initialize(road.initialization())
    for step in range(6):  # the benchmark's dense traffic: first hits at most steps
        planner.compute_trajectory(planner_input(ego_state(60.0 + step),
                                                 traffic(50, 60.0 + step, seed=1), iteration=step))
    assert sum(len(c[6]) > 0 for c in calls) >= 3

    rng = np.random.default_rng(11)
    k = 40
    heading = rng.uniform(-np.pi, np.pi, k)
    fc = _box_forecast(rng, rng.uniform(-30, 30, (k, 2)), heading, rng.uniform(0.3, 3, k),
                       rng.uniform(0.3, 1.2, k), 2)
    fc = dataclasses.replace(fc, is_agent=rng.random(k) < 0.7,
                             speeds=np.where(rng.random(k) < 0.3, 0.0, 3.0),
                             corners=rng.uniform(-30, 30, (k, 4, 2)))
    n, t1 = 80, 41
    states = np.zeros((n, t1, 11))
    states[..., :2] = rng.uniform(-30, 30, (n, t1, 2))
    states[..., 2] = rng.uniform(-np.pi, np.pi, (n, t1))
    cos_h, sin_h = np.cos(states[..., 2]), np.sin(states[..., 2])
    speed = np.where(rng.random((n, t1)) < 0.2, 0.0, 5.0)
    m = 60
    pn, pt, pk = rng.integers(0, n, m), rng.integers(0, t1, m), rng.integers(0, k, m)
    calls.append((states, None, cos_h, sin_h, speed, rng.random((n, t1)) < 0.3, pn, pt, pk, fc,
                  VehicleParameters(), ScorerConfig()))
    for args in calls:
        fast, ref = _both_paths(original, *args)
        for a, b in zip(fast, ref, strict=True):
            assert np.array_equal(a, b)
    assert 0.0 < float(np.mean(fast[0] < 1.0)) < 1.0  # both verdicts on the random boxes


def test_comfort_kernels_equal_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The comfort checks' rounding, bounds and heading unwrap in kernels against the numpy
    path, bit for bit: on the states scored in a built-in scenario's planning steps and on
    random states straddling every bound (headings across +-pi, a NaN row)."""
    from llm_assist.core.indices import EgoIndex
    from llm_assist.planners.pdm import comfort, scorer
    from llm_assist.planners.pdm.config import ScorerConfig
    from llm_assist.planners.pdm.kernels.comfort import unwrapped_headings

    seen: list[np.ndarray] = []
    original = comfort.comfort_checks

    def spy(states: np.ndarray, *args: Any, **kwargs: Any) -> np.ndarray:
        seen.append(states)
        out: np.ndarray = original(states, *args, **kwargs)
        return out

    monkeypatch.setattr(scorer, "comfort_checks", spy)
    _simulate(_truncate(generate_scenario("starting_left_turn", 0, seed=100), 3), "nonreactive")
    assert seen
    rng = np.random.default_rng(17)
    states = np.zeros((60, 41, 11))
    for col, scale in ((EgoIndex.ACCELERATION_X, 3.0), (EgoIndex.ACCELERATION_Y, 3.0)):
        states[..., col] = np.cumsum(rng.normal(0, scale / 4, (60, 41)), axis=1)
    states[..., EgoIndex.HEADING] = np.cumsum(rng.normal(0, 0.4, (60, 41)), axis=1) % (
        2 * np.pi) - np.pi
    states[7, 5, EgoIndex.ACCELERATION_X] = np.nan
    seen.append(states)
    cfg = ScorerConfig().comfort
    for s in seen:
        unwrapped = np.empty(s.shape[:2])
        unwrapped_headings(np.ascontiguousarray(s), int(EgoIndex.HEADING), unwrapped)
        h = s[..., EgoIndex.HEADING]
        turns = np.cumsum(np.round(np.diff(h, axis=-1) / (2.0 * np.pi)), axis=-1) * (2.0 * np.pi)
        assert np.array_equal(unwrapped, np.concatenate([h[:, :1], h[:, 1:] - turns], axis=1))
        for window in (True, False):
            fast, ref = _both_paths(functools.partial(original, yaw_default_window=window), s,
                                    0.1, cfg)
            assert np.array_equal(fast, ref)
    assert 0.0 < float(np.mean(fast)) < 1.0
    assert not fast[:, 0].all() and not fast[:, 4].all()


def test_ttc_scores_kernel_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The TTC verdict kernel (and the map query it leaves to numpy) against the numpy tail it
    replaced, bit for bit: on the first TTC hits of built-in planning steps (an intersection
    among them) and on random hits of those steps' states on their maps."""
    from llm_assist.planners.pdm import scorer
    from tests.planners.pdm.roads import ego_state, planner_input, straight_road, traffic

    original = scorer._ttc_scores
    calls = _record_calls(monkeypatch, scorer, "_ttc_scores")
    for scenario_type in ("near_multiple_vehicles", "starting_left_turn"):
        _simulate(_truncate(generate_scenario(scenario_type, 0, seed=100), 3), "reactive")
    road = straight_road(length_a_m=300.0, length_b_m=300.0)
    planner = PDMClosedPlanner(FAITHFUL)
    planner.initialize(road.initialization())
    for step in range(6):
        planner.compute_trajectory(planner_input(ego_state(60.0 + step),
                                                 traffic(50, 60.0 + step, seed=1), iteration=step))
    assert sum(len(c[2]) > 0 for c in calls) >= 3
    rng = np.random.default_rng(23)
    for c in calls[:: max(1, len(calls) // 6)]:  # random hits on a few steps' states and maps
        states, fc = c[0], c[6]
        n, t1 = states.shape[:2]
        m = 80
        calls.append((states, rng.random((n, t1)) < 0.3, rng.integers(0, n, m),
                      rng.integers(0, t1, m), rng.integers(0, 10, m),
                      rng.integers(0, max(fc.num_boxes, 1), m) if fc.num_boxes else
                      np.zeros(0, np.intp), *c[6:]))
    infractions = 0
    for args in calls:
        if len(args[2]) != len(args[5]):
            continue  # a step without objects: no random hits
        fast, ref = _both_paths(original, *args)
        for a, b in zip(fast, ref, strict=True):
            assert np.array_equal(a, b)
        infractions += int((fast[0] == 0.0).sum())
    assert infractions > 0
