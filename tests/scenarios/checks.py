"""Independent checks of an expert log (shapely geometry, no generator internals)."""

from __future__ import annotations

import numpy as np
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex, EgoIndex, TrafficLightStatus
from llm_assist.world.map import Layer
from llm_assist.world.scenario import Scenario


def ego_polygons(s: Scenario) -> np.ndarray:
    centre = s.vehicle.rear_axle_to_center(s.ego_states[:, :3])
    return shapely.polygons(box_corners(centre, s.vehicle.length_m, s.vehicle.width_m))


def min_clearance(s: Scenario) -> float:
    """Smallest distance between the ego box and any valid object box over all samples."""
    if s.tracks.num_tracks == 0:
        return np.inf
    st = s.tracks.states
    boxes = shapely.polygons(box_corners(st[..., :3], st[..., AgentIndex.LENGTH],
                                         st[..., AgentIndex.WIDTH]))
    ego = ego_polygons(s)[:, None]
    dist = shapely.distance(ego, boxes)
    return float(np.where(s.tracks.valid, dist, np.inf).min())


def collisions(s: Scenario) -> list[tuple[int, str]]:
    """(sample, token) of every ego-object box overlap."""
    if s.tracks.num_tracks == 0:
        return []
    st = s.tracks.states
    boxes = shapely.polygons(box_corners(st[..., :3], st[..., AgentIndex.LENGTH],
                                         st[..., AgentIndex.WIDTH]))
    hit = shapely.intersects(ego_polygons(s)[:, None], boxes) & s.tracks.valid
    return [(int(t), s.tracks.tokens[k]) for t, k in zip(*np.nonzero(hit), strict=True)]


def max_off_drivable(s: Scenario) -> float:
    """Largest distance of an ego corner outside the drivable area [m]."""
    centre = s.vehicle.rear_axle_to_center(s.ego_states[:, :3])
    corners = box_corners(centre, s.vehicle.length_m, s.vehicle.width_m).reshape(-1, 2)
    return float(s.map.distance_to_drivable_area(corners).max())


def speed_excess(s: Scenario) -> float:
    """Largest amount by which the expert exceeds the limit of the lane under its rear axle."""
    pts = s.ego_states[:, :2]
    lanes = s.map.objects_at_points(Layer.LANE, pts)
    conns = s.map.objects_at_points(Layer.LANE_CONNECTOR, pts)
    worst = -np.inf
    for k in range(len(pts)):
        limits = [s.map.lanes[i].speed_limit_mps for i in (lanes[k] or conns[k])]
        limits = [x for x in limits if x is not None]
        if limits:
            worst = max(worst, float(s.ego_states[k, EgoIndex.VELOCITY_X] - min(limits)))
    return worst


def red_light_violations(s: Scenario) -> list[tuple[int, str]]:
    """(sample, connector) where the ego's front bumper crosses the start of a signalised route
    connector while it is red."""
    route = set(s.route_roadblock_ids)
    c = s.vehicle.rear_axle_to_center(s.ego_states[:, :3])
    front = c[:, :2] + s.vehicle.half_length_m * np.column_stack([np.cos(c[:, 2]),
                                                                  np.sin(c[:, 2])])
    out = []
    for col, cid in enumerate(s.traffic_lights.connector_ids):
        lane = s.map.lanes[cid]
        if lane.roadblock_id not in route:
            continue
        p0 = lane.baseline.xy[0]
        h0 = lane.baseline.heading[0]
        d = front - p0
        lon = d[:, 0] * np.cos(h0) + d[:, 1] * np.sin(h0)
        lat = -d[:, 0] * np.sin(h0) + d[:, 1] * np.cos(h0)
        crossing = np.flatnonzero((lon[:-1] < 0) & (lon[1:] >= 0) & (np.abs(lat[1:]) < 2.0))
        for k in crossing:
            if s.traffic_lights.status[k + 1, col] == TrafficLightStatus.RED:
                out.append((int(k + 1), cid))
    return out


def kinematic_residuals(s: Scenario) -> dict[str, float]:
    """Largest mismatch between the logged state fields and finite differences of the poses."""
    e = s.ego_states
    dt = s.dt_s
    step = np.hypot(*np.diff(e[:, :2], axis=0).T)
    v_mid = 0.5 * (e[1:, EgoIndex.VELOCITY_X] + e[:-1, EgoIndex.VELOCITY_X])
    dh = np.diff(np.unwrap(e[:, EgoIndex.HEADING]))
    w_mid = 0.5 * (e[1:, EgoIndex.ANGULAR_VELOCITY] + e[:-1, EgoIndex.ANGULAR_VELOCITY])
    dv = np.diff(e[:, EgoIndex.VELOCITY_X])
    kappa = np.tan(e[:, EgoIndex.STEERING_ANGLE]) / s.vehicle.wheel_base_m
    return {
        "speed_m": float(np.max(np.abs(step - v_mid * dt))),
        "heading_rad": float(np.max(np.abs(dh - w_mid * dt))),
        "accel_mps": float(np.max(np.abs(dv - e[:-1, EgoIndex.ACCELERATION_X] * dt))),
        "lateral_mps2": float(np.max(np.abs(e[:, EgoIndex.ACCELERATION_Y]
                                            - kappa * e[:, EgoIndex.VELOCITY_X] ** 2))),
        "yaw_rate_radps": float(np.max(np.abs(e[:, EgoIndex.ANGULAR_VELOCITY]
                                              - kappa * e[:, EgoIndex.VELOCITY_X]))),
        "side_slip_mps": float(np.max(np.abs(e[:, EgoIndex.VELOCITY_Y]))),
    }
