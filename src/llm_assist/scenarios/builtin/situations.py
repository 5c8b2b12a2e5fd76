"""Predicates: does a scenario contain the situation that defines its type?

Each predicate reads only the ``Scenario`` (map, expert, tracks, lights), so it works on any
scenario, built-in or imported. "Ahead in the ego lane" is measured along the expert's own
driven path (extended 80 m straight past its end): arc length ahead of the ego's box centre and
the lateral offset from that path.

``pdm_centerline`` mimics PDM-Closed's centerline (the route lanes from the lane the ego starts
in, following lane successors), so the hard set can be checked against what a rule-based planner
with default parameters would do.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners, wrap_angle
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.world.map import Layer
from llm_assist.world.scenario import Scenario

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

PDM_OFFSETS_M = (0.0, -1.0, 1.0)
"""PDM-Closed's default lateral paths (centerline and +-1 m)."""


# ===================================================================================== helpers
def ego_centre(s: Scenario) -> FloatArray:
    """Box-centre poses ``(T, 3)`` of the expert."""
    return s.vehicle.rear_axle_to_center(s.ego_states[:, :3])


def ego_path(s: Scenario, extend_m: float = 80.0) -> Path:
    """The expert's driven centre path, extended straight past its end."""
    c = ego_centre(s)[:, :2]
    step = np.hypot(*np.diff(c, axis=0).T)
    keep = np.concatenate([[True], step > 0.05])
    xy = c[keep]
    h = s.ego_states[-1, EgoIndex.HEADING]
    tail = xy[-1] + np.outer(np.arange(1.0, extend_m + 1.0), [np.cos(h), np.sin(h)])
    if len(xy) < 2:
        h0 = s.ego_states[0, EgoIndex.HEADING]
        xy = np.vstack([xy[0] - np.outer(np.arange(5.0, 0.0, -1.0), [np.cos(h0), np.sin(h0)]), xy])
    return Path(np.vstack([xy, tail]))


def objects_in_path_frame(s: Scenario, max_lateral_m: float = 1.8) -> tuple[FloatArray, BoolArray]:
    """Along-path distance of each object centre ahead of the ego centre ``(T, N)`` and whether
    it is in the ego lane corridor (``|lateral| < max_lateral_m``, ahead, valid)."""
    path = ego_path(s)
    t_n, n = s.tracks.valid.shape
    ahead = np.full((t_n, n), np.inf)
    inlane = np.zeros((t_n, n), bool)
    if n == 0:
        return ahead, inlane
    c = ego_centre(s)
    xy = s.tracks.states[..., :2]
    near = s.tracks.valid & (np.hypot(xy[..., 0] - c[:, None, 0], xy[..., 1] - c[:, None, 1]) < 80.0)
    tt, kk = np.nonzero(near)
    if len(tt):
        fr = path.frenet(xy[tt, kk])
        ego_s = path.project(c[:, :2])
        a = fr[:, 0] - ego_s[tt]
        ahead[tt, kk] = a
        inlane[tt, kk] = (np.abs(fr[:, 1]) < max_lateral_m) & (a > 0)
    return ahead, inlane


def _speeds(s: Scenario) -> FloatArray:
    return np.hypot(s.tracks.states[..., AgentIndex.VELOCITY_X],
                    s.tracks.states[..., AgentIndex.VELOCITY_Y])


def _iters(s: Scenario) -> slice:
    return slice(s.num_history, s.num_samples)


def ego_box_polygons(s: Scenario) -> npt.NDArray[np.object_]:
    """Ego footprints ``(T,)``."""
    return shapely.polygons(box_corners(ego_centre(s), s.vehicle.length_m, s.vehicle.width_m))


def speed_limit_at_ego(s: Scenario) -> FloatArray:
    """Speed limit of the lane (else connector) under the expert's rear axle ``(T,)``."""
    pts = s.ego_states[:, :2]
    lanes = s.map.objects_at_points(Layer.LANE, pts)
    conns = s.map.objects_at_points(Layer.LANE_CONNECTOR, pts)
    out = np.full(len(pts), np.nan)
    for k in range(len(pts)):
        vals = [lim for i in (lanes[k] or conns[k])
                if (lim := s.map.lanes[i].speed_limit_mps) is not None]
        if vals:
            out[k] = min(vals)
    return out


def starting_lane(s: Scenario) -> str:
    """The route lane holding the ego's rear axle at iteration 0 (least heading error)."""
    x, y, h = s.initial_ego_state[:3]
    route_lanes = {lane for rb in s.route_roadblock_ids for lane in s.map.roadblocks[rb].lane_ids}
    cands = [i for i in s.map.objects_at_point(Layer.LANE, x, y)
             + s.map.objects_at_point(Layer.LANE_CONNECTOR, x, y) if i in route_lanes]
    if not cands:
        return s.map.nearest_lane(x, y, h)
    errs = []
    for i in cands:
        base = s.map.lanes[i].baseline
        hh = base.interpolate(base.project(np.array([x, y])))[2]
        errs.append(abs(float(wrap_angle(hh - h))))
    return cands[int(np.argmin(errs))]


def pdm_centerline(s: Scenario) -> tuple[Path, list[str]]:
    """PDM-style centerline: the starting lane and its successors within the route lanes
    (towards the next route roadblock), concatenated baselines."""
    route = list(s.route_roadblock_ids)
    route_lanes = {lane for rb in route for lane in s.map.roadblocks[rb].lane_ids}
    seq = [starting_lane(s)]
    for _ in range(60):
        succ = [o for o in s.map.lanes[seq[-1]].outgoing if o in route_lanes and o not in seq]
        if not succ:
            break
        rb = s.map.lanes[seq[-1]].roadblock_id
        nxt = route[route.index(rb) + 1] if rb in route and route.index(rb) + 1 < len(route) else None
        pick = [o for o in succ if s.map.lanes[o].roadblock_id == nxt]
        seq.append((pick or succ)[0])
    return Path(np.vstack([s.map.lanes[i].baseline.xy for i in seq])), seq


def corridor_hits(path: Path, s0: float, length_m: float, offsets: tuple[float, ...],
                  boxes: npt.NDArray[np.object_], half_width_m: float) -> list[bool]:
    """For each lateral offset: does the ego-width corridor along ``path`` (from arc ``s0``,
    ``length_m`` long) intersect any of ``boxes``?"""
    sub = path.substring(s0, s0 + length_m)
    out = []
    for d in offsets:
        line = sub.offset(d).linestring if d else sub.linestring
        corridor = shapely.buffer(line, half_width_m, cap_style="flat")
        out.append(bool(len(boxes)) and bool(np.any(shapely.intersects(corridor, boxes))))
    return out


# ================================================================================== predicates
def following_lane_with_lead(s: Scenario) -> bool:
    """A moving vehicle ahead in the ego lane (within 40 m) for >= 60% of the iterations, with
    the ego moving."""
    ahead, inlane = objects_in_path_frame(s, 1.6)
    veh = s.tracks.types == ObjectType.VEHICLE
    ok = inlane & (ahead < 40.0) & veh[None, :] & (_speeds(s) > 1.0)
    it = _iters(s)
    moving = s.ego_states[it, EgoIndex.VELOCITY_X] > 2.0
    return bool(np.mean(ok[it].any(1) & moving) >= 0.6)


def stopping_with_lead(s: Scenario) -> bool:
    """The ego brakes from > 3 m/s to a stop with a vehicle ahead within 15 m."""
    v = s.ego_states[_iters(s), EgoIndex.VELOCITY_X]
    if v[0] < 3.0 or v.min() > 0.3:
        return False
    ahead, inlane = objects_in_path_frame(s, 1.6)
    k = s.num_history + int(np.argmax(v < 0.3))
    near = inlane[k] & (ahead[k] < 15.0) & (s.tracks.types == ObjectType.VEHICLE)
    return bool(near.any())


def stationary_in_traffic(s: Scenario) -> bool:
    """The ego stands still for >= 60% of the iterations with a vehicle within 12 m ahead."""
    v = s.ego_states[_iters(s), EgoIndex.VELOCITY_X]
    still = v < 0.2
    if still.mean() < 0.6:
        return False
    ahead, inlane = objects_in_path_frame(s, 1.6)
    near = np.asarray((inlane & (ahead < 12.0))[_iters(s)].any(1))
    return bool(near[still].mean() >= 0.8)


def turns(s: Scenario, turn: str) -> bool:
    """The ego drives through a ``turn`` (LEFT / RIGHT) connector and turns by > 50 degrees."""
    it = _iters(s)
    h = np.unwrap(s.ego_states[it, EgoIndex.HEADING])
    dh = h[-1] - h[0]
    if (turn == "LEFT" and dh < np.deg2rad(50)) or (turn == "RIGHT" and dh > -np.deg2rad(50)):
        return False
    hits = s.map.objects_at_points(Layer.LANE_CONNECTOR, s.ego_states[it, :2])
    return any(s.map.lanes[c].turn_type == turn for row in hits for c in row)


def red_to_green_traversal(s: Scenario) -> bool:
    """The ego's straight signalised connector is red while the ego waits before it, then
    green when the ego enters it."""
    tl = s.traffic_lights
    for col, cid in enumerate(tl.connector_ids):
        lane = s.map.lanes[cid]
        if lane.turn_type != "STRAIGHT":
            continue
        inside = shapely.contains_xy(lane.polygon, s.ego_states[:, 0], s.ego_states[:, 1])
        # Entry: the rear axle is in the connector and far from its exit.
        base = lane.baseline
        s_on = base.project(s.ego_states[:, :2])
        entered = inside & (s_on < 0.5 * base.length)
        if not entered[s.num_history:].any():
            continue
        k_in = s.num_history + int(np.argmax(entered[s.num_history:]))
        before = tl.status[s.num_history:k_in, col]
        if (before == TrafficLightStatus.RED).any() and tl.status[k_in, col] == TrafficLightStatus.GREEN:
            return True
    return False


def high_lateral_acceleration(s: Scenario, threshold_mps2: float = 2.0) -> bool:
    """Peak lateral acceleration of the expert above ``threshold_mps2``."""
    return bool(np.abs(s.ego_states[_iters(s), EgoIndex.ACCELERATION_Y]).max() >= threshold_mps2)


def high_magnitude_speed(s: Scenario) -> bool:
    """Faster than 15 m/s and than 0.8 x the speed limit for >= 80% of the iterations."""
    it = _iters(s)
    v = s.ego_states[it, EgoIndex.VELOCITY_X]
    lim = speed_limit_at_ego(s)[it]
    ok = (v > 15.0) & (v > 0.8 * np.nan_to_num(lim, nan=np.inf))
    return bool(ok.mean() >= 0.8)


def low_magnitude_speed(s: Scenario) -> bool:
    """Slow but moving: mean speed 0.3-4 m/s, under 6 m/s throughout, moving >= 60%."""
    v = s.ego_states[_iters(s), EgoIndex.VELOCITY_X]
    return bool(0.3 <= v.mean() <= 4.0 and v.max() < 6.0 and np.mean(v > 0.2) >= 0.6)


def traversing_pickup_dropoff(s: Scenario) -> bool:
    """The moving ego passes within 2.5 m of a pick-up / drop-off area (car park or generic
    drivable area) for >= 2 s."""
    polys = [a.polygon for layer in (Layer.CARPARK_AREA, Layer.GENERIC_DRIVABLE_AREA)
             for a in s.map.areas.get(layer, {}).values()]
    if not polys:
        return False
    ego = ego_box_polygons(s)[_iters(s)]
    near = np.zeros(len(ego), bool)
    for p in polys:
        near |= shapely.distance(ego, p) < 2.5
    moving = s.ego_states[_iters(s), EgoIndex.VELOCITY_X] > 1.0
    return bool(np.sum(near & moving) >= 20)


def waiting_for_pedestrian_to_cross(s: Scenario) -> bool:
    """The ego stands (< 0.5 m/s) within 12 m before a crosswalk while a pedestrian is on it."""
    cws = list(s.map.areas.get(Layer.CROSSWALK, {}).values())
    peds = s.tracks.types == ObjectType.PEDESTRIAN
    if not cws or not peds.any():
        return False
    it = _iters(s)
    v = s.ego_states[it, EgoIndex.VELOCITY_X]
    ego = ego_box_polygons(s)[it]
    c = ego_centre(s)[it]
    xy = s.tracks.states[it][:, peds, :2]
    valid = s.tracks.valid[it][:, peds]
    for cw in cws:
        on = shapely.contains_xy(cw.polygon, xy[..., 0], xy[..., 1]) & valid
        near = shapely.distance(ego, cw.polygon) < 12.0
        cen = np.array(cw.polygon.centroid.coords[0])
        ahead = (np.cos(c[:, 2]) * (cen[0] - c[:, 0]) + np.sin(c[:, 2]) * (cen[1] - c[:, 1])) > 0
        if np.any((v < 0.5) & near & ahead & on.any(1)):
            return True
    return False


def behind_long_vehicle(s: Scenario) -> bool:
    """A vehicle >= 8 m long ahead in the ego lane within 35 m for >= 40% of the iterations."""
    ahead, inlane = objects_in_path_frame(s, 1.8)
    long_ = s.tracks.valid & (s.tracks.states[..., AgentIndex.LENGTH] >= 8.0)
    ok = (inlane & long_ & (ahead < 35.0))[_iters(s)].any(1)
    return bool(ok.mean() >= 0.4)


def near_multiple_vehicles(s: Scenario, count: int = 6, radius_m: float = 30.0) -> bool:
    """At least ``count`` vehicles within ``radius_m`` of the ego for >= 50% of the iterations."""
    it = _iters(s)
    c = ego_centre(s)[it, :2]
    xy = s.tracks.states[it, :, :2]
    veh = (s.tracks.types == ObjectType.VEHICLE)[None, :] & s.tracks.valid[it]
    d = np.hypot(xy[..., 0] - c[:, None, 0], xy[..., 1] - c[:, None, 1])
    n = np.sum((d < radius_m) & veh, axis=1)
    return bool(np.mean(n >= count) >= 0.5)


def changing_lane(s: Scenario) -> bool:
    """The ego ends >= 2.5 m to the side of the lane it drove in at iteration 0."""
    path, _ = pdm_centerline(s)
    end = s.ego_states[-1, :2]
    lat = abs(float(path.frenet(end)[1]))
    return lat >= 2.5


# ------------------------------------------------------------------------------------- hard
def _static_boxes(s: Scenario, types: tuple[ObjectType, ...], index: int) -> npt.NDArray[np.object_]:
    sel = np.isin(s.tracks.types, np.array(types, np.int8)) & s.tracks.valid[index]
    st = s.tracks.states[index, sel]
    return shapely.polygons(box_corners(st[:, :3], st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH]))


def _blocked_offsets(s: Scenario, types: tuple[ObjectType, ...], horizon_m: float = 150.0
                     ) -> list[bool]:
    path, _ = pdm_centerline(s)
    s0 = float(path.project(s.initial_ego_state[:2]))
    boxes = _static_boxes(s, types, s.num_history)
    return corridor_hits(path, s0, horizon_m, PDM_OFFSETS_M, boxes, s.vehicle.half_width_m)


def cones_block_default_paths(s: Scenario) -> bool:
    """Cones block PDM's centerline and both default +-1 m lateral paths."""
    return all(_blocked_offsets(s, (ObjectType.TRAFFIC_CONE, ObjectType.BARRIER)))


def stopped_vehicle_blocks_default_paths(s: Scenario) -> bool:
    """A stopped vehicle blocks PDM's centerline and both default +-1 m lateral paths, and the
    expert changes lane to pass it."""
    v = _speeds(s)
    still = np.all((v < 0.05) | ~s.tracks.valid, axis=0) & s.tracks.valid.all(0)
    veh = (s.tracks.types == ObjectType.VEHICLE) & still
    if not veh.any():
        return False
    path, _ = pdm_centerline(s)
    s0 = float(path.project(s.initial_ego_state[:2]))
    st = s.tracks.states[s.num_history, veh]
    boxes = shapely.polygons(box_corners(st[:, :3], st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH]))
    blocked = corridor_hits(path, s0, 150.0, PDM_OFFSETS_M, boxes, s.vehicle.half_width_m)
    lat = np.abs(path.frenet(s.ego_states[_iters(s), :2])[:, 1])
    return all(blocked) and bool(lat.max() >= 2.5)


def lane_end_needs_early_merge(s: Scenario) -> bool:
    """PDM's centerline runs into a narrowing lane where the ego no longer fits in the drivable
    area, and the expert leaves that lane beforehand."""
    path, _ = pdm_centerline(s)
    s0 = float(path.project(s.initial_ego_state[:2]))
    q = np.arange(s0, min(s0 + 200.0, path.length), 1.0)
    poses = path.interpolate(q)
    hw = s.vehicle.half_width_m
    sides = np.vstack([path.from_frenet(q, np.full(len(q), hw))[:, :2],
                       path.from_frenet(q, np.full(len(q), -hw))[:, :2]])
    del poses
    out = s.map.distance_to_drivable_area(sides).max()
    lat = np.abs(path.frenet(s.ego_states[_iters(s), :2])[:, 1])
    return bool(out > 0.2 and lat.max() >= 2.0)


def sharp_turn_approached_fast(s: Scenario) -> bool:
    """The route has a bend of radius < 30 m that the speed limit would take at > 5 m/s^2,
    the ego approaches faster than 9 m/s and slows down for it."""
    path, _ = pdm_centerline(s)
    kappa = np.abs(path.curvature())
    if len(kappa) < 3:
        return False
    k_max = float(np.max(_moving_average(kappa, 9)))
    lim = speed_limit_at_ego(s)[s.num_history]
    v = s.ego_states[_iters(s), EgoIndex.VELOCITY_X]
    return bool(k_max > 1 / 30.0 and np.nan_to_num(lim) ** 2 * k_max > 5.0 and v[0] > 9.0
                and v.min() < 0.8 * v[0])


def cross_traffic_against_green(s: Scenario) -> bool:
    """A vehicle enters its connector on red while a crossing connector the ego uses is green."""
    tl = s.traffic_lights
    if not tl.connector_ids:
        return False
    route = set(s.route_roadblock_ids)
    ego_hits = s.map.objects_at_points(Layer.LANE_CONNECTOR, s.ego_states[:, :2])
    ego_conns = {c for row in ego_hits[s.num_history:] for c in row
                 if c in tl.connector_ids and s.map.lanes[c].roadblock_id in route}
    if not ego_conns:
        return False
    col = {c: k for k, c in enumerate(tl.connector_ids)}
    veh = np.flatnonzero(s.tracks.types == ObjectType.VEHICLE)
    for k in veh:
        valid = s.tracks.valid[:, k]
        xy = s.tracks.states[:, k, :2]
        for cid, c_col in col.items():
            if cid in ego_conns:
                continue
            lane = s.map.lanes[cid]
            ego_lines = [s.map.lanes[e].baseline.linestring for e in ego_conns]
            if not any(lane.baseline.linestring.intersects(el) for el in ego_lines):
                continue
            inside = valid & shapely.contains_xy(lane.polygon, xy[:, 0], xy[:, 1])
            fr = lane.baseline.frenet(xy)
            entering = inside & (fr[:, 0] < 3.0)
            red = tl.status[:, c_col] == TrafficLightStatus.RED
            ego_green = np.any(tl.status[:, [col[e] for e in ego_conns]] == TrafficLightStatus.GREEN,
                               axis=1)
            if np.any(entering & red & ego_green):
                return True
    return False


def pedestrian_steps_out(s: Scenario) -> bool:
    """A pedestrian away from any crosswalk walks into the ego lane ahead of the moving ego."""
    peds = np.flatnonzero(s.tracks.types == ObjectType.PEDESTRIAN)
    if not len(peds):
        return False
    cws = [a.polygon for a in s.map.areas.get(Layer.CROSSWALK, {}).values()]
    ahead, inlane = objects_in_path_frame(s, 1.5)
    it = _iters(s)
    v = s.ego_states[it, EgoIndex.VELOCITY_X]
    for k in peds:
        hit = inlane[it, k] & (ahead[it, k] < 50.0)
        if not hit.any():
            continue
        xy = s.tracks.states[it, k, :2][hit]
        on_cw = any(shapely.contains_xy(p, xy[:, 0], xy[:, 1]).any() for p in cws)
        if not on_cw and v[: int(np.argmax(hit)) + 1].max() > 5.0:
            return True
    return False


def _moving_average(x: FloatArray, n: int) -> FloatArray:
    if len(x) < n:
        return x
    return np.convolve(x, np.ones(n) / n, mode="valid")


PREDICATES: dict[str, Callable[[Scenario], bool]] = {
    "starting_left_turn": lambda s: turns(s, "LEFT"),
    "starting_right_turn": lambda s: turns(s, "RIGHT"),
    "starting_straight_traffic_light_intersection_traversal": red_to_green_traversal,
    "stopping_with_lead": stopping_with_lead,
    "high_lateral_acceleration": high_lateral_acceleration,
    "high_magnitude_speed": high_magnitude_speed,
    "low_magnitude_speed": low_magnitude_speed,
    "traversing_pickup_dropoff": traversing_pickup_dropoff,
    "waiting_for_pedestrian_to_cross": waiting_for_pedestrian_to_cross,
    "behind_long_vehicle": behind_long_vehicle,
    "stationary_in_traffic": stationary_in_traffic,
    "near_multiple_vehicles": near_multiple_vehicles,
    "changing_lane": changing_lane,
    "following_lane_with_lead": following_lane_with_lead,
    "hard_cones_intruding_lane": cones_block_default_paths,
    "hard_cross_traffic_running_red": cross_traffic_against_green,
    "hard_lane_end_early_merge": lane_end_needs_early_merge,
    "hard_sharp_turn_too_fast": sharp_turn_approached_fast,
    "hard_stopped_vehicle_blocking_lane": stopped_vehicle_blocks_default_paths,
    "hard_pedestrian_stepping_out": pedestrian_steps_out,
}
"""The defining-situation predicate of every built-in type."""


def defining_situation(s: Scenario) -> bool:
    """Whether a scenario shows the situation of its type (False for unknown types)."""
    fn = PREDICATES.get(s.scenario_type)
    return bool(fn(s)) if fn is not None else False
