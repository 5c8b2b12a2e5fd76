"""Behaviour of the traffic simulation: IDM following, stops, lights, conflicts, pedestrians."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from llm_assist.core.geometry import box_polygons
from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.scenarios.builtin import collisions, maps, shapes, traffic, traffic_sim
from llm_assist.scenarios.builtin.compose import Ctx
from llm_assist.scenarios.builtin.map_builder import MapBuilder
from llm_assist.scenarios.builtin.traffic import Driver, Hold, Vehicle, Walk

T = 170
DRV = Driver(accel_mps2=1.5, decel_mps2=2.0, headway_s=1.5, min_gap_m=2.0, speed_factor=1.0)


def _straight(length: float = 400.0) -> Path:
    return Path(shapes.line((0.0, 0.0), (length, 0.0), 1.0))


def _veh(token: str, path: Path, s: float, v: float, limit: float = 12.0, **kw: object) -> Vehicle:
    return Vehicle(token=token, path=path, speed_limit_mps=np.full(len(path.xy), limit),
                   length_m=4.5, width_m=1.9, s_m=s, v_mps=v, driver=kw.pop("driver", DRV),
                   **kw)  # type: ignore[arg-type]


def _run(vehicles, fixed=(), ids=(), status=None, lane_map=None):
    st = status if status is not None else np.zeros((T, 0), np.int8)
    return traffic_sim.simulate(vehicles, list(fixed), ids, st, T, lane_map=lane_map)


def _front_gap(res, i: int, j: int) -> np.ndarray:
    """Bumper gap from vehicle i to vehicle j ahead (same straight path)."""
    st = res.states
    return (st[:, j, 0] - st[:, j, 3] / 2) - (st[:, i, 0] + st[:, i, 3] / 2)


def test_stops_behind_a_static_obstacle() -> None:
    path = _straight()
    obstacle = traffic.static_object("car", ObjectType.VEHICLE, (90.0, 0.0, 0.0), 4.5, 1.9, T)
    res = _run([_veh("a", path, 10.0, 12.0)], [obstacle])
    gap = (90.0 - 2.25) - (res.states[:, 0, 0] + 2.25)
    assert gap.min() > 0.5
    assert res.v[-1, 0] < 0.05
    assert gap[-1] == pytest.approx(DRV.min_gap_m, abs=1.0)
    assert res.a.min() >= -DRV.max_brake_mps2 - 1e-9


def test_follows_a_slower_leader_at_the_idm_gap() -> None:
    path = _straight(500.0)
    lead = _veh("lead", path, 60.0, 8.0, max_speed_mps=8.0)
    res = _run([_veh("f", path, 20.0, 8.0), lead])
    gap = _front_gap(res, 0, 1)
    assert gap.min() > 1.0
    # Near equilibrium: v ~ v_lead and gap ~ s0 + v T (the free term keeps it a bit larger).
    assert res.v[-1, 0] == pytest.approx(8.0, abs=0.3)
    expected = DRV.min_gap_m + 8.0 * DRV.headway_s
    assert expected * 0.9 < gap[-1] < expected * 1.6


def test_reaches_and_keeps_its_desired_speed() -> None:
    res = _run([_veh("a", _straight(600.0), 0.0, 0.0, limit=10.0)])
    assert res.v.max() <= 10.0 + 1e-6
    assert res.v[-1, 0] > 9.0
    assert np.all(np.diff(res.s[:, 0]) >= 0.0)


def test_curve_speed_cap() -> None:
    xy = shapes.from_curvature((0.0, 0.0, 0.0), [60, 10, 60, 10, 200], [0, 0, 0.05, 0.05, 0, 0])
    drv = Driver(lat_accel_mps2=2.0, anticipation_mps2=1.0)
    res = _run([_veh("a", Path(xy), 0.0, 12.0, limit=15.0, driver=drv)])
    kappa = np.abs(np.interp(res.s[:, 0], Path(xy).s, np.abs(Path(xy).curvature())))
    lat = kappa * res.v[:, 0] ** 2
    assert lat.max() < 2.0 * 1.25  # the cap is met to within the tracking lag of the IDM


def _light_setup(status_code: int):
    b = MapBuilder("lights")
    ix = maps.add_intersection(b, "x", lanes_in=1, lanes_out=1, lane_width_m=3.5,
                               arm_length_m={a: 120.0 for a in maps.ARMS}, speed_limit_mps=12.0,
                               signalised=True)
    m = b.build()
    ctx = Ctx(np.random.default_rng(0), m)
    conn = ix.connectors[("S", "N")][0]
    lanes = [m.lanes[conn].incoming[0], conn, m.lanes[conn].outgoing[0]]
    v = ctx.vehicle(lanes, 60.0, 11.0, driver=DRV)
    ids = tuple(m.traffic_light_connectors)
    status = np.full((T, len(ids)), status_code, np.int8)
    return m, v, ids, status, lanes


def test_stops_at_a_red_light_and_goes_on_green() -> None:
    m, v, ids, status, _lanes = _light_setup(TrafficLightStatus.RED)
    stop_s = v.light_stops[0][0]
    col = ids.index(v.light_stops[0][1])
    status[110:, col] = TrafficLightStatus.GREEN
    res = _run([v], ids=ids, status=status, lane_map=m)
    front = res.s[:, 0] + v.length_m / 2
    assert front[:110].max() < stop_s
    assert res.v[100, 0] < 0.05
    assert front[-1] > stop_s + 10.0  # it left once the light turned green


def test_commits_on_yellow_when_too_close_to_stop() -> None:
    m, v, ids, status, _ = _light_setup(TrafficLightStatus.GREEN)
    stop_s = v.light_stops[0][0]
    col = ids.index(v.light_stops[0][1])
    # Yellow when the front is ~8 m from the line at 11 m/s (needs > 7 m/s^2 to stop).
    k = round((stop_s - 8.0 - (60.0 + v.length_m / 2)) / 11.0 / 0.1)
    status[k:k + 30, col] = TrafficLightStatus.YELLOW
    status[k + 30:, col] = TrafficLightStatus.RED
    res = _run([v], ids=ids, status=status, lane_map=m)
    assert res.s[-1, 0] > stop_s + 20.0
    assert res.v.min() > 9.0


def test_yields_to_a_pedestrian_on_its_path() -> None:
    path = _straight()
    walk = Walk(Path(shapes.line((120.0, -8.0), (120.0, 8.0), 0.5)), 1.0, 1.0)
    ped = traffic.pedestrian("ped", walk, T)
    res = _run([_veh("a", path, 20.0, 11.0)], [ped])
    car = box_polygons(res.states[:, 0, :3], 4.5, 1.9)
    peds = box_polygons(ped.states[:, :3], 0.6, 0.6)
    assert not np.any(shapely.intersects(car, peds) & ped.valid)
    assert res.v[:, 0].min() < 1.0  # it had to (nearly) stop
    # Its front reaches the crossing only after the pedestrian has left its corridor.
    k_front = int(np.argmax(res.states[:, 0, 0] + 2.25 > 119.7))
    assert k_front > 0 and abs(ped.states[k_front, 1]) > 1.9
    assert res.s[-1, 0] > 130.0  # and went on afterwards


def test_crossing_vehicles_take_turns() -> None:
    b = MapBuilder("cross")
    ix = maps.add_intersection(b, "x", lanes_in=1, lanes_out=1, lane_width_m=3.5,
                               arm_length_m={a: 100.0 for a in maps.ARMS}, speed_limit_mps=10.0,
                               signalised=False)
    m = b.build()
    ctx = Ctx(np.random.default_rng(1), m)
    vs = []
    for arm, out in (("S", "N"), ("W", "E")):
        conn = ix.connectors[(arm, out)][0]
        lanes = [m.lanes[conn].incoming[0], conn, m.lanes[conn].outgoing[0]]
        vs.append(ctx.vehicle(lanes, 70.0, 9.0, driver=DRV))
    res = _run(vs, lane_map=m)
    assert not collisions.colliding_pairs(res.states, res.alive, 0.2)
    assert res.s[-1, 0] > 140.0 and res.s[-1, 1] > 140.0
    # Exactly one of them had to slow down markedly.
    slowed = [res.v[:, k].min() < 6.0 for k in range(2)]
    assert sum(slowed) == 1


def test_hold_and_stop_sign() -> None:
    path = _straight()
    held = _veh("h", path, 30.0, 0.0, holds=(Hold(40.0, 6.0),))
    signed = _veh("s", Path(shapes.line((0.0, 10.0), (400.0, 10.0), 1.0)), 20.0, 10.0,
                  stop_signs=((80.0, 2.0),))
    res = _run([held, signed])
    assert res.s[59, 0] < 40.0 - 2.25 + 0.01  # still before its hold point at 5.9 s
    assert res.s[-1, 0] > 50.0
    front = res.s[:, 1] + 2.25
    stopped = np.flatnonzero(res.v[:, 1] < 0.2)
    assert len(stopped) >= 20  # dwelled 2 s
    assert front[stopped].max() < 80.0
    assert res.s[-1, 1] > 90.0


def test_box_overlaps_matches_shapely() -> None:
    rng = np.random.default_rng(0)
    a = np.zeros((400, 7))
    b = np.zeros((400, 7))
    for arr in (a, b):
        arr[:, :2] = rng.uniform(-4, 4, (400, 2))
        arr[:, 2] = rng.uniform(-np.pi, np.pi, 400)
        arr[:, 3] = rng.uniform(0.5, 5, 400)
        arr[:, 4] = rng.uniform(0.5, 2.5, 400)
    ours = collisions.box_overlaps(a, b)
    pa = box_polygons(a[:, :3], a[:, AgentIndex.LENGTH], a[:, AgentIndex.WIDTH])
    pb = box_polygons(b[:, :3], b[:, AgentIndex.LENGTH], b[:, AgentIndex.WIDTH])
    theirs = shapely.intersects(pa, pb)
    assert 50 < ours.sum() < 350
    np.testing.assert_array_equal(ours, theirs)


def test_simulation_is_deterministic() -> None:
    path = _straight()
    vs = [_veh("a", path, 10.0, 10.0), _veh("b", path, 40.0, 7.0, max_speed_mps=7.0)]
    r1, r2 = _run(vs), _run(vs)
    np.testing.assert_array_equal(r1.states, r2.states)
