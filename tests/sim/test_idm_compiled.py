"""The compiled reactive-agent update equals the numpy reference (waves with shapely polygons):
same observations bit for bit and the same leads, on a dense built-in scene, one whose bent
footprints make the pass stop for GEOS buffers, and a red stop line; and the compiled polygon
predicates equal shapely's on buffered paths."""

from __future__ import annotations

import inspect
import sys

import numpy as np
import pytest
import shapely

from llm_assist.core.indices import AgentIndex, TrafficLightStatus
from llm_assist.core.jit import numpy_reference
from llm_assist.core.polygon_kernels import polygon_distance, polygon_intersects
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.agents import idm_compiled
from llm_assist.sim.agents.idm import IDMAgents
from llm_assist.sim.agents.idm_compiled import fixed_boxes
from llm_assist.sim.agents.idm_kernel import NEW_CURVED, NEW_CURVED_BUILT, NEW_RECT
from llm_assist.sim.agents.idm_table_kernel import entry_table, pass_table
from llm_assist.world.scenario import Scenario
from tests.sim.scenes import road_scenario

G, R = TrafficLightStatus.GREEN, TrafficLightStatus.RED


def _scene(name: str) -> Scenario:
    if name == "red_stop_line":
        return road_scenario(vehicles=[("car", 40.0, 0.0, 10.0), ("car2", 20.0, 0.0, 10.0)],
                             light=[G] * 25 + [R] * 125)
    return generate_scenario(name, 0, seed=100)


@pytest.mark.parametrize(("name", "steps"), [("near_multiple_vehicles", 25),
                                             ("high_magnitude_speed", 25),
                                             ("red_stop_line", 60)])
def test_compiled_agents_equal_the_numpy_reference(name: str, steps: int) -> None:
    scenario = _scene(name)
    fast, ref = IDMAgents(record_updates=True), IDMAgents(record_updates=True)
    fast.reset(scenario)
    ref.reset(scenario)
    leads: set[str | None] = set()
    for k in range(1, steps + 1):
        ego = scenario.ego_states[scenario.index(k - 1)]
        fast.update(k - 1, k, ego)
        with numpy_reference():
            ref.update(k - 1, k, ego)
        a, b = fast.observation(), ref.observation()
        assert a.tokens == b.tokens
        np.testing.assert_array_equal(a.states, b.states, err_msg=f"iteration {k}")
        assert fast.last_updates == ref.last_updates, f"iteration {k}"
        leads.update(u.lead_id for u in fast.last_updates)
    assert len(leads - {None}) > 0  # the scenes have leads
    if name == "red_stop_line":
        assert "stop_line_sl0" in leads


def test_a_pass_stopped_by_a_buffer_with_holes_rolls_back(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """Where a bent footprint's buffer has holes, the pass's state writes are undone and the
    numpy path runs: the same observations as the reference."""
    real = idm_compiled._exterior
    stopped = []

    def holes_in_footprints(polys):  # type: ignore[no-untyped-def]
        if sys._getframe(1).f_code.co_name == "step":  # the footprints' buffers
            stopped.append(1)
            return None
        return real(polys)

    monkeypatch.setattr(idm_compiled, "_exterior", holes_in_footprints)
    scenario = generate_scenario("high_magnitude_speed", 0, seed=100)
    fast, ref = IDMAgents(record_updates=True), IDMAgents(record_updates=True)
    fast.reset(scenario)
    ref.reset(scenario)
    for k in range(1, 16):
        ego = scenario.ego_states[scenario.index(k - 1)]
        fast.update(k - 1, k, ego)
        with numpy_reference():
            ref.update(k - 1, k, ego)
        np.testing.assert_array_equal(fast.observation().states, ref.observation().states,
                                      err_msg=f"iteration {k}")
        assert fast.last_updates == ref.last_updates, f"iteration {k}"
    assert stopped


def test_polygon_predicates_equal_shapely_on_buffered_paths() -> None:
    rng = np.random.default_rng(7)
    for _ in range(150):
        pts = np.cumsum(rng.normal(0, 1.5, (rng.integers(2, 12), 2)), axis=0)
        a = shapely.buffer(shapely.LineString(pts), rng.uniform(0.5, 1.5), cap_style="flat")
        centre = pts[rng.integers(len(pts))] + rng.normal(0, 3, 2)
        b = shapely.Polygon(centre + rng.normal(0, 1.2, (4, 2))).convex_hull
        if a.geom_type != "Polygon" or len(a.interiors) or b.geom_type != "Polygon":
            continue
        ra, rb = np.asarray(a.exterior.coords), np.asarray(b.exterior.coords)
        assert polygon_intersects(ra, rb) == shapely.intersects(a, b)
        assert polygon_intersects(rb, ra) == shapely.intersects(a, b)
        assert polygon_distance(ra, rb) == shapely.distance(a, b)


def test_polygon_predicates_equal_shapely_on_small_rings() -> None:
    """Rings of at most one chunk of segments (boxes, straight footprints) take the short path."""
    rng = np.random.default_rng(11)
    for _ in range(400):
        rings = []
        for _ in range(2):
            centre = rng.normal(0, 4, 2)
            if rng.random() < 0.5:  # an oriented box, as the agents' footprints
                h, half = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 3.0, 2)
                u, v = np.array([np.cos(h), np.sin(h)]) * half[0], np.array([-np.sin(h), np.cos(h)]) * half[1]
                pts = centre + np.array([u + v, -u + v, -u - v, u - v])
            else:
                pts = centre + rng.normal(0, 2, (rng.integers(3, 9), 2))
            rings.append(shapely.Polygon(pts).convex_hull)
        a, b = rings
        if a.geom_type != "Polygon" or b.geom_type != "Polygon":
            continue
        ra, rb = np.asarray(a.exterior.coords), np.asarray(b.exterior.coords)
        assert polygon_intersects(ra, rb) == shapely.intersects(a, b)
        assert polygon_distance(ra, rb) == shapely.distance(a, b)
        assert polygon_distance(rb, ra) == shapely.distance(b, a)


@pytest.mark.parametrize("name", ["near_multiple_vehicles", "high_magnitude_speed"])
def test_compiled_box_bounds_equal_the_numpy_ones(name: str, monkeypatch: pytest.MonkeyPatch
                                                  ) -> None:
    """The compiled broad phase, fixed boxes and footprint boxes equal ``AgentShapes``' bit for
    bit."""
    real = idm_compiled.prepare
    names = list(inspect.signature(real.py_func).parameters)
    seen = []

    def both(*args):  # type: ignore[no-untyped-def]
        a = dict(zip(names, args, strict=True))
        inputs = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in a.items()}
        out = real(*args)
        if out[1] or out[2]:  # stopped at the range and route checks
            return out
        near, cover, fixed_corners, fixed_bbox = out[3:7]
        i = inputs
        ref_near, ref_cover = agents._shapes.near_entries(
            i["act"], i["progress"], i["velocity"], i["start"], i["end"], i["old_bbox"],
            i["bounded"], fixed_bbox, i["tspan"], i["accel_max"], i["headway"])
        np.testing.assert_array_equal(near, ref_near)
        np.testing.assert_array_equal(cover, ref_cover)
        pose = np.vstack([i["ego"][None, :], i["objects"][:, :3]])
        length = np.concatenate([[i["ego_length"]], i["objects"][:, AgentIndex.LENGTH]])
        width = np.concatenate([[i["ego_width"]], i["objects"][:, AgentIndex.WIDTH]])
        with numpy_reference():
            ref_corners, ref_bbox = fixed_boxes(pose, length, width)
        np.testing.assert_array_equal(fixed_corners, ref_corners)
        np.testing.assert_array_equal(fixed_bbox, ref_bbox)
        seen.append(int(near.sum()))
        return out

    monkeypatch.setattr(idm_compiled, "prepare", both)
    scenario = generate_scenario(name, 0, seed=100)
    agents = IDMAgents()
    agents.reset(scenario)
    for k in range(1, 21):
        agents.update(k - 1, k, scenario.ego_states[scenario.index(k - 1)])
        occ = agents._occ.copy()
        act = np.flatnonzero(agents._active)
        agents._shapes.footprint_bounds(occ, act, agents._pose)
        np.testing.assert_array_equal(agents._occ.bbox[act], occ.bbox[act], err_msg=f"update {k}")
    assert sum(seen) > 0


def test_compiled_fixed_boxes_equal_the_numpy_ones() -> None:
    rng = np.random.default_rng(3)
    pose = np.column_stack([rng.normal(0, 300, 500), rng.normal(0, 300, 500),
                            rng.uniform(-10, 10, 500)])
    length, width = rng.uniform(0.3, 20, 500), rng.uniform(0.3, 4, 500)
    corners, bbox = fixed_boxes(pose, length, width)
    with numpy_reference():
        ref_corners, ref_bbox = fixed_boxes(pose, length, width)
    np.testing.assert_array_equal(corners, ref_corners)
    np.testing.assert_array_equal(bbox, ref_bbox)


def test_ring_tables_equal_the_numpy_assembly() -> None:
    """``pass_table`` / ``entry_table`` against the numpy concatenation they replace."""
    rng = np.random.default_rng(5)
    n_agents = 9
    act = np.array([0, 2, 3, 5, 8], dtype=np.int64)
    entry_cnt = np.zeros((n_agents, 2), dtype=np.int64)
    entry_cnt[act, 0] = rng.integers(5, 30, len(act))
    entry_cnt[act[::2], 1] = 5
    entry_off = np.zeros((n_agents, 2), dtype=np.int64)
    entry_off.ravel()[:] = np.cumsum(entry_cnt.ravel()) - entry_cnt.ravel()
    entry_xy = rng.normal(size=(int(entry_cnt.sum()), 2))
    rows = np.array([1, 3, 4], dtype=np.int64)
    corr_cnt = np.array([5, 17, 5], dtype=np.int64)
    corr_off = np.cumsum(corr_cnt) - corr_cnt
    corr_xy = rng.normal(size=(int(corr_cnt.sum()), 2))
    fixed = rng.normal(size=(4, 4, 2))
    stops = [rng.normal(size=(c, 2)) for c in (5, 8)]
    stop_cnt = np.array([5, 8], dtype=np.int64)
    xy, off, cnt, old_ring, corridor, fixed_ring, stop_ring = pass_table(
        entry_xy, entry_off, entry_cnt, act, rows, corr_xy, corr_off, corr_cnt, fixed,
        np.concatenate(stops), stop_cnt)
    closed = np.concatenate([fixed, fixed[:, :1]], axis=1)

    def ring(i: int) -> np.ndarray:
        return xy[off[i]:off[i] + cnt[i]]

    for r, k in enumerate(act.tolist()):
        e0 = entry_xy[entry_off[k, 0]:entry_off[k, 0] + entry_cnt[k, 0]]
        np.testing.assert_array_equal(ring(old_ring[r, 0]), e0)
        assert (old_ring[r, 1] >= 0) == (entry_cnt[k, 1] > 0)
    for i, r in enumerate(rows.tolist()):
        np.testing.assert_array_equal(ring(corridor[r]), corr_xy[corr_off[i]:corr_off[i] + corr_cnt[i]])
    assert set(np.flatnonzero(corridor >= 0).tolist()) == set(rows.tolist())
    for i in range(len(fixed)):
        np.testing.assert_array_equal(ring(fixed_ring[i]), closed[i])
    for i, stop in enumerate(stops):
        np.testing.assert_array_equal(ring(stop_ring[i]), stop)

    kind = np.array([NEW_RECT, NEW_CURVED_BUILT, NEW_CURVED, NEW_RECT, NEW_CURVED_BUILT])
    quads = rng.normal(size=(len(act), 2, 5, 2))
    curved_cnt = np.array([0, 12, 0, 0, 7], dtype=np.int64)
    curved_off = np.cumsum(curved_cnt) - curved_cnt
    curved = rng.normal(size=(int(curved_cnt.sum()), 2))
    xy, off, cnt = entry_table(n_agents, act, kind, quads, curved, curved_off, curved_cnt)
    for r, k in enumerate(act.tolist()):
        part0 = xy[off[k, 0]:off[k, 0] + cnt[k, 0]]
        want = (quads[r, 0] if kind[r] == NEW_RECT else curved[curved_off[r]:curved_off[r] + curved_cnt[r]]
                if kind[r] == NEW_CURVED_BUILT else np.zeros((0, 2)))
        np.testing.assert_array_equal(part0, want)
        np.testing.assert_array_equal(xy[off[k, 1]:off[k, 1] + cnt[k, 1]], quads[r, 1])
    assert not cnt[np.setdiff1d(np.arange(n_agents), act)].any()


class _NoRouteMemo(IDMAgents):
    """Reference: the route checks redone at every update."""

    def update(self, iteration: int, next_iteration: int, ego_state: np.ndarray) -> None:
        self._light_key = None
        super().update(iteration, next_iteration, ego_state)


def test_route_checks_skipped_while_the_lights_hold_change_nothing() -> None:
    scenario = generate_scenario("starting_straight_traffic_light_intersection_traversal", 0,
                                 seed=100)
    fast, ref = IDMAgents(record_updates=True), _NoRouteMemo(record_updates=True)
    fast.reset(scenario)
    ref.reset(scenario)
    stuck = 0
    for k in range(1, min(90, scenario.num_iterations - 1)):
        ego = scenario.ego_states[scenario.index(k - 1)]
        fast.update(k - 1, k, ego)
        ref.update(k - 1, k, ego)
        np.testing.assert_array_equal(fast.observation().states, ref.observation().states)
        assert fast.last_updates == ref.last_updates
        stuck += int(fast._stuck.sum())
    assert stuck > 0  # the scene has agents at a route end that cannot extend
