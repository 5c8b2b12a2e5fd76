"""Built-in long-tail generators (``hard_*``), modelled on the LLM-Assist paper's cases."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import shapely

from llm_assist.core.indices import ObjectType
from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import maps, shapes, traffic, traffic_sim
from llm_assist.scenarios.builtin.compose import (
    NUM_SAMPLES,
    T0_S,
    Ctx,
    Spec,
    cone,
    phase_of,
    phases_4way,
    signal_plan,
)
from llm_assist.scenarios.builtin.expert import LaneChange, build_ego_path
from llm_assist.scenarios.builtin.gen_kit import (
    FRONT_M,
    _corridor_entry_time,
    _cross_traffic,
    _departing,
    _fwd_lane,
    _greens,
    _intersection,
    _lane_len,
    _limit,
    _movement,
    _oncoming,
    _out_arm,
    _parked,
    _queue_ahead,
    _register,
    _road,
    _road_point,
    _seq_len,
    _with_connectors,
)
from llm_assist.scenarios.builtin.maps import ARMS, RoadInfo
from llm_assist.scenarios.builtin.traffic import CAREFUL, Driver, Hold, Vehicle, Walk


# ==================================================================================== hard set
def _two_lane_road(ctx: Ctx, limit: float, length_m: float = 420.0) -> RoadInfo:
    return _road(ctx, maps.straight_ref(length_m), 2, int(ctx.rng.integers(1, 3)), limit)


def _time_to_reach(dist_m: float, v0: float, limit: float, accel: float = 1.2) -> float:
    """Time to cover ``dist_m`` for an ego at ``v0`` until iteration 0 that then accelerates
    at ``accel`` up to the speed limit (how a limit-seeking planner would drive)."""
    d_hist = v0 * T0_S
    if dist_m <= d_hist:
        return dist_m / max(v0, 0.1)
    rest = dist_m - d_hist
    t_acc = max(limit - v0, 0.0) / accel
    d_acc = v0 * t_acc + 0.5 * accel * t_acc**2
    if rest <= d_acc:
        return T0_S + (-v0 + np.sqrt(v0**2 + 2 * accel * rest)) / accel
    return T0_S + t_acc + (rest - d_acc) / max(limit, 0.1)


def _cruise(rng: np.random.Generator, limit: float, lo: float, hi: float) -> tuple[Driver, float]:
    """A careful expert cruising at a random fraction of the limit (and that speed)."""
    drv = replace(CAREFUL, speed_factor=float(rng.uniform(lo, hi)))
    return drv, drv.speed_factor * limit


@_register("hard_cones_intruding_lane", hard=True)
def hard_cones_intruding_lane(rng: np.random.Generator) -> Spec:
    """Cones intrude from one side past the centre of the ego lane, starting 11-17 m ahead: the
    centerline and both default +-1 m offsets are blocked, so a planner that keeps to them
    stops (and fails to progress); passing needs a larger lateral offset into the free
    neighbour lane, which the expert takes right away."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    road = _two_lane_road(ctx, limit)
    w = road.lane_width_m
    ego_idx = int(rng.integers(0, 2))
    cone_side = 1.0 if ego_idx == 0 else -1.0  # cones on the left of lane 0 / right of lane 1
    lanes = _fwd_lane(ctx, road, ego_idx)
    drv, v0 = _cruise(rng, limit, 0.6, 0.75)
    s0 = 25.0
    s_it0 = s0 + v0 * T0_S  # rear axle at iteration 0
    zone0 = s_it0 + FRONT_M + float(rng.uniform(11.0, 17.0))
    zone_len = float(rng.uniform(22.0, 40.0))
    depth = float(rng.uniform(1.8, 2.3))
    centre_lat = -(ego_idx + 0.5) * w
    edge_lat = centre_lat + cone_side * w / 2
    fixed = []
    xs = np.arange(zone0, zone0 + zone_len + 0.1, float(rng.uniform(3.0, 4.0)))
    u = (xs - zone0) / zone_len
    prof = np.clip(np.minimum(u / 0.25, (1 - u) / 0.2), 0.0, 1.0)
    for x, p in zip(xs, prof, strict=True):
        d = 0.6 + (depth - 0.6) * p  # intrusion of the cone's inner edge into the lane
        lat = edge_lat - cone_side * (d - 0.25)
        xy, h = _road_point(road, float(x), lat)
        fixed.append(cone(ctx.token("cone"), (float(xy[0]), float(xy[1])), h))
    sign_xy, sh = _road_point(road, zone0 - 8.0, edge_lat - cone_side * 0.4)
    fixed.append(traffic.static_object(ctx.token("sign"), ObjectType.CZONE_SIGN,
                                       (float(sign_xy[0]), float(sign_xy[1]), sh), 0.6, 0.6,
                                       NUM_SAMPLES))
    inner = edge_lat - cone_side * depth  # deepest inner edge (road frame)
    need = inner - cone_side * (PACIFICA.half_width_m + 0.6) - centre_lat  # ego lateral offset
    # The nudge starts 1 s before iteration 0 (the ego is still well inside its lane then).
    offsets = ((s_it0 - v0, 0.0), (zone0 - FRONT_M + 0.2 * zone_len, need),
               (zone0 + zone_len + 4.0, need), (zone0 + zone_len + 35.0, 0.0))
    ego = build_ego_path(ctx.m, lanes, offsets=offsets)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    vehicles = ctx.stream(other, zone0 + zone_len + 90.0, _seq_len(ctx, other) - 5.0,
                          spacing=(30.0, 60.0), max_count=3)
    vehicles += ctx.stream(other, 0.0, max(s0 - 40.0, 1.0), spacing=(25.0, 40.0), max_count=2)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "cones intrude past the middle of the ego lane",
                ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"intrusion_m": round(depth, 3), "ego_offset_m": round(float(need), 3)})


@_register("hard_stopped_vehicle_blocking_lane", hard=True)
def hard_stopped_vehicle_blocking_lane(rng: np.random.Generator) -> Spec:
    """A broken-down vehicle 20-27 m ahead blocks the whole ego lane (every default PDM path
    hits it, so keeping to them means stopping behind it for good); the neighbour lane is
    free and the expert changes into it to pass."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    road = _two_lane_road(ctx, limit)
    w = road.lane_width_m
    ego_idx = int(rng.integers(0, 2))
    lanes = _fwd_lane(ctx, road, ego_idx)
    drv, v0 = _cruise(rng, limit, 0.65, 0.8)
    s0 = 25.0
    s_it0 = s0 + v0 * T0_S
    size = (float(rng.uniform(4.8, 6.0)), float(rng.uniform(2.0, 2.2)))
    s_stop = s_it0 + FRONT_M + float(rng.uniform(20.0, 27.0)) + size[0] / 2
    xy, h = _road_point(road, s_stop, -(ego_idx + 0.5) * w + float(rng.uniform(-0.2, 0.2)))
    fixed = [_parked(ctx, xy, h + float(rng.uniform(-0.05, 0.05)), size, essential=True)]
    shift = w if ego_idx == 1 else -w
    back = rng.uniform() < 0.5
    offsets: list[tuple[float, float]] = [(s_it0 - v0, 0.0),
                                          (s_stop - size[0] / 2 - FRONT_M - 3.0, shift)]
    if back:
        c = s_stop + size[0] / 2 + 12.0
        offsets += [(c, shift), (c + 40.0, 0.0)]
    ego = build_ego_path(ctx.m, lanes, offsets=offsets)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    vehicles = ctx.stream(other, s_stop + 120.0, _seq_len(ctx, other) - 5.0, spacing=(30.0, 60.0),
                          max_count=3)
    vehicles += ctx.stream(other, 0.0, max(s0 - 45.0, 1.0), spacing=(25.0, 40.0), max_count=2)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "a stopped vehicle blocks the ego lane; the ego passes it "
                "in the free neighbour lane", ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"returns_to_lane": bool(back)})


@_register("hard_lane_end_early_merge", hard=True)
def hard_lane_end_early_merge(rng: np.random.Generator) -> Spec:
    """The ego lane narrows below the ego's width (without a shoulder) and ends 60-80 m ahead
    beside a dense platoon that keeps the ego's speed. Keeping to the lane leaves the road, a
    +-1 m offset runs into the platoon; the expert drops back after iteration 0 and merges
    early into the gap behind it."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    v_p = float(rng.uniform(0.75, 0.85)) * limit  # platoon speed = the ego's at first
    v_e = v_p - float(rng.uniform(3.0, 4.0))  # the expert drops back to meet the gap
    t_slow = T0_S + 0.2
    drv = replace(CAREFUL, speed_factor=min(v_p / limit, 0.95))
    scale = ((t_slow, 1.0), (t_slow + 1.5, v_e / v_p))
    v0 = v_p
    s0 = 60.0
    decel = 0.9  # what the jerk-limited expert achieves when easing off

    def pos(t: float) -> float:  # expected rear-axle arc of the expert
        if t < t_slow:
            return s0 + v_p * t
        t_dec = (v_p - v_e) / decel
        u = min(t - t_slow, t_dec)
        x = s0 + v_p * t_slow + v_p * u - 0.5 * decel * u * u
        return x + v_e * max(t - t_slow - t_dec, 0.0)

    t_lc = T0_S + float(rng.uniform(2.5, 3.5))
    dur = float(rng.uniform(3.5, 4.5))
    lc0, lc1 = pos(t_lc), pos(t_lc + dur)
    t_mid = t_lc + dur / 2
    centre_mid = pos(t_mid) + PACIFICA.rear_axle_to_center_m
    taper = float(rng.uniform(28.0, 35.0))
    drop_gap = 12.0
    taper_end = max(lc1 + FRONT_M + float(rng.uniform(10.0, 20.0)),
                    pos(T0_S) + float(rng.uniform(60.0, 80.0)))
    cut = taper_end + drop_gap / 2
    road = _road(ctx, maps.straight_ref(cut + 250.0), [2, 1], 1, limit, cuts_m=[cut], taper_m=taper,
                 drop_gap_m=drop_gap, drop_end_width_m=float(rng.uniform(0.6, 1.0)),
                 drop_shoulder_m=0.0, name="builtin-lane-end")
    lanes = _with_connectors(ctx, [road.fwd[0][1], road.fwd[1][0]])
    target = _fwd_lane(ctx, road, 0)
    ego = build_ego_path(ctx.m, lanes, change=LaneChange(tuple(target), lc0, lc1))
    # The platoon (about 1 s headway) with one gap: where the expert merges, seen at t = 0.
    half_gap = float(rng.uniform(12.0, 15.0))
    gap = (centre_mid - v_p * t_mid - half_gap, centre_mid - v_p * t_mid + half_gap)
    drv_p = ctx.driver(speed_factor=v_p / limit, headway_s=1.0, min_gap_m=2.0)
    vehicles = ctx.stream(target, 0.0, min(cut + 200.0, _seq_len(ctx, target) - 5.0),
                          spacing=(3.0 + 0.6 * v_p, 4.0 + 0.8 * v_p), avoid=[gap], v_mps=v_p,
                          driver=drv_p, max_count=40)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "the ego lane narrows and ends beside a dense platoon; the "
                "ego drops back and merges early into the gap", ego_driver=drv,
                ego_speed_scale=scale, vehicles=vehicles, details={"lane_end_m": round(cut, 2)})


@_register("hard_sharp_turn_too_fast", hard=True)
def hard_sharp_turn_too_fast(rng: np.random.Generator) -> Spec:
    """A sharp bend (13-18 m radius in the ego lane, narrow lanes) on a fast road with traffic
    alongside in the outer lane: at the speed limit the bend is far beyond comfortable lateral
    acceleration and a wide line runs into the neighbour; the expert brakes early and takes
    it slowly."""
    ctx = Ctx(rng)
    limit = _limit(rng, (35, 40))
    w = float(np.round(rng.uniform(3.0, 3.3), 2))
    r_lane = float(rng.uniform(13.0, 18.0))
    sign = float(rng.choice([-1.0, 1.0]))
    # The ego takes the inner lane: lane 1 (kerb side) in a right bend, lane 0 in a left one.
    ego_idx = 1 if sign < 0 else 0
    r_ref = r_lane + 1.5 * w if sign < 0 else r_lane - 0.5 * w
    angle = float(rng.uniform(np.deg2rad(80), np.deg2rad(110)))
    kappa = sign / r_ref
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [170.0, 10.0, r_ref * angle, 10.0, 150.0],
                                [0, 0, kappa, kappa, 0, 0], 0.5)
    road = _road(ctx, ref, 2, int(rng.integers(1, 3)), limit, width=w)
    lanes = _fwd_lane(ctx, road, ego_idx)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    v0 = 0.9 * limit
    s0 = float(rng.uniform(30.0, 50.0))
    vehicles: list[tuple[float, Vehicle]] = []
    for ds in np.sort(rng.uniform(-35.0, 35.0, int(rng.integers(2, 5)))):
        if vehicles and ds - vehicles[-1][0] < 11.0:
            continue
        size = (float(rng.uniform(4.6, 5.4)), float(rng.uniform(1.9, 2.1)))
        vehicles.append((float(ds), ctx.vehicle(
            other, s0 + float(ds), v0, size=size,
            driver=ctx.driver(lat_accel_mps2=float(rng.uniform(2.0, 2.8)), speed_factor=0.9))))
    veh = [v for _, v in vehicles] + _oncoming(ctx, road)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes, smooth_m=1.0), s0, v0,
                f"a {r_lane:.0f} m radius bend approached at {v0:.0f} m/s",
                ego_driver=replace(CAREFUL, lat_accel_mps2=2.2), vehicles=veh,
                details={"bend_radius_m": round(r_lane, 2)})


@_register("hard_pedestrian_stepping_out", hard=True)
def hard_pedestrian_stepping_out(rng: np.random.Generator) -> Spec:
    """A pedestrian steps out between parked cars, away from any crossing, just in front of
    the moving ego (who saw them coming, slows early and stops for them)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(360.0), n_fwd, 1, limit, shoulder_m=2.6)
    w = road.lane_width_m
    lanes = _fwd_lane(ctx, road, n_fwd - 1)
    drv, v0 = _cruise(rng, limit, 0.8, 0.92)
    s0 = 25.0
    s_x = s0 + float(rng.uniform(110.0, 140.0))
    kerb = -(n_fwd * w + 2.6)
    fixed = []
    # Parked cars along the kerb, with a gap where the pedestrian appears.
    for s_m in np.arange(s_x - 60.0, s_x + 40.0, 7.0):
        if abs(s_m - s_x) < 4.5 or rng.uniform() < 0.25:
            continue
        size = ctx.car_size()
        xy, h = _road_point(road, float(s_m), kerb + 0.2 + size[1] / 2)
        fixed.append(_parked(ctx, xy, h, size))
    speed = float(rng.uniform(2.2, 3.0))
    start, _ = _road_point(road, s_x, kerb - 1.2)
    mid, _ = _road_point(road, s_x, 0.3)
    end, _ = _road_point(road, s_x, road.lane_width_m + 2.0)
    pause = ((float(np.hypot(*(mid - start))), float(rng.uniform(1.0, 3.0))),) \
        if rng.uniform() < 0.5 else ()
    line = Path(np.vstack([shapes.line(start, mid, 0.5), shapes.line(mid, end, 0.5)[1:]]))
    ego = build_ego_path(ctx.m, lanes)
    # How long the pedestrian needs from stepping off to the ego's side of its lane.
    probe = traffic.pedestrian("probe", Walk(line, 0.0, speed, pauses=pause), NUM_SAMPLES)
    t_in = _corridor_entry_time(ego.path, probe, PACIFICA.half_width_m + 0.3)
    # Step off so that an ego speeding up to the limit after iteration 0 (as a rule-based
    # planner does) would have its front 3-9 m before the walking line when the pedestrian
    # gets there; the slower, careful expert sees it coming and stops in time.
    d_front = float(rng.uniform(0.0, 5.0))
    t_step = max(_time_to_reach(s_x - FRONT_M - d_front - s0, v0, limit) - t_in, T0_S + 0.3)
    walk = Walk(line, t_step, speed, pauses=pause)
    fixed.append(traffic.pedestrian(ctx.token("ped"), walk, NUM_SAMPLES, essential=True))
    vehicles = _oncoming(ctx, road)
    if n_fwd > 1:
        vehicles += ctx.stream(_fwd_lane(ctx, road, 0), 0.0, s0 - 20.0, spacing=(25.0, 40.0),
                               max_count=2)
    return Spec(ctx.m, ego, s0, v0,
                "a pedestrian steps out between parked cars in front of the ego",
                ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"pedestrian_speed_mps": round(speed, 2)})


@_register("hard_cross_traffic_running_red", hard=True)
def hard_cross_traffic_running_red(rng: np.random.Generator) -> Spec:
    """The ego crosses on green; a car waiting on red in the cross street suddenly drives
    into the intersection, timed to reach the ego's path when the ego would. The expert, wary
    of the creeping car, stops before the intersection and lets it pass."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    ix = _intersection(ctx, signalised=True, lanes=int(rng.integers(1, 3)), limit=limit,
                       arm_m={a: 150.0 for a in ARMS})
    m = ctx.m
    arm = str(rng.choice(np.asarray(ARMS)))
    out_arm = _out_arm(arm, "STRAIGHT")
    lanes = _movement(ctx, ix, arm, out_arm)
    ego = build_ego_path(m, lanes)
    greens = _greens(rng)
    greens[phase_of(arm, out_arm)] = float(rng.uniform(21.0, 24.0))  # green all along
    ids, status = signal_plan(ix, phases_4way(greens), phase_of(arm, out_arm),
                              float(rng.uniform(-6.0, -2.0)))
    drv, v0 = _cruise(rng, limit, 0.7, 0.92)
    lane_len = _lane_len(ctx, lanes[0])
    d_line = float(rng.uniform(45.0, 65.0)) + v0 * T0_S  # ego front to its stop line at t=0
    s0 = lane_len - FRONT_M - d_line
    # The runner: first in the queue of a crossing approach, from the ego's left or right.
    r_arm = ARMS[(ARMS.index(arm) + int(rng.choice([1, 3]))) % 4]
    r_out = _out_arm(r_arm, "STRAIGHT")
    k_lane = int(rng.integers(0, len(ix.arms[r_arm].incoming)))
    r_lanes = _movement(ctx, ix, r_arm, r_out, k_lane)
    r_len = _lane_len(ctx, r_lanes[0])
    size = ctx.car_size()
    runner_s = r_len - 0.5 - size[0] / 2
    runner_drv = ctx.driver(accel_mps2=float(rng.uniform(3.0, 3.6)), speed_factor=1.0)
    proto = ctx.vehicle(r_lanes, runner_s, 0.0, size=size, prefix="runner", essential=True,
                        driver=runner_drv, ignore_lights=True, ignore_conflicts=True)
    # When does the runner's front reach the ego's path if released at t = 0? Simulate it.
    cross = proto.path.linestring.intersection(m.lanes[lanes[1]].baseline.linestring)
    cross_xy = (np.array(cross.coords[0]) if isinstance(cross, shapely.Point)
                else m.lanes[lanes[1]].baseline.xy[len(m.lanes[lanes[1]].baseline.xy) // 2])
    alone = traffic_sim.simulate([proto], [], (), np.zeros((NUM_SAMPLES, 0), np.int8), NUM_SAMPLES)
    s_cross = float(proto.path.project(cross_xy)) - PACIFICA.half_width_m
    reach = alone.s[:, 0] + size[0] / 2 >= s_cross
    t_run = float(np.argmax(reach)) * 0.1 if reach.any() else 3.0
    t_ego = _time_to_reach(float(ego.path.project(cross_xy)) - s0 - FRONT_M, v0, limit)
    t_go = t_ego - t_run + float(rng.uniform(-0.4, 0.2))
    runner = replace(proto, holds=(Hold(r_len + 0.3, t_go),))
    # The rest of the cross queue waits behind it.
    queue, _ = _queue_ahead(ctx, r_lanes, runner_s - size[0] / 2 - 2.5, int(rng.integers(0, 3)))
    vehicles: list[Vehicle] = [runner, *queue]
    vehicles += _cross_traffic(ctx, ix, [arm, r_arm, _out_arm(arm, "STRAIGHT")],
                               light_ids=ids, light_status=status, per_lane=(0, 3))
    vehicles += _departing(ctx, ix, [out_arm], (0, 2))
    stop_front = lane_len - 0.5
    hold = Hold(stop_front, t_go + t_run + float(rng.uniform(1.5, 2.5)), t_go - 1.5)
    return Spec(m, ego, s0, v0, "a car runs the red light across the ego's path on green",
                ego_driver=drv, ego_holds=(hold,), vehicles=vehicles, light_ids=ids,
                light_status=status, details={"runner": runner.token})
