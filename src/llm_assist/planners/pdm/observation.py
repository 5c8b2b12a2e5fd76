"""Observation of PDM-Closed (reference ``observation/pdm_observation.py``): object filtering, constant-velocity forecast, red lights.

The reference builds 41 shapely STRtrees (one per 0.2 s forecast sample) over the object boxes.
Here the forecast is an array: every box is translated (never rotated) along its travel heading,
so the box at 10 Hz index ``t`` is ``corners0 + (stride * (t // stride)) * dt * dxy``
(odd indices reuse the previous even sample, quirk 17). Collision, TTC and lead queries then run
on these arrays with the exact box kernels of :mod:`~llm_assist.planners.pdm.boxes`; only red
lights (lane-connector polygons) stay shapely geometries.

Token order follows the reference occupancy maps: static objects, vehicles, pedestrians, bicycles
(each nearest-first and capped), then red lights.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners, wrap_angle
from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.planners.pdm.boxes import boxes_intersect
from llm_assist.planners.pdm.config import ObservationConfig, SamplingConfig
from llm_assist.world.map import Map
from llm_assist.world.scenario import Observation

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["RED_LIGHT_PREFIX", "Forecast", "build_forecast", "overlapping_tokens"]

RED_LIGHT_PREFIX = "red_light"
"""Red-light tokens are ``red_light_<lane connector id>``."""


@dataclass(frozen=True, eq=False)
class Forecast:
    """Objects around the ego for one planning step, forecast at constant velocity.

    Attributes:
        tokens: ``(K,)`` track tokens of the boxes (static, vehicles, pedestrians, bicycles).
        types: ``(K,)`` ``ObjectType`` codes.
        is_agent: ``(K,)`` vehicles, pedestrians and bicycles.
        corners: ``(K, 4, 2)`` box corners at t = 0 (FL, RL, RR, FR).
        centers: ``(K, 2)`` box centres at t = 0.
        headings: ``(K,)`` box headings [rad].
        radii: ``(K,)`` bounding-circle radii [m].
        half_lengths: ``(K,)`` half box lengths [m].
        half_widths: ``(K,)`` half box widths [m].
        cos_h: ``(K,)`` cosine of the box heading.
        sin_h: ``(K,)`` sine of the box heading.
        speeds: ``(K,)`` speed magnitudes [m/s] (agents; 0 for static objects).
        dxy: ``(K, 2)`` forecast velocity [m/s] along the travel heading (0 for static objects).
        red_light_tokens: ``(R,)`` tokens of red lights on route connectors.
        red_light_polygons: ``(R,)`` their connector polygons.
        dt_s: Sampling interval.
        stride: Forecast resolution in steps.
    """

    tokens: tuple[str, ...]
    types: npt.NDArray[np.int8]
    is_agent: BoolArray
    corners: FloatArray
    centers: FloatArray
    headings: FloatArray
    radii: FloatArray
    half_lengths: FloatArray
    half_widths: FloatArray
    cos_h: FloatArray
    sin_h: FloatArray
    speeds: FloatArray
    dxy: FloatArray
    red_light_tokens: tuple[str, ...]
    red_light_polygons: npt.NDArray[np.object_]
    dt_s: float
    stride: int

    @property
    def num_boxes(self) -> int:
        """Number of object boxes K."""
        return len(self.tokens)

    @property
    def all_tokens(self) -> tuple[str, ...]:
        """Box tokens followed by red-light tokens (the reference occupancy-map order)."""
        return self.tokens + self.red_light_tokens

    def sample_time_s(self, t: npt.ArrayLike) -> FloatArray:
        """Forecast time [s] of 10 Hz indices ``t``: ``stride * (t // stride) * dt``."""
        s = (np.asarray(t) // self.stride) * self.stride
        return np.asarray(s, np.float64) * self.dt_s

    def corners_at(self, t: int) -> FloatArray:
        """Box corners ``(K, 4, 2)`` at 10 Hz index ``t``."""
        dt = float(self.sample_time_s(t))
        return self.corners + dt * self.dxy[:, None, :]

    def centers_at(self, t: npt.ArrayLike) -> FloatArray:
        """Box centres ``(..., K, 2)`` at 10 Hz indices ``t`` (any shape)."""
        dt = self.sample_time_s(t)
        return self.centers + dt[..., None, None] * self.dxy


_AGENT_TYPES = (int(ObjectType.VEHICLE), int(ObjectType.PEDESTRIAN), int(ObjectType.BICYCLE))


def _type_groups(types: npt.NDArray[np.int8], cfg: ObservationConfig) -> list[tuple[
        npt.NDArray[np.bool_], int]]:
    vehicle, pedestrian, bicycle = (types == t for t in _AGENT_TYPES)
    static = ~(vehicle | pedestrian | bicycle)
    return [(static, cfg.max_static_objects), (vehicle, cfg.max_vehicles),
            (pedestrian, cfg.max_pedestrians), (bicycle, cfg.max_bicycles)]


def build_forecast(
    observation: Observation,
    ego_center: FloatArray,
    traffic_lights: Mapping[str, TrafficLightStatus],
    route_lane_ids: Iterable[str],
    scene_map: Map,
    ignored: set[str] | frozenset[str],
    obs_cfg: ObservationConfig,
    sampling: SamplingConfig,
) -> Forecast:
    """Filter, sort and forecast the observed objects (reference ``observation/pdm_object_manager.py``, ``observation/pdm_occupancy_map.py``).

    Args:
        observation: Current tracked objects (box centres, map-frame velocities).
        ego_center: Ego box centre ``(2,)``.
        traffic_lights: Status per lane connector id.
        route_lane_ids: Lanes / connectors of the route (red lights elsewhere are ignored).
        scene_map: The map (connector polygons).
        ignored: Tokens dropped from the observation (the accumulated collided ids).
        obs_cfg: Radius and caps.
        sampling: Time grid.
    """
    states = np.asarray(observation.states, np.float64).reshape(-1, len(AgentIndex))
    types = np.asarray(observation.types, np.int8).reshape(-1)
    ego_xy = np.asarray(ego_center, np.float64)
    dx = states[:, AgentIndex.X] - ego_xy[0]
    dy = states[:, AgentIndex.Y] - ego_xy[1]
    dist = np.sqrt(dx * dx + dy * dy)  # the same floats as sqrt(sum(d ** 2, -1)) over (x, y)
    keep = np.ones(len(states), bool)
    if obs_cfg.map_radius_m:
        keep &= dist <= obs_cfg.map_radius_m
    if ignored:
        keep &= np.fromiter((t not in ignored for t in observation.tokens), bool, len(states))
    selected: list[npt.NDArray[np.intp]] = []
    for mask, cap in _type_groups(types, obs_cfg):
        idx = np.flatnonzero(mask & keep)
        idx = idx[np.argsort(dist[idx], kind="stable")][:cap]
        selected.append(idx)
    sel = np.concatenate(selected) if selected else np.zeros(0, np.intp)
    st = states[sel]
    tps = types[sel]
    heading = st[:, AgentIndex.HEADING]
    length, width = st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH]
    corners = box_corners(st[:, :3], length, width)
    is_agent = (tps == _AGENT_TYPES[0]) | (tps == _AGENT_TYPES[1]) | (tps == _AGENT_TYPES[2])
    vx, vy = st[:, AgentIndex.VELOCITY_X], st[:, AgentIndex.VELOCITY_Y]
    speed = np.hypot(vx, vy)
    forward = np.abs(wrap_angle(heading - np.arctan2(vy, vx))) < np.pi / 2
    travel = np.where(forward, heading, wrap_angle(heading + np.pi))
    dxy = np.stack([np.cos(travel) * speed, np.sin(travel) * speed], -1)
    dxy[~is_agent] = 0.0
    speed = np.where(is_agent, speed, 0.0)

    route_lanes = set(route_lane_ids)
    rl_tokens: list[str] = []
    rl_polys: list[shapely.Polygon] = []
    for connector_id, status in traffic_lights.items():
        cid = str(connector_id)
        if status == TrafficLightStatus.RED and cid in route_lanes:
            rl_tokens.append(f"{RED_LIGHT_PREFIX}_{cid}")
            rl_polys.append(scene_map.lanes[cid].polygon)
    rl_arr = np.empty(len(rl_polys), dtype=object)
    rl_arr[:] = rl_polys
    return Forecast(
        tokens=tuple([observation.tokens[i] for i in sel.tolist()]),
        types=tps,
        is_agent=is_agent,
        corners=corners,
        centers=st[:, :2].copy(),
        headings=heading.copy(),
        radii=np.hypot(length, width) / 2.0,
        half_lengths=length / 2.0,
        half_widths=width / 2.0,
        cos_h=np.cos(heading),
        sin_h=np.sin(heading),
        speeds=speed,
        dxy=dxy,
        red_light_tokens=tuple(rl_tokens),
        red_light_polygons=rl_arr,
        dt_s=sampling.dt_s,
        stride=sampling.forecast_stride,
    )


def overlapping_tokens(forecast: Forecast, ego_corners: FloatArray) -> list[str]:
    """Tokens the ego footprint ``(4, 2)`` overlaps now (reference ``observation/pdm_occupancy_map.py``, collided ids).

    Boxes count on any contact; a red light only if the footprint lies entirely within its
    connector polygon.
    """
    out: list[str] = []
    if forecast.num_boxes:
        hit = boxes_intersect(ego_corners[None], forecast.corners)
        out.extend(forecast.tokens[i] for i in np.flatnonzero(hit))
    if len(forecast.red_light_polygons):
        footprint = shapely.Polygon(ego_corners)
        within = shapely.within(footprint, forecast.red_light_polygons)
        out.extend(forecast.red_light_tokens[i] for i in np.flatnonzero(within))
    return out
