"""Reactive observations: nuPlan's IDM agents (``IDMAgents``, spec ``nuplan_metrics.md`` §4).

The vehicles of the first frame that lie on a lane (or, inside an intersection, on a lane
connector) become IDM agents: each follows its logged lane and extends its route through the
straightest eligible connector, keeps a distance to whatever occupies its corridor (the ego, other
agents, pedestrians and static objects, stop lines of red connectors on its route) and never leaves
its path. Pedestrians and static objects are replayed from the log; bicycles and vehicles that
appear later are not observed at all.

Faithfulness: agents are updated one after the other in creation order, and each sees the
already-updated footprints of the earlier ones, exactly as the reference. The distance to the lead
is the polygon distance between the agent's own occupancy entry (its box at the first update, then
its projected footprint: box ∪ path from its rear to 1.5 s of travel ahead) and the nearest entry
intersecting its corridor, so agents brake for vehicles behind them whose footprint reaches into
their corridor, as in nuPlan. The quirks of nuPlan's paths are in ``idm_path``.

Speed: geometry is built only where it can matter. A vectorised broad phase bounds every
occupancy entry by a disc (covering both its old and its new shape) and every corridor by a
box; agents with nothing near their corridor take the free-road IDM step in one vectorised
update, and only the others run the exact shapely checks. Ties between equally near entries are
broken by occupancy order (agents in creation order, then the ego, open-loop objects, stop lines);
the reference leaves this to its STR-tree.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_polygons
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.sim.agents.base import AgentsModel
from llm_assist.sim.agents.idm_path import AgentPath, path_from_states, polyline_curvature
from llm_assist.sim.config import IDMAgentsConfig
from llm_assist.world.map import Lane, Layer, Map
from llm_assist.world.scenario import Observation, Scenario, Tracks

FloatArray = npt.NDArray[np.float64]

_HEADING_LOOKAHEAD_M = 0.5
"""Distance along a baseline used for the heading of a snapped pose (nuPlan's map objects)."""

_TWO_PI = 2.0 * math.pi


def _principal(angle: float) -> float:
    return (angle + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True, slots=True)
class AgentUpdate:
    """What one agent was given and became in one update (for tests and debugging).

    Attributes:
        token: The agent's track token.
        lead_id: Occupancy entry taken as the lead (``"ego"``, a track token, ``stop_line_<id>``),
            or None on a free road.
        lead_distance_m: Distance handed to the IDM (free road: path left to go).
        lead_velocity_mps: Lead speed along the agent's heading.
        lead_length_rear_m: Lead rear length handed to the IDM (free road: half the agent length).
        progress_m: Path progress after the update.
        velocity_mps: Path speed after the update.
        target_velocity_mps: Desired speed used by the update.
        route: Lane / connector ids of the route after the update.
    """

    token: str
    lead_id: str | None
    lead_distance_m: float
    lead_velocity_mps: float
    lead_length_rear_m: float
    progress_m: float
    velocity_mps: float
    target_velocity_mps: float
    route: tuple[str, ...]


def _box(x: float, y: float, h: float, length: float, width: float) -> Any:
    """Polygon of one oriented box (corners FL, RL, RR, FR), without array overhead."""
    c, sn = math.cos(h), math.sin(h)
    lx, ly = length / 2.0 * c, length / 2.0 * sn
    wx, wy = -width / 2.0 * sn, width / 2.0 * c
    return shapely.polygons(np.array([[x + lx + wx, y + ly + wy], [x - lx + wx, y - ly + wy],
                                      [x - lx - wx, y - ly - wy], [x + lx - wx, y + ly - wy]]))


class _Footprint:
    """An agent's projected footprint, built lazily: (path piece buffer, box) polygons."""

    __slots__ = ("_parts", "end", "length", "path", "pose", "start", "width")

    def __init__(self, path: AgentPath, start: float, end: float, pose: tuple[float, float, float],
                 length: float, width: float) -> None:
        self.path, self.start, self.end, self.pose = path, start, end, pose
        self.length, self.width = length, width
        self._parts: tuple[Any, ...] | None = None

    def parts(self) -> tuple[Any, ...]:
        if self._parts is None:
            piece = self.path.trim_buffer(self.start, self.end, self.width / 2.0)
            self._parts = (piece, _box(*self.pose, self.length, self.width))
        return self._parts


class _Box:
    """A fixed polygon entry (an agent's initial box, the ego, an object, a stop line)."""

    __slots__ = ("_parts",)

    def __init__(self, polygon: Any) -> None:
        self._parts = (polygon,)

    def parts(self) -> tuple[Any, ...]:
        return self._parts


_Geometry = _Footprint | _Box
_Entry = tuple[str, _Geometry, bool, float, float]


class _LaneCache:
    """Per-map data of lanes the agents need (discrete paths, start curvature, stop lines)."""

    def __init__(self, scn_map: Map) -> None:
        self.map = scn_map
        self._discrete: dict[str, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._curvature: dict[str, float] = {}
        self._stop_lines: dict[str, list[tuple[str, Any]]] = {}
        segs = [np.max(np.hypot(*np.diff(lane.baseline.xy, axis=0).T))
                for lane in scn_map.lanes.values() if len(lane.baseline) > 1]
        self.max_segment_m = float(max(segs)) if segs else 0.0

    def discrete_path(self, lane: Lane) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Baseline vertices and their headings (each pointing to the next vertex)."""
        out = self._discrete.get(lane.id)
        if out is None:
            xy = lane.baseline.xy
            d = np.diff(xy, axis=0)
            h = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
            h = np.append(h, h[-1] if len(h) else 0.0)
            out = (xy[:, 0].copy(), xy[:, 1].copy(), h)
            self._discrete[lane.id] = out
        return out

    def start_curvature(self, lane: Lane) -> float:
        """|curvature| of a baseline at its start (3-point circle, 2 m spacing)."""
        k = self._curvature.get(lane.id)
        if k is None:
            k = abs(polyline_curvature(lane.baseline.xy, 0.0))
            self._curvature[lane.id] = k
        return k

    def stop_lines(self, lane: Lane) -> list[tuple[str, Any]]:
        """Stop lines ``(id, polygon)`` of a signalised connector: those of its traffic light that
        intersect its baseline, else the one nearest to the baseline start."""
        out = self._stop_lines.get(lane.id)
        if out is None:
            areas = self.map.areas.get(Layer.STOP_LINE, {})
            cands = [(sid, areas[sid].polygon) for sid in lane.stop_line_ids if sid in areas]
            line = lane.baseline.linestring
            out = [c for c in cands if c[1].intersects(line)]
            if not out and cands:
                start = shapely.Point(lane.baseline.xy[0])
                out = [min(cands, key=lambda c: c[1].distance(start))]
            self._stop_lines[lane.id] = out
        return out


class IDMAgents(AgentsModel):
    """nuPlan's reactive IDM agents (see the module docstring)."""

    name = "idm"

    def __init__(self, config: IDMAgentsConfig | None = None, *, record_updates: bool = False) -> None:
        """Args:
            config: Agent parameters (nuPlan's reactive challenge by default).
            record_updates: Keep what each agent was given at the last update in
                ``last_updates`` (tests and debugging; costs a little time).
        """
        self.config = config or IDMAgentsConfig()
        self.record_updates = record_updates
        self._scenario: Scenario | None = None
        self.last_updates: list[AgentUpdate] = []
        self.spawned: tuple[str, ...] = ()
        self.not_spawned: tuple[str, ...] = ()

    # ---------------------------------------------------------------------------------- setup
    def reset(self, scenario: Scenario) -> None:
        """Spawn the agents from the vehicles of iteration 0 of ``scenario``."""
        cfg = self.config
        self._scenario = scenario
        self._lanes = _LaneCache(scenario.map)
        self._iteration = 0
        self._records: list[tuple[tuple[str, ...], npt.NDArray[np.int8], FloatArray]] = []
        self._observation: Observation | None = None
        self.last_updates = []
        tracks = scenario.tracks
        self._open_loop_mask = np.isin(tracks.types, np.array(sorted(cfg.open_loop_types), np.int8))
        veh = scenario.vehicle
        self._ego_length, self._ego_width = veh.length_m, veh.width_m
        self._ego_offset = veh.rear_axle_to_center_m

        obs_idx = scenario.index(0)
        valid0 = tracks.valid[obs_idx]
        ol = np.flatnonzero(valid0 & self._open_loop_mask)
        check: list[Any] = list(box_polygons(tracks.states[obs_idx, ol, :3],
                                             tracks.states[obs_idx, ol, AgentIndex.LENGTH],
                                             tracks.states[obs_idx, ol, AgentIndex.WIDTH]))
        check.append(self._ego_polygon(scenario.initial_ego_state))

        tokens: list[str] = []
        lengths, widths, progress, speeds, targets = [], [], [], [], []
        paths: list[AgentPath] = []
        routes: list[deque[str]] = []
        geoms: list[_Geometry] = []
        dropped: list[str] = []
        target = cfg.target_velocity_mps
        for j in np.flatnonzero(valid0 & (tracks.types == ObjectType.VEHICLE)):
            state = tracks.states[obs_idx, j]
            token = tracks.tokens[j]
            start = self._starting_segment(float(state[0]), float(state[1]), float(state[2]))
            if start is None:
                dropped.append(token)
                continue
            lane, prog = start
            sx, sy, sh = self._nearest_pose(lane, float(state[0]), float(state[1]))
            box = _box(sx, sy, sh, float(state[AgentIndex.LENGTH]), float(state[AgentIndex.WIDTH]))
            if bool(np.any(shapely.intersects(box, np.array(check, dtype=object)))):
                dropped.append(token)
                continue
            try:
                path = path_from_states(*self._lanes.discrete_path(lane))
            except ValueError:  # a baseline too short for a path: the reference would crash
                dropped.append(token)
                continue
            check.append(box)
            if lane.speed_limit_mps:  # nuPlan: `speed_limit_mps or target_velocity` (chained)
                target = lane.speed_limit_mps
            tokens.append(token)
            lengths.append(float(state[AgentIndex.LENGTH]))
            widths.append(float(state[AgentIndex.WIDTH]))
            progress.append(prog)
            speeds.append(math.hypot(float(state[AgentIndex.VELOCITY_X]),
                                     float(state[AgentIndex.VELOCITY_Y])))
            targets.append(target)
            paths.append(path)
            routes.append(deque([lane.id], maxlen=cfg.max_route_length))
            geoms.append(_Box(box))

        n = len(tokens)
        self._tokens = tokens
        self._length = np.array(lengths, dtype=np.float64)
        self._width = np.array(widths, dtype=np.float64)
        self._progress = np.array(progress, dtype=np.float64)
        self._velocity = np.array(speeds, dtype=np.float64)
        self._target = np.array(targets, dtype=np.float64)
        self._paths = paths
        self._routes = routes
        self._geoms = geoms
        self._active = np.ones(n, dtype=bool)
        self._start = np.array([p.start for p in paths], dtype=np.float64)
        self._end = np.array([p.end for p in paths], dtype=np.float64)
        self._seg = np.array([max(self._lanes.max_segment_m, p.max_segment_m) for p in paths],
                             dtype=np.float64)
        lanes = [scenario.map.lanes[r[-1]] for r in routes]
        self._end_limit = np.array([lane.speed_limit_mps or 0.0 for lane in lanes], np.float64)
        self._signalised = [{lane.id} if lane.has_traffic_light else set() for lane in lanes]
        self._pose = np.zeros((n, 3))
        for k in range(n):
            self._pose[k] = paths[k].state(paths[k].clamp(progress[k]))
        self.spawned = tuple(tokens)
        self.not_spawned = tuple(dropped)

    def _require(self) -> Scenario:
        if self._scenario is None:
            raise RuntimeError("IDMAgents.reset(scenario) must be called first")
        return self._scenario

    def _ego_polygon(self, ego: FloatArray) -> Any:
        x, y, h = self._ego_center(ego)
        return _box(float(x), float(y), float(h), self._ego_length, self._ego_width)

    def _ego_center(self, ego: FloatArray) -> FloatArray:
        h = float(ego[EgoIndex.HEADING])
        return np.array([float(ego[EgoIndex.X]) + self._ego_offset * math.cos(h),
                         float(ego[EgoIndex.Y]) + self._ego_offset * math.sin(h), h])

    def _starting_segment(self, x: float, y: float, heading: float) -> tuple[Lane, float] | None:
        """The lane (or connector, inside an intersection) under a vehicle, by closest raw
        heading difference, and the progress of the vehicle centre along it."""
        m = self._lanes.map
        ids = m.objects_at_point(Layer.LANE, x, y)
        if not ids:
            if not m.points_in_layer(Layer.INTERSECTION, [[x, y]])[0]:
                return None
            ids = m.objects_at_point(Layer.LANE_CONNECTOR, x, y)
            if not ids:
                return None
        lanes = [m.lanes[i] for i in ids]
        diffs = [abs(self._nearest_pose(lane, x, y)[2] - heading) for lane in lanes]
        best = lanes[int(np.argmin(diffs))]
        prog = float(shapely.line_locate_point(best.baseline.linestring, shapely.Point(x, y)))
        return best, prog

    @staticmethod
    def _nearest_pose(lane: Lane, x: float, y: float) -> tuple[float, float, float]:
        """Nearest baseline point with the heading towards the point 0.5 m further (or from the
        point 0.5 m before, at the end)."""
        line = lane.baseline.linestring
        arc = float(shapely.line_locate_point(line, shapely.Point(x, y)))
        p1 = shapely.line_interpolate_point(line, arc)
        p2 = shapely.line_interpolate_point(line, arc + _HEADING_LOOKAHEAD_M)
        x1, y1 = shapely.get_x(p1), shapely.get_y(p1)
        x2, y2 = shapely.get_x(p2), shapely.get_y(p2)
        if x1 == x2 and y1 == y2:
            p0 = shapely.line_interpolate_point(line, arc - _HEADING_LOOKAHEAD_M)
            return float(x1), float(y1), math.atan2(y1 - shapely.get_y(p0), x1 - shapely.get_x(p0))
        return float(x1), float(y1), math.atan2(y2 - y1, x2 - x1)

    # ------------------------------------------------------------------------------ observing
    def observation(self) -> Observation:
        """The agents (creation order) and the logged open-loop objects of this iteration."""
        if self._observation is not None:
            return self._observation
        s = self._require()
        act = np.flatnonzero(self._active)
        pose = self._pose[act]
        v = self._velocity[act]
        agents = np.column_stack([
            pose, self._length[act], self._width[act], v * np.cos(pose[:, 2]), v * np.sin(pose[:, 2]),
        ]) if len(act) else np.zeros((0, len(AgentIndex)))
        idx = s.index(self._iteration)
        ol = np.flatnonzero(s.tracks.valid[idx] & self._open_loop_mask)
        tokens = tuple(self._tokens[k] for k in act) + tuple(s.tracks.tokens[k] for k in ol)
        types = np.concatenate([np.full(len(act), ObjectType.VEHICLE, np.int8), s.tracks.types[ol]])
        states = np.concatenate([agents, s.tracks.states[idx, ol]], axis=0)
        obs = Observation(tokens, types, states)
        self._observation = obs
        if len(self._records) == self._iteration:
            self._records.append((tokens, types, states))
        return obs

    def tracks(self, num_samples: int) -> Tracks:
        """Observed objects of iterations ``0 .. num_samples - 1`` (union of tokens)."""
        recs = self._records[:num_samples]
        order: dict[str, int] = {}
        types: list[int] = []
        for tokens, tps, _ in recs:
            for tok, tp in zip(tokens, tps.tolist(), strict=True):
                if tok not in order:
                    order[tok] = len(order)
                    types.append(tp)
        t, n = len(recs), len(order)
        states = np.zeros((t, n, len(AgentIndex)))
        valid = np.zeros((t, n), dtype=bool)
        for k, (tokens, _, st) in enumerate(recs):
            cols = np.array([order[tok] for tok in tokens], dtype=np.int64)
            if len(cols):
                states[k, cols] = st
                valid[k, cols] = True
        return Tracks(tuple(order), np.array(types, dtype=np.int8), states, valid)

    # ------------------------------------------------------------------------------- updating
    def update(self, iteration: int, next_iteration: int, ego_state: FloatArray) -> None:
        """Propagate every agent from ``iteration`` to ``next_iteration`` (spec §4.4)."""
        s = self._require()
        cfg = self.config
        self.observation()  # the current iteration is recorded even if nobody read it
        t0_us, t1_us = int(s.time_us[s.index(iteration)]), int(s.time_us[s.index(next_iteration)])
        tspan = t1_us * 1e-6 - t0_us * 1e-6  # float seconds of absolute times, as the reference
        nxt = s.index(next_iteration)
        green, red = self._lights(nxt)
        self._iteration = next_iteration
        self._observation = None
        self.last_updates = []

        ego_c = self._ego_center(ego_state)
        # Agents out of range are removed for good.
        act = np.flatnonzero(self._active)
        if len(act):
            d = np.hypot(self._pose[act, 0] - ego_c[0], self._pose[act, 1] - ego_c[1])
            self._active[act[d > cfg.radius_m]] = False
            act = act[d <= cfg.radius_m]
        if not len(act):
            return

        # Route planning depends only on each agent's own state and the lights.
        need = act[self._end[act] - self._progress[act]
                   < cfg.minimum_path_length_m + self._target[act] * cfg.headway_time_s]
        for k in need.tolist():
            self._plan_route(k, green, red)
        # Target speed: the last route segment's limit, where it has one.
        limit = self._end_limit[act]
        self._target[act] = np.where(limit > 0.0, limit, self._target[act])

        # Open-loop objects of the next iteration, the ego box of this one.
        ol = np.flatnonzero(s.tracks.valid[nxt] & self._open_loop_mask)
        ol_states = s.tracks.states[nxt, ol]
        old_pose = self._pose.copy()
        old_velocity = self._velocity.copy()
        old_geoms = list(self._geoms)
        bounded = np.minimum(np.maximum(self._progress, self._start), self._end)

        # ---- broad phase: a disc around every entry (covering its shape before and after this
        # update), a box around every corridor.
        lk, wk, vk = self._length[act], self._width[act], old_velocity[act]
        seg = self._seg[act]
        headway = cfg.headway_time_s
        fp_old = np.maximum(lk / 2.0 + headway * vk, seg) + wk / 2.0
        fp_new = np.maximum(lk / 2.0 + headway * (vk + cfg.accel_max_mps2 * tspan), seg) + wk / 2.0
        reach = np.maximum(np.maximum(fp_old, np.hypot(lk, wk) / 2.0), vk * tspan + seg + fp_new)
        cx = np.concatenate([old_pose[act, 0], [ego_c[0]], ol_states[:, 0]])
        cy = np.concatenate([old_pose[act, 1], [ego_c[1]], ol_states[:, 1]])
        cr = np.concatenate([
            reach + seg + 1e-6, [math.hypot(self._ego_length, self._ego_width) / 2.0],
            np.hypot(ol_states[:, AgentIndex.LENGTH], ol_states[:, AgentIndex.WIDTH]) / 2.0,
        ])
        bounds = np.array([self._paths[k].to_go_bounds(float(bounded[k])) for k in act.tolist()])
        half_w = wk / 2.0
        near = ((cx + cr >= (bounds[:, 0] - half_w)[:, None])
                & (cx - cr <= (bounds[:, 2] + half_w)[:, None])
                & (cy + cr >= (bounds[:, 1] - half_w)[:, None])
                & (cy - cr <= (bounds[:, 3] + half_w)[:, None]))
        na = len(act)
        near[np.arange(na), np.arange(na)] = False
        interacting = near.any(axis=1)
        red_stop: dict[int, list[tuple[str, Any]]] = {}
        if red:
            for r, k in enumerate(act.tolist()):
                if self._signalised[k] & red:
                    lines = self._red_stop_lines(k, red)
                    if lines:
                        red_stop[r] = lines
                        interacting[r] = True

        # ---- free road: one vectorised IDM step.
        free = act[~interacting]
        if len(free):
            gap = self._end[free] - self._progress[free]
            self._idm_step(free, gap, np.zeros(len(free)), self._length[free] / 2.0, tspan)
            for k, g in zip(free.tolist(), gap.tolist(), strict=True):
                self._after_step(k, None, g, 0.0, float(self._length[k]) / 2.0)

        # ---- the rest, one after the other in creation order (exact geometry).
        if interacting.any():
            ego_geom = _Box(self._ego_polygon(ego_state))
            ol_geoms = [_Box(p) for p in box_polygons(
                ol_states[:, :3], ol_states[:, AgentIndex.LENGTH], ol_states[:, AgentIndex.WIDTH])]
            ego_speed = math.hypot(float(ego_state[EgoIndex.VELOCITY_X]),
                                   float(ego_state[EgoIndex.VELOCITY_Y]))
            ego_heading = float(ego_state[EgoIndex.HEADING])
            act_list = act.tolist()
            for r in np.flatnonzero(interacting).tolist():
                k = act_list[r]
                # Occupancy entries near the corridor: (id, geometry, moving, speed, heading).
                entries: list[_Entry] = []
                for c in np.flatnonzero(near[r]).tolist():
                    if c < na:  # earlier agents are seen after their update, later ones before
                        j = act_list[c]
                        if j < k:
                            entries.append((self._tokens[j], self._geoms[j], True,
                                            float(self._velocity[j]), float(self._pose[j, 2])))
                        else:
                            entries.append((self._tokens[j], old_geoms[j], True,
                                            float(old_velocity[j]), float(old_pose[j, 2])))
                    elif c == na:
                        entries.append(("ego", ego_geom, True, ego_speed, ego_heading))
                    else:  # pedestrians and static objects count as standing still
                        i = c - na - 1
                        entries.append((s.tracks.tokens[ol[i]], ol_geoms[i], False, 0.0, 0.0))
                for sid, poly in red_stop.get(r, []):
                    entries.append((f"stop_line_{sid}", _Box(poly), False, 0.0, 0.0))
                self._exact_step(k, entries, float(bounded[k]), old_geoms[k], float(old_pose[k, 2]),
                                 tspan)
        if self.record_updates:
            order = {tok: i for i, tok in enumerate(self._tokens)}
            self.last_updates.sort(key=lambda u: order[u.token])

    def _lights(self, index: int) -> tuple[set[str], set[str]]:
        """Green and red connector ids at a time index."""
        s = self._require()
        row = s.traffic_lights.status[index].tolist()
        ids = s.traffic_lights.connector_ids
        green = {c for c, st in zip(ids, row, strict=True) if st == TrafficLightStatus.GREEN}
        red = {c for c, st in zip(ids, row, strict=True) if st == TrafficLightStatus.RED}
        return green, red

    def _set_path(self, k: int, path: AgentPath) -> None:
        self._paths[k] = path
        self._start[k] = path.start
        self._end[k] = path.end
        self._seg[k] = max(self._lanes.max_segment_m, path.max_segment_m)

    def _plan_route(self, k: int, green: set[str], red: set[str]) -> None:
        """Extend the route while less than minimum length + headway · target speed remains."""
        cfg = self.config
        m = self._lanes.map
        route = self._routes[k]
        while (self._paths[k].end - float(self._progress[k])
               < cfg.minimum_path_length_m + float(self._target[k]) * cfg.headway_time_s):
            outgoing = [m.lanes[i] for i in m.lanes[route[-1]].outgoing]
            eligible = [e for e in outgoing
                        if (e.id in green if e.has_traffic_light else e.id not in red)]
            if not eligible:
                break
            new = eligible[int(np.argmin([self._lanes.start_curvature(e) for e in eligible]))]
            route.append(new.id)
            path = self._paths[k]
            x0, y0, h0 = path.to_go(path.clamp(float(self._progress[k])))
            x1, y1, h1 = self._lanes.discrete_path(new)
            self._set_path(k, path_from_states(np.concatenate([x0, x1]), np.concatenate([y0, y1]),
                                               np.concatenate([h0, h1])))
            self._progress[k] = 0.0
            self._end_limit[k] = new.speed_limit_mps or 0.0
            self._signalised[k] = {i for i in route if m.lanes[i].has_traffic_light}

    def _red_stop_lines(self, k: int, red: set[str]) -> list[tuple[str, Any]]:
        m = self._lanes.map
        out: dict[str, tuple[str, Any]] = {}
        for lane_id in self._routes[k]:
            if lane_id in red:
                for sid, poly in self._lanes.stop_lines(m.lanes[lane_id]):
                    out.setdefault(sid, (sid, poly))
        return list(out.values())

    def _exact_step(self, k: int, entries: list[_Entry], bounded: float, own: _Geometry,
                    heading: float, tspan: float) -> None:
        """Lead search with polygons for one agent, then its IDM step."""
        corridor = self._paths[k].to_go_buffer(bounded, float(self._width[k]) / 2.0)
        parts = [e[1].parts() for e in entries]
        flat = [p for ps in parts for p in ps]
        hit_flat = shapely.intersects(np.array(flat, dtype=object), corridor).tolist()
        hits: list[int] = []
        pos = 0
        for i, ps in enumerate(parts):
            if any(hit_flat[pos : pos + len(ps)]):
                hits.append(i)
            pos += len(ps)
        length_k = float(self._length[k])
        if not hits:
            gap = self._end[k] - float(self._progress[k])
            self._idm_scalar(k, gap, 0.0, length_k / 2.0, tspan)
            self._after_step(k, None, gap, 0.0, length_k / 2.0)
            return
        own_parts = np.array(own.parts(), dtype=object)
        best, distance = -1, math.inf
        for i in hits:
            d = float(np.min(shapely.distance(own_parts[:, None],
                                              np.array(parts[i], dtype=object)[None, :])))
            if d < distance:
                best, distance = i, d
        lead_id, _, moving, v_lead, h_lead = entries[best]
        v_proj = v_lead * math.cos(_principal(h_lead - heading)) if moving else 0.0
        self._idm_scalar(k, distance, v_proj, 0.0, tspan)
        self._after_step(k, lead_id, distance, v_proj, 0.0)

    def _idm_step(self, agents: npt.NDArray[np.int64], lead_distance: FloatArray,
                  lead_velocity: FloatArray, length_rear: FloatArray, tspan: float) -> None:
        """Forward-Euler IDM step from position 0 (nuPlan's ``solve_forward_euler_idm_policy``),
        vectorised over agents."""
        cfg = self.config
        v = self._velocity[agents]
        s0, a, b = cfg.min_gap_to_lead_agent_m, cfg.accel_max_mps2, cfg.decel_max_mps2
        s_star = s0 + v * cfg.headway_time_s + (v * (v - lead_velocity)) / (2.0 * math.sqrt(a * b))
        s_alpha = np.maximum(lead_distance - length_rear, s0)
        v_dot = a * (1.0 - (v / self._target[agents]) ** cfg.acceleration_exponent
                     - (s_star / s_alpha) ** 2)
        self._progress[agents] += tspan * v
        self._velocity[agents] = np.maximum(v + tspan * np.clip(v_dot, -b, a), 0.0)

    def _idm_scalar(self, k: int, lead_distance: float, lead_velocity: float, length_rear: float,
                    tspan: float) -> None:
        """``_idm_step`` for one agent, in plain floats."""
        cfg = self.config
        v = float(self._velocity[k])
        s0, a, b = cfg.min_gap_to_lead_agent_m, cfg.accel_max_mps2, cfg.decel_max_mps2
        s_star = s0 + v * cfg.headway_time_s + (v * (v - lead_velocity)) / (2.0 * math.sqrt(a * b))
        s_alpha = max(lead_distance - length_rear, s0)
        v_dot = a * (1.0 - (v / float(self._target[k])) ** cfg.acceleration_exponent
                     - (s_star / s_alpha) ** 2)
        self._progress[k] += tspan * v
        self._velocity[k] = max(v + tspan * min(max(-b, v_dot), a), 0.0)

    def _after_step(self, k: int, lead_id: str | None, distance: float, v_lead: float,
                    length_rear: float) -> None:
        """New pose and footprint of an agent after its IDM step; record the update."""
        path = self._paths[k]
        p, v = float(self._progress[k]), float(self._velocity[k])
        pose = path.state(path.clamp(p))
        self._pose[k] = pose
        length = float(self._length[k])
        start = path.clamp(p - length / 2.0)
        end = path.clamp(p + length / 2.0 + v * self.config.headway_time_s)
        self._geoms[k] = _Footprint(path, start, end, pose, length, float(self._width[k]))
        if self.record_updates:
            self.last_updates.append(AgentUpdate(
                self._tokens[k], lead_id, distance, v_lead, length_rear, p, v,
                float(self._target[k]), tuple(self._routes[k]),
            ))
