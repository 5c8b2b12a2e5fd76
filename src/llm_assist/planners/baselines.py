"""Baseline planners: log replay (oracle), IDM along the route centerline, constant velocity.

* ``LogReplayPlanner`` is nuPlan's ``LogFuturePlanner``: the logged ego state of the current
  iteration followed by 16 logged future poses 0.5 s apart (8 s). Joining 0.5 s poses by chords
  is part of why a replay drifts from the log under the LQR controller, as in nuPlan. Where the
  scenario ends before 8 s of future, the last logged state is extended at constant velocity.
* ``IDMPlanner`` is nuPlan's ``IDMPlanner``: a lane path along the route found by breadth-first
  search, the IDM (target 10 m/s or the lane's speed limit, gap 1 m, headway 1.5 s, accel 1 m/s²,
  decel 3 m/s²) stepped 16 times by 0.5 s, with the lead taken as the nearest object or red-light
  connector in the square-capped corridor ahead (objects within 40 m).
* ``ConstantVelocityPlanner`` keeps the current speed and heading for 8 s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_polygons, principal_angle
from llm_assist.core.idm import idm_acceleration_scalar
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.units import DT_US
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.map import Lane, Map
from llm_assist.world.scenario import Scenario

FloatArray = npt.NDArray[np.float64]



# ------------------------------------------------------------------------------- log replay
class LogReplayPlanner(Planner):
    """The oracle: replays the logged expert (nuPlan's ``LogFuturePlanner``).

    Args:
        num_poses: Future poses after the current state.
        future_horizon_s: Time they span.
    """

    name = "log_replay"
    requires_scenario = True

    def __init__(self, num_poses: int = 16, future_horizon_s: float = 8.0) -> None:
        super().__init__()
        if num_poses < 1 or not future_horizon_s > 0:
            raise ValueError("LogReplayPlanner needs num_poses >= 1 and future_horizon_s > 0")
        self.num_poses = num_poses
        self.future_horizon_s = future_horizon_s
        self._scenario: Scenario | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        if scenario is None:
            raise ValueError("log_replay is an oracle: the simulator must pass the scenario")
        self._scenario = scenario

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        s = self._scenario
        if s is None:
            raise RuntimeError("log_replay was not initialised")
        k = s.index(planner_input.iteration)
        stride = max(1, round(self.future_horizon_s / self.num_poses / s.dt_s))
        idx = k + stride * np.arange(self.num_poses + 1)
        inside = idx < s.num_samples
        states = s.ego_states[idx[inside]]
        times = s.time_us[idx[inside]]
        if not inside.all():
            # Beyond the log: the last logged state extended at constant velocity.
            last, t_last = s.ego_states[-1], int(s.time_us[-1])
            extra_us = t_last + np.round((idx[~inside] - (s.num_samples - 1)) * s.dt_s * 1e6
                                         ).astype(np.int64)
            dt = (extra_us - t_last) / 1e6
            v, h = float(last[EgoIndex.VELOCITY_X]), float(last[EgoIndex.HEADING])
            ext = np.tile(last, (len(dt), 1))
            ext[:, EgoIndex.X] += v * math.cos(h) * dt
            ext[:, EgoIndex.Y] += v * math.sin(h) * dt
            ext[:, [EgoIndex.ACCELERATION_X, EgoIndex.ACCELERATION_Y]] = 0.0
            states = np.vstack([states, ext])
            times = np.concatenate([times, extra_us])
        return Trajectory(times.astype(np.int64), states.copy())


# ------------------------------------------------------------------------------------- IDM
@dataclass(frozen=True, slots=True)
class IDMPlannerConfig:
    """nuPlan's ``idm_planner.yaml``.

    Attributes:
        target_velocity_mps: Desired speed where the starting lane has no speed limit.
        min_gap_to_lead_agent_m: IDM jam distance.
        headway_time_s: IDM time headway.
        accel_max_mps2: IDM maximum acceleration.
        decel_max_mps2: IDM comfortable deceleration.
        planned_trajectory_samples: IDM steps of the plan.
        planned_trajectory_sample_interval_s: Step length.
        occupancy_map_radius_m: Objects farther than this from the ego centre are ignored.
    """

    target_velocity_mps: float = 10.0
    min_gap_to_lead_agent_m: float = 1.0
    headway_time_s: float = 1.5
    accel_max_mps2: float = 1.0
    decel_max_mps2: float = 3.0
    planned_trajectory_samples: int = 16
    planned_trajectory_sample_interval_s: float = 0.5
    occupancy_map_radius_m: float = 40.0

    def __post_init__(self) -> None:
        for name in ("target_velocity_mps", "accel_max_mps2", "decel_max_mps2",
                     "planned_trajectory_sample_interval_s", "occupancy_map_radius_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IDMPlannerConfig.{name} must be > 0")
        if self.planned_trajectory_samples < 1:
            raise ValueError("IDMPlannerConfig.planned_trajectory_samples must be >= 1")


class _CenterPath:
    """The ego path: lane baselines joined, parameterised by arc length (x, y linear, heading
    on unwrapped vertex headings)."""

    def __init__(self, xy: FloatArray) -> None:
        d = np.diff(xy, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        keep = np.concatenate([[True], seg > 1e-8])
        xy = xy[keep]
        d = np.diff(xy, axis=0)
        if len(xy) < 2:
            raise ValueError("the route centerline has fewer than two distinct points")
        h = np.arctan2(d[:, 1], d[:, 0])
        self.xy = xy
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
        self.heading = np.unwrap(np.append(h, h[-1]))
        self.line = shapely.linestrings(xy)
        self.end = float(self.s[-1])

    def poses(self, s: FloatArray) -> FloatArray:
        q = np.clip(s, 0.0, self.end)
        return np.column_stack([np.interp(q, self.s, self.xy[:, 0]),
                                np.interp(q, self.s, self.xy[:, 1]),
                                np.interp(q, self.s, self.heading)])

    def piece(self, s0: float, s1: float) -> FloatArray:
        """Vertices between two arc lengths (end points interpolated)."""
        a, b = max(0.0, min(s0, self.end)), max(0.0, min(s1, self.end))
        inner = (self.s > a) & (self.s < b)
        ends = self.poses(np.array([a, b]))[:, :2]
        return np.vstack([ends[:1], self.xy[inner], ends[1:]])


class IDMPlanner(Planner):
    """IDM along the route centerline (nuPlan's ``IDMPlanner``, see the module docstring)."""

    name = "idm"

    def __init__(self, config: IDMPlannerConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        base = config or IDMPlannerConfig()
        if overrides:
            from dataclasses import replace

            base = replace(base, **overrides)
        self.config = base
        self._map: Map | None = None
        self._route: tuple[str, ...] = ()
        self._route_lanes: set[str] = set()
        self._path: _CenterPath | None = None
        self._target = base.target_velocity_mps
        self._vehicle: VehicleParameters = PACIFICA
        self._last: dict[str, Any] = {}

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        m = initialization.map
        self._map = m
        self._route = tuple(r for r in initialization.route_roadblock_ids if r in m.roadblocks)
        self._route_lanes = {lid for r in self._route for lid in m.roadblocks[r].lane_ids}
        self._path = None
        self._target = self.config.target_velocity_mps

    def report(self) -> dict[str, Any]:
        return dict(self._last)

    # -- route
    def _starting_lane(self, center: FloatArray, footprint: Any) -> Lane:
        m = self._require_map()
        candidates = [lid for r in self._route[:2] for lid in m.roadblocks[r].lane_ids]
        if not candidates:
            raise ValueError("the route has no lanes")
        point = shapely.Point(center[0], center[1])
        best, best_d = None, math.inf
        for lid in candidates:
            lane = m.lanes[lid]
            if lane.polygon.contains(point):
                return lane
            d = float(lane.polygon.distance(footprint))
            if d < best_d:
                best, best_d = lane, d
        assert best is not None
        return best

    def _lane_sequence(self, start: Lane) -> list[Lane]:
        """Breadth-first search over route lanes for a lane sequence ending in the last route
        roadblock at the route's depth; else the deepest sequence found."""
        m = self._require_map()
        offset = 1 if len(self._route) > 1 and start.roadblock_id == self._route[1] else 0
        target_depth = len(self._route) - offset
        target_rb = self._route[-1]
        parent: dict[tuple[str, int], tuple[str, int] | None] = {(start.id, 1): None}
        queue: deque[tuple[str, int]] = deque([(start.id, 1)])
        end = (start.id, 1)
        while queue:
            lane_id, depth = queue.popleft()
            if depth > target_depth:
                break
            if m.lanes[lane_id].roadblock_id == target_rb and depth == target_depth:
                end = (lane_id, depth)
                break
            for nxt in m.lanes[lane_id].outgoing:
                key = (nxt, depth + 1)
                if nxt in self._route_lanes and key not in parent:
                    parent[key] = (lane_id, depth)
                    queue.append(key)
                    end = key
        seq: list[Lane] = []
        node: tuple[str, int] | None = end
        while node is not None:
            seq.append(m.lanes[node[0]])
            node = parent[node]
        return seq[::-1]

    def _require_map(self) -> Map:
        if self._map is None:
            raise RuntimeError("the IDM planner was not initialised")
        return self._map

    # -- planning
    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        cfg = self.config
        veh = self._vehicle
        ego = planner_input.ego_state
        h0 = float(ego[EgoIndex.HEADING])
        center = np.array([ego[EgoIndex.X] + veh.rear_axle_to_center_m * math.cos(h0),
                           ego[EgoIndex.Y] + veh.rear_axle_to_center_m * math.sin(h0), h0])
        footprint = box_polygons(center, veh.length_m, veh.width_m)
        if self._path is None:
            lanes = self._lane_sequence(self._starting_lane(center, footprint))
            self._path = _CenterPath(np.vstack([lane.baseline.xy for lane in lanes]))
            speed = math.hypot(float(ego[EgoIndex.VELOCITY_X]), float(ego[EgoIndex.VELOCITY_Y]))
            limit = lanes[0].speed_limit_mps or cfg.target_velocity_mps
            self._target = limit if limit > speed else speed
        path = self._path

        # Obstacles: objects near the ego, red route connectors.
        obs = planner_input.observation
        st = obs.states
        near = np.hypot(st[:, 0] - center[0], st[:, 1] - center[1]) < cfg.occupancy_map_radius_m
        idx = np.flatnonzero(near)
        geoms = list(box_polygons(st[idx, :3], st[idx, AgentIndex.LENGTH], st[idx, AgentIndex.WIDTH]))
        moving = [bool(obs.types[i] <= ObjectType.BICYCLE) for i in idx]
        speeds = [math.hypot(st[i, AgentIndex.VELOCITY_X], st[i, AgentIndex.VELOCITY_Y]) for i in idx]
        headings = [float(st[i, AgentIndex.HEADING]) for i in idx]
        m = self._require_map()
        for cid, status in planner_input.traffic_lights.items():
            if status == TrafficLightStatus.RED and cid in self._route_lanes and cid in m.lanes:
                geoms.append(m.lanes[cid].polygon)
                moving.append(False)
                speeds.append(0.0)
                headings.append(0.0)
        geom_arr = np.array(geoms, dtype=object)

        progress = float(shapely.line_locate_point(path.line, shapely.Point(center[0], center[1])))
        velocity = float(ego[EgoIndex.VELOCITY_X])
        dt = cfg.planned_trajectory_sample_interval_s
        horizon = cfg.planned_trajectory_samples * dt
        prog = [progress]
        vel = [velocity]
        ego_poly = footprint
        ego_h = h0
        lead_ids: list[int] = []
        for _ in range(cfg.planned_trajectory_samples):
            lead_dist, lead_v, length_rear = path.end - progress, 0.0, veh.length_m / 2.0
            lead = -1
            if len(geoms):
                s0 = max(0.0, min(progress, path.end))
                s1 = max(0.0, min(progress + abs(velocity) * horizon, path.end))
                corridor = shapely.union(
                    shapely.buffer(shapely.linestrings(path.piece(s0, s1)), veh.width_m / 2.0,
                                   cap_style="square"), ego_poly)
                hit = np.flatnonzero(shapely.intersects(geom_arr, corridor))
                if len(hit):
                    dist = shapely.distance(ego_poly, geom_arr[hit])
                    j = int(hit[int(np.argmin(dist))])
                    lead = j
                    lead_dist, length_rear = float(np.min(dist)), 0.0
                    lead_v = (speeds[j] * math.cos(principal_angle(headings[j] - ego_h))) if moving[j] else 0.0
            lead_ids.append(lead)
            v_dot = idm_acceleration_scalar(
                velocity, lead_v, lead_dist - length_rear, self._target,
                cfg.min_gap_to_lead_agent_m, cfg.headway_time_s, cfg.accel_max_mps2,
                cfg.decel_max_mps2, 4.0)
            progress += dt * velocity
            velocity = max(velocity + dt * min(max(-cfg.decel_max_mps2, v_dot),
                                               cfg.accel_max_mps2), 0.0)
            prog.append(progress)
            vel.append(velocity)
            c = path.poses(np.array([progress]))[0]
            ego_h = float(c[2])
            ego_poly = box_polygons(c, veh.length_m, veh.width_m)
        centers = path.poses(np.array(prog))
        out = np.zeros((len(prog), len(EgoIndex)))
        out[:, EgoIndex.X] = centers[:, 0] - veh.rear_axle_to_center_m * np.cos(centers[:, 2])
        out[:, EgoIndex.Y] = centers[:, 1] - veh.rear_axle_to_center_m * np.sin(centers[:, 2])
        out[:, EgoIndex.HEADING] = principal_angle(centers[:, 2])
        out[:, EgoIndex.VELOCITY_X] = vel
        first = lead_ids[0]
        self._last = {"target_velocity_mps": self._target,
                      "lead": (None if first < 0 else
                               obs.tokens[idx[first]] if first < len(idx) else "red_light")}
        step_us = round(dt * 1e6)
        times = planner_input.now_us + step_us * np.arange(len(prog), dtype=np.int64)
        return Trajectory(times, out)


# ----------------------------------------------------------------------- constant velocity
class ConstantVelocityPlanner(Planner):
    """Keeps the current speed and heading (a straight line), 8 s at 0.1 s."""

    name = "constant_velocity"

    def __init__(self, horizon_s: float = 8.0) -> None:
        super().__init__()
        if not horizon_s > 0:
            raise ValueError("ConstantVelocityPlanner.horizon_s must be > 0")
        self.num_steps = math.ceil(horizon_s * 1e6 / DT_US - 1e-9)

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Nothing to prepare."""

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        ego = planner_input.ego_state
        t = np.arange(self.num_steps + 1) * (DT_US / 1e6)
        v = float(ego[EgoIndex.VELOCITY_X])
        h = float(ego[EgoIndex.HEADING])
        out = np.zeros((len(t), len(EgoIndex)))
        out[:, EgoIndex.X] = float(ego[EgoIndex.X]) + v * math.cos(h) * t
        out[:, EgoIndex.Y] = float(ego[EgoIndex.Y]) + v * math.sin(h) * t
        out[:, EgoIndex.HEADING] = h
        out[:, EgoIndex.VELOCITY_X] = v
        times = planner_input.now_us + DT_US * np.arange(len(t), dtype=np.int64)
        return Trajectory(times, out)
