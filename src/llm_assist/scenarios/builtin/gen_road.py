"""Built-in generators on roads: leads, speeds, curves, crowds, lane changes, kerbside, crossings."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import shapely

from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import lane_paths, maps, shapes, traffic
from llm_assist.scenarios.builtin.compose import (
    NUM_SAMPLES,
    T0_S,
    Ctx,
    Spec,
)
from llm_assist.scenarios.builtin.expert import LaneChange, build_ego_path
from llm_assist.scenarios.builtin.gen_kit import (
    FRONT_M,
    _corridor_entry_time,
    _crosswalk_road,
    _fwd_lane,
    _lane_width,
    _limit,
    _neighbour_traffic,
    _oncoming,
    _parked,
    _register,
    _road,
    _road_point,
    _seq_len,
    _with_connectors,
)
from llm_assist.scenarios.builtin.map_builder import MapBuilder
from llm_assist.scenarios.builtin.traffic import CAREFUL, Hold, Vehicle, Walk
from llm_assist.world.map import Layer


# ================================================================================= road types
@_register("following_lane_with_lead")
def following_lane_with_lead(rng: np.random.Generator) -> Spec:
    """Cruising behind a slower lead vehicle in the same lane (straight or gently curved)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35, 40))
    n_fwd = int(rng.integers(1, 3))
    if rng.uniform() < 0.5:
        ref = maps.straight_ref(440.0)
    else:
        k = float(rng.uniform(1 / 400, 1 / 150)) * float(rng.choice([-1.0, 1.0]))
        ref = shapes.from_curvature((0.0, 0.0, 0.0), [100, 60, 120, 60, 100],
                                    [0, 0, k, k, 0, 0], 1.0)
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    ego = build_ego_path(ctx.m, lanes)
    v_lead = float(rng.uniform(0.6, 0.85)) * limit
    v0 = v_lead + float(rng.uniform(0.0, 1.5))
    s0 = 25.0
    lead_gap = float(rng.uniform(8.0, 16.0)) + 1.2 * v0
    lead = ctx.vehicle(lanes, s0 + FRONT_M + lead_gap + 2.5, v_lead, essential=True,
                       driver=ctx.driver(speed_factor=v_lead / limit))
    vehicles = [lead]
    vehicles += ctx.stream(lanes, lead.s_m + 30.0, _seq_len(ctx, lanes) - 5.0,
                           spacing=(30.0, 80.0), max_count=3)
    vehicles += _neighbour_traffic(ctx, road, [lane_idx], 420.0)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "the ego follows a slower lead vehicle in its lane",
                vehicles=vehicles)


@_register("behind_long_vehicle")
def behind_long_vehicle(rng: np.random.Generator) -> Spec:
    """Following a bus or a truck (10-16 m long) in the ego lane."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(420.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    v_lead = float(rng.uniform(0.5, 0.8)) * limit
    v0 = v_lead + float(rng.uniform(-0.5, 1.0))
    s0 = 30.0
    size = ctx.long_size()
    gap = float(rng.uniform(6.0, 12.0)) + 1.0 * v0
    truck = ctx.vehicle(lanes, s0 + FRONT_M + gap + size[0] / 2, v_lead, size=size,
                        essential=True, prefix="truck",
                        driver=ctx.driver(speed_factor=v_lead / limit, accel_mps2=0.9),
                        max_speed_mps=v_lead)
    vehicles = [truck]
    vehicles += _neighbour_traffic(ctx, road, [lane_idx], 400.0, long_share=0.15)
    vehicles += _oncoming(ctx, road, long_share=0.15)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, max(v0, 0.0),
                "the ego follows a long vehicle (bus or truck) in its lane", vehicles=vehicles)


@_register("high_magnitude_speed")
def high_magnitude_speed(rng: np.random.Generator) -> Spec:
    """Fast driving on a wide arterial (45-55 mph) near the speed limit."""
    ctx = Ctx(rng)
    limit = _limit(rng, (45, 50, 55))
    n_fwd = int(rng.integers(2, 4))
    k = float(rng.uniform(-1 / 1500, 1 / 1500))
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [200, 300, 200], [0, k, k, 0], 1.0)
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit, shoulder_m=1.0)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    v0 = 0.93 * limit
    s0 = 20.0
    drv = replace(CAREFUL, speed_factor=0.95, headway_s=1.6)
    vehicles: list[Vehicle] = []
    if rng.uniform() < 0.6:  # a lead far ahead at a similar speed
        vehicles.append(ctx.vehicle(lanes, s0 + float(rng.uniform(55.0, 80.0)),
                                    0.97 * limit, driver=ctx.driver(speed_factor=1.0)))
    for j in range(n_fwd):
        if j == lane_idx:
            continue
        seq = _fwd_lane(ctx, road, j)
        vehicles += ctx.stream(seq, 0.0, _seq_len(ctx, seq) - 5.0, spacing=(30.0, 70.0),
                               driver=ctx.driver(speed_factor=float(rng.uniform(0.9, 1.0))))
    vehicles += _oncoming(ctx, road, spacing=(40.0, 90.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego drives close to the speed limit on a fast multi-lane road",
                ego_driver=drv, vehicles=vehicles)


@_register("high_lateral_acceleration")
def high_lateral_acceleration(rng: np.random.Generator) -> Spec:
    """A bend of 25-60 m radius taken briskly (lateral acceleration up to about 3 m/s^2)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (30, 35, 40))
    radius = float(rng.uniform(25.0, 60.0))
    angle = float(rng.uniform(np.deg2rad(60), np.deg2rad(130)))
    sign = float(rng.choice([-1.0, 1.0]))
    kappa = sign / radius
    arc = radius * angle
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [90.0, 20.0, arc, 20.0, 200.0],
                                [0, 0, kappa, kappa, 0, 0], 0.5)
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    drv = replace(CAREFUL, lat_accel_mps2=float(rng.uniform(2.8, 3.3)), speed_factor=0.97)
    v0 = 0.9 * limit
    s0 = float(rng.uniform(15.0, 40.0))
    # Traffic stays clear of the ego through the bend: a box extrapolated straight along its
    # heading (as nuPlan's TTC does) would otherwise "meet" the neighbours there.
    vehicles = ctx.stream(lanes, s0 + 90.0, _seq_len(ctx, lanes) - 5.0, spacing=(40.0, 90.0),
                          max_count=2)
    for j in range(n_fwd):
        if j != lane_idx:
            seq = _fwd_lane(ctx, road, j)
            vehicles += ctx.stream(seq, s0 + 80.0, _seq_len(ctx, seq) - 5.0, spacing=(30.0, 60.0))
    if sign > 0:  # in a right bend, straight-ahead extrapolation runs into oncoming lanes
        vehicles += _oncoming(ctx, road, spacing=(60.0, 120.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes, smooth_m=1.0), s0, v0,
                f"the ego takes a {radius:.0f} m radius bend briskly", ego_driver=drv,
                vehicles=vehicles, details={"bend_radius_m": round(radius, 2)})


@_register("low_magnitude_speed")
def low_magnitude_speed(rng: np.random.Generator) -> Spec:
    """Crawling in congested traffic (the queue ahead moves at 1-2.5 m/s)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(300.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    crawl = float(rng.uniform(1.0, 2.5))
    s0 = 40.0
    v0 = crawl
    vehicles: list[Vehicle] = []
    for j in range(n_fwd):
        seq = _fwd_lane(ctx, road, j)
        head = float(rng.uniform(110.0, 150.0))
        # The jam head crawls; everyone behind it follows at the crawling speed.
        s = head
        first = True
        while s > 5.0 and len(vehicles) < 40:
            size = ctx.car_size()
            centre = s - size[0] / 2
            if j == lane_idx and centre - size[0] / 2 < s0 + FRONT_M + 3.0 + 2 * crawl \
                    and centre + size[0] / 2 > s0 - PACIFICA.rear_length_m - 3.0:
                s = s0 - PACIFICA.rear_length_m - 4.0 - 1.5 * crawl
                continue
            kw: dict[str, object] = {"max_speed_mps": crawl * float(rng.uniform(0.9, 1.1))} \
                if first else {}
            vehicles.append(ctx.vehicle(seq, centre, crawl, size=size, **kw))  # type: ignore[arg-type]
            first = False
            s = centre - size[0] / 2 - float(rng.uniform(3.0, 4.5)) - 1.5 * crawl
    vehicles += _oncoming(ctx, road, spacing=(10.0, 40.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego crawls along in congested traffic", vehicles=vehicles)


@_register("near_multiple_vehicles")
def near_multiple_vehicles(rng: np.random.Generator) -> Spec:
    """Dense traffic on a multi-lane road: many vehicles within 30 m of the ego."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    n_fwd = int(rng.integers(2, 4))
    n_bwd = int(rng.integers(2, 4))
    road = _road(ctx, maps.straight_ref(360.0), n_fwd, n_bwd, limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    speed = float(rng.uniform(0.35, 0.7)) * limit
    s0 = float(rng.uniform(60.0, 90.0))
    vehicles: list[Vehicle] = []
    gap_fwd = (4.0 + 1.0 * speed, 8.0 + 1.5 * speed)
    reach = speed * 17.0 + 40.0  # how far the ego gets, plus what it sees around it
    for j in range(n_fwd):
        seq = _fwd_lane(ctx, road, j)
        avoid = [(s0 - 8.0 - speed, s0 + FRONT_M + 6.0 + 1.4 * speed)] if j == lane_idx else []
        vehicles += ctx.stream(seq, max(s0 - 50.0, 0.0), min(s0 + reach, 330.0), spacing=gap_fwd,
                               avoid=avoid, v_mps=speed, max_count=14,
                               driver=ctx.driver(speed_factor=speed / limit))
    for k in range(n_bwd):
        seq = _with_connectors(ctx, [seg[k] for seg in road.bwd])
        total = _seq_len(ctx, seq)
        # Oncoming traffic that meets the ego during the scenario.
        lo = max(total - s0 - reach - 60.0, 0.0)
        vehicles += ctx.stream(seq, lo, total - s0 + 20.0, spacing=(6.0, 20.0), max_count=12)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, speed,
                "the ego drives in dense multi-lane traffic", vehicles=vehicles)


@_register("changing_lane")
def changing_lane(rng: np.random.Generator) -> Spec:
    """The ego changes to a neighbouring lane (to overtake a slow vehicle or to reposition),
    into a gap in that lane's traffic."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35, 40))
    n_fwd = int(rng.integers(2, 4))
    road = _road(ctx, maps.straight_ref(440.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    target_idx = lane_idx + (1 if lane_idx == 0 else -1 if lane_idx == n_fwd - 1
                             else int(rng.choice([-1, 1])))
    lanes = _fwd_lane(ctx, road, lane_idx)
    target = _fwd_lane(ctx, road, target_idx)
    v0 = float(rng.uniform(0.65, 0.9)) * limit
    s0 = 25.0
    t_lc = float(rng.uniform(T0_S + 0.5, T0_S + 4.0))
    dur = float(rng.uniform(4.0, 6.0))
    lc0 = s0 + v0 * t_lc
    change = LaneChange(tuple(target), lc0, lc0 + v0 * dur)
    ego = build_ego_path(ctx.m, lanes, change=change)
    vehicles: list[Vehicle] = []
    if rng.uniform() < 0.6:  # a slower vehicle ahead motivates the change
        vehicles.append(ctx.vehicle(lanes, s0 + 35.0 + v0 * 1.5, 0.6 * v0,
                                    driver=ctx.driver(speed_factor=0.6 * v0 / limit)))
    # Target-lane traffic with a gap around where the ego merges in.
    gap_lo = lc0 - 25.0 - 0.3 * v0 * dur
    gap_hi = lc0 + v0 * dur + 30.0
    v_t = v0 * float(rng.uniform(0.95, 1.05))
    vehicles += ctx.stream(target, 0.0, 420.0, spacing=(20.0, 45.0), v_mps=v_t,
                           avoid=[(gap_lo - v_t * t_lc, gap_hi - v_t * t_lc + 20.0)],
                           driver=ctx.driver(speed_factor=v_t / limit))
    for j in range(n_fwd):
        if j not in (lane_idx, target_idx):
            vehicles += ctx.stream(_fwd_lane(ctx, road, j), 0.0, 420.0, spacing=(20.0, 50.0))
    vehicles += _oncoming(ctx, road)
    side = "left" if target_idx < lane_idx else "right"
    return Spec(ctx.m, ego, s0, v0, f"the ego changes lane to the {side}", vehicles=vehicles,
                details={"direction": side})


@_register("traversing_pickup_dropoff")
def traversing_pickup_dropoff(rng: np.random.Generator) -> Spec:
    """The ego drives past a pick-up / drop-off bay (a car park beside the road) with cars
    standing in it, people walking to them and a car pulling out."""
    ctx = Ctx(rng)
    limit = _limit(rng, (20, 25))
    n_fwd = int(rng.integers(1, 3))
    w = _lane_width(rng)
    b = MapBuilder("builtin-pickup")
    road = maps.add_road(b, "r", maps.straight_ref(360.0), fwd_lanes=[n_fwd], bwd_lanes=1,
                         lane_width_m=w, speed_limit_mps=limit)
    bay_s0 = float(rng.uniform(110.0, 140.0))
    bay_len = float(rng.uniform(35.0, 60.0))
    depth = float(rng.uniform(3.0, 5.0))
    edge = -(n_fwd * w + 0.6)
    q = np.arange(bay_s0, bay_s0 + bay_len + 0.5, 1.0)
    ref = Path(road.ref)
    inner = ref.from_frenet(q, np.full(len(q), edge + 0.05))[:, :2]
    outer = ref.from_frenet(q, np.full(len(q), edge - depth))[:, :2]
    bay = shapes.ring(inner, outer)
    bay_poly = shapely.Polygon(bay)
    b.cut_areas(Layer.WALKWAY, bay_poly)
    b.add_area(Layer.CARPARK_AREA, "pudo_0", bay_poly)
    behind = ref.from_frenet(q, np.full(len(q), edge - depth - 2.5))[:, :2]
    b.add_area(Layer.WALKWAY, "pudo_walk", shapely.Polygon(shapes.ring(outer, behind)))
    ctx.map = b.build()
    lane_idx = n_fwd - 1  # the kerb lane, right beside the bay
    lanes = _fwd_lane(ctx, road, lane_idx)
    drv = replace(CAREFUL, speed_factor=0.8)
    v0 = 0.75 * limit
    s0 = float(rng.uniform(30.0, 60.0))
    fixed: list[traffic.FixedObject] = []
    vehicles: list[Vehicle] = []
    # Cars standing in the bay.
    slots = np.arange(bay_s0 + 4.0, bay_s0 + bay_len - 4.0, 7.5)
    taken = rng.uniform(size=len(slots)) < 0.6
    lat_bay = edge - depth / 2
    for s_m in slots[taken]:
        xy, h = _road_point(road, float(s_m), lat_bay)
        fixed.append(_parked(ctx, xy, h))
    # People walking along the bay or between a car and the walkway.
    for _ in range(int(rng.integers(1, 4))):
        s_a = float(rng.uniform(bay_s0, bay_s0 + bay_len))
        lat = edge - depth - 1.2
        start, _ = _road_point(road, s_a, lat)
        end, _ = _road_point(road, s_a + float(rng.choice([-1.0, 1.0])) * float(rng.uniform(8, 25)),
                             lat)
        fixed.append(traffic.pedestrian(
            ctx.token("ped"), Walk(Path(shapes.line(start, end, 0.5)), float(rng.uniform(0, 6)),
                                   float(rng.uniform(1.0, 1.5))), NUM_SAMPLES))
    # A car pulls out of the bay ahead of the ego.
    if rng.uniform() < 0.7 and (~taken).any():
        s_p = float(bay_s0 + bay_len * float(rng.uniform(0.3, 0.7)))
        lane_path = lane_paths.lane_sequence_path(ctx.m, lanes)
        bay_line = lane_path.offset(lat_bay - (-(lane_idx + 0.5) * w))
        pull_path = lane_paths.blend_paths(bay_line, lane_path, s_p + 2.0, s_p + 18.0)
        v_ego_est = v0
        t_go = max((s_p - 45.0 - s0) / max(v_ego_est, 1.0), 0.5)
        size = ctx.car_size()
        limits = np.full(len(pull_path.xy), limit)
        vehicles.append(Vehicle(
            token=ctx.token("veh"), path=pull_path, speed_limit_mps=limits, length_m=size[0],
            width_m=size[1], s_m=s_p, v_mps=0.0, driver=ctx.driver(accel_mps2=1.5),
            holds=(Hold(s_p + size[0] / 2 + 0.3, t_go),), lanes=tuple(lanes)))
    vehicles += _oncoming(ctx, road)
    vehicles += ctx.stream(lanes, s0 + 60.0, _seq_len(ctx, lanes) - 5.0, spacing=(30.0, 70.0),
                           max_count=3)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego drives past a pick-up / drop-off bay", ego_driver=drv,
                vehicles=vehicles, fixed=fixed, details={"pickup_dropoff_area": "pudo_0"})


@_register("waiting_for_pedestrian_to_cross")
def waiting_for_pedestrian_to_cross(rng: np.random.Generator) -> Spec:
    """Pedestrians cross at a zebra crossing in front of the ego, which stops and waits."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    s_cw = float(rng.uniform(150.0, 180.0))
    road, walk = _crosswalk_road(ctx, limit, n_fwd, s_cw)
    lanes = _fwd_lane(ctx, road, int(rng.integers(0, n_fwd)))
    ego = build_ego_path(ctx.m, lanes)
    drv = replace(CAREFUL, speed_factor=float(rng.uniform(0.6, 0.9)))
    v0 = drv.speed_factor * limit  # cruising: the arrival time below holds
    t_ped = float(rng.uniform(T0_S - 1.0, T0_S + 2.0))
    base = walk if rng.uniform() < 0.5 else walk[::-1]
    d = base[-1] - base[0]
    n = np.array([-d[1], d[0]]) / np.hypot(*d)
    fixed = []
    for k in range(int(rng.integers(1, 5))):
        xy = base + n * float(rng.uniform(-1.4, 1.4))
        fixed.append(traffic.pedestrian(
            ctx.token("ped"), Walk(Path(xy), t_ped + k * float(rng.uniform(0.0, 1.2)),
                                   float(rng.uniform(1.1, 1.5))), NUM_SAMPLES, essential=k == 0))
    # The ego would reach the crossing shortly after the first pedestrian enters its lane.
    t_enter = _corridor_entry_time(ego.path, fixed[0], PACIFICA.half_width_m + 1.2)
    t_arrive = t_enter - float(rng.uniform(0.0, 1.0))
    s0 = max(s_cw - 2.0 - FRONT_M - v0 * t_arrive, 5.0)
    vehicles = _oncoming(ctx, road)
    vehicles += ctx.stream(lanes, s_cw + 20.0, _seq_len(ctx, lanes) - 5.0, spacing=(30.0, 70.0),
                           max_count=3)
    for j in range(n_fwd):
        if lanes[0] != road.fwd[0][j]:
            vehicles += ctx.stream(_fwd_lane(ctx, road, j), 0.0, s0 - 15.0, spacing=(20.0, 40.0))
    return Spec(ctx.m, ego, s0, v0, "pedestrians cross at a zebra crossing; the ego stops and waits",
                ego_driver=drv, vehicles=vehicles, fixed=fixed)
