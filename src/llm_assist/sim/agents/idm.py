"""Reactive observations: nuPlan's IDM agents (``IDMAgents``, spec ``nuplan_metrics.md`` §4).

The vehicles of the first frame that lie on a lane (or, inside an intersection, on a lane
connector) become IDM agents: each follows its logged lane and extends its route through the
straightest eligible connector, keeps a distance to whatever occupies its corridor (the ego, other
agents, pedestrians and static objects, stop lines of red connectors on its route) and never leaves
its path. Pedestrians and static objects are replayed from the log; bicycles and vehicles that
appear later are not observed at all.

Faithfulness: agents are updated in creation order and each sees the already-updated footprints of
the earlier ones, exactly as the reference. The distance to the lead is the polygon distance
between the agent's own occupancy entry (its box at the first update, then its projected footprint:
box ∪ path from its rear to 1.5 s of travel ahead) and the nearest entry intersecting its corridor,
so agents brake for vehicles behind them whose footprint reaches into their corridor, as in
nuPlan. The quirks of nuPlan's paths are in ``idm_path``. Ties between equally near entries go to
the first in occupancy order (agents in creation order, the ego, open-loop objects, stop lines);
the reference leaves them to its STR-tree.

Speed: everything is vectorised over agents.

* A broad phase bounds every corridor and every occupancy entry by an axis-aligned box (an agent's
  box covers its shape both before and after this update); agents with nothing near their corridor
  take the free-road IDM step together.
* The others are processed in waves: an agent joins the first wave after every earlier agent near
  it, so one wave sees exactly what the sequential reference would, and its geometry is done in a
  few array calls. The lead search evaluates candidates in order of a box-distance lower bound and
  stops once no remaining candidate can be nearer.
* Corridors and footprints on straight path pieces are rectangles built in numpy; only curved
  pieces are buffered by GEOS.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners, box_polygons, principal_angle
from llm_assist.core.idm import idm_acceleration
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.jit import compiled_enabled
from llm_assist.sim.agents.base import AgentsModel
from llm_assist.sim.agents.idm_compiled import CompiledAgents, PassResult, Screened, fixed_boxes
from llm_assist.sim.agents.idm_geometry import AgentShapes, LeadSearch
from llm_assist.sim.agents.idm_lanes import LaneCache, nearest_pose, starting_segment
from llm_assist.sim.agents.idm_path import AgentPath, path_from_states
from llm_assist.sim.agents.idm_records import AgentUpdate, recorded_tracks
from llm_assist.sim.agents.idm_store import (
    EMPTY,
    SMALL_BATCH,
    Occupancy,
    PathStore,
    box_gap,
    clip,
)
from llm_assist.sim.config import IDMAgentsConfig
from llm_assist.world.scenario import Observation, Scenario, Tracks

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
ObjArray = npt.NDArray[np.object_]


@dataclass(frozen=True, slots=True, eq=False)
class _Step:
    """One update's shared inputs: the state before it and the fixed occupancy entries."""

    act: IntArray
    near: BoolArray
    cover: FloatArray
    tspan: float
    bounded: FloatArray
    old: Occupancy
    old_pose: FloatArray
    old_velocity: FloatArray
    fixed_parts: ObjArray  # the ego, then the open-loop objects
    fixed_bbox: FloatArray
    fixed_ids: list[str]
    fixed_moving: BoolArray
    fixed_speed: FloatArray
    fixed_heading: FloatArray
    stop_lines: dict[int, list[tuple[str, Any]]]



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
        self._lanes = LaneCache(scenario.map)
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
        boxes: list[Any] = []
        dropped: list[str] = []
        target = cfg.target_velocity_mps
        for j in np.flatnonzero(valid0 & (tracks.types == ObjectType.VEHICLE)):
            state = tracks.states[obs_idx, j]
            token = tracks.tokens[j]
            start = starting_segment(self._lanes, float(state[0]), float(state[1]), float(state[2]))
            if start is None:
                dropped.append(token)
                continue
            lane, prog = start
            snapped = np.array([nearest_pose(lane, float(state[0]), float(state[1]))])
            box = shapely.polygons(box_corners(snapped, state[AgentIndex.LENGTH:AgentIndex.LENGTH + 1],
                                            state[AgentIndex.WIDTH:AgentIndex.WIDTH + 1])[0])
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
            boxes.append(box)

        n = len(tokens)
        self._tokens = tokens
        self._length = np.array(lengths, dtype=np.float64)
        self._width = np.array(widths, dtype=np.float64)
        self._progress = np.array(progress, dtype=np.float64)
        self._velocity = np.array(speeds, dtype=np.float64)
        self._target = np.array(targets, dtype=np.float64)
        self._routes = routes
        self._active = np.ones(n, dtype=bool)
        self._set_active(np.arange(n))
        self._vehicle_types = np.full(n, ObjectType.VEHICLE, np.int8)
        self._ol_key: bytes | None = None
        self._ol_at: tuple[int, IntArray] = (-1, np.zeros(0, np.int64))  # the last update's
        self._ol_tokens: tuple[str, ...] = ()
        self._ol_types = np.zeros(0, np.int8)
        self._paths: list[AgentPath] = list(paths)
        self._store = PathStore(paths)
        self._start = np.array([p.start for p in paths], dtype=np.float64)
        self._end = np.array([p.end for p in paths], dtype=np.float64)
        self._seg = np.array([max(self._lanes.max_segment_m, p.max_segment_m) for p in paths],
                             dtype=np.float64)
        lanes = [scenario.map.lanes[r[-1]] for r in routes]
        self._end_limit = np.array([lane.speed_limit_mps or 0.0 for lane in lanes], np.float64)
        self._signalised = [{lane.id} if lane.has_traffic_light else set() for lane in lanes]
        rows = np.arange(n)
        self._pose = (self._store.poses(rows, clip(self._progress, self._start, self._end))
                      if n else np.zeros((0, 3)))
        self._occ = Occupancy(n)
        self._shapes = AgentShapes(self._length, self._width, self._store, self._paths)
        self._compiled = CompiledAgents(n, self._shapes, cfg)
        for k, box in enumerate(boxes):
            self._occ.part0[k], self._occ.part1[k] = box, EMPTY
        if n:
            self._occ.bbox[:] = shapely.bounds(np.array(boxes, dtype=object))
        # Agents whose route found no eligible continuation under the lights of ``_light_key``.
        self._stuck, self._light_key = np.zeros(n, dtype=bool), None
        self.spawned = tuple(tokens)
        self.not_spawned = tuple(dropped)

    def _require(self) -> Scenario:
        if self._scenario is None:
            raise RuntimeError("IDMAgents.reset(scenario) must be called first")
        return self._scenario

    def _ego_center(self, ego: FloatArray) -> FloatArray:
        h = float(ego[EgoIndex.HEADING])
        return np.array([float(ego[EgoIndex.X]) + self._ego_offset * math.cos(h),
                         float(ego[EgoIndex.Y]) + self._ego_offset * math.sin(h), h])

    def _ego_polygon(self, ego: FloatArray) -> Any:
        corners = box_corners(self._ego_center(ego)[None, :], np.array([self._ego_length]),
                           np.array([self._ego_width]))
        return shapely.polygons(corners[0])

    # ------------------------------------------------------------------------------ observing
    def observation(self) -> Observation:
        """The agents (creation order) and the logged open-loop objects of this iteration."""
        if self._observation is not None:
            return self._observation
        s = self._require()
        act, na = self._act, len(self._act)
        idx = s.index(self._iteration)
        ol = (self._ol_at[1] if self._ol_at[0] == idx
              else np.flatnonzero(s.tracks.valid[idx] & self._open_loop_mask))
        key = ol.tobytes()
        if key != self._ol_key:  # the logged objects' tokens and types hold while they do
            self._ol_key = key
            self._ol_tokens = tuple([s.tracks.tokens[k] for k in ol.tolist()])
            self._ol_types = s.tracks.types[ol]
        states = np.empty((na + len(ol), len(AgentIndex)))
        pose = self._pose[act]
        v = self._velocity[act]
        states[:na, :3] = pose
        states[:na, AgentIndex.LENGTH] = self._length[act]
        states[:na, AgentIndex.WIDTH] = self._width[act]
        states[:na, AgentIndex.VELOCITY_X] = v * np.cos(pose[:, 2])
        states[:na, AgentIndex.VELOCITY_Y] = v * np.sin(pose[:, 2])
        states[na:] = s.tracks.states[idx, ol]
        tokens = self._act_tokens + self._ol_tokens
        types = np.concatenate([self._vehicle_types[:na], self._ol_types])
        obs = Observation(tokens, types, states)
        self._observation = obs
        if len(self._records) == self._iteration:
            self._records.append((tokens, types, states))
        return obs

    def _set_active(self, act: IntArray) -> None:
        """The agents still simulated (creation order) and their tokens."""
        self._act = act
        self._act_tokens = tuple([self._tokens[k] for k in act.tolist()])

    def tracks(self, num_samples: int) -> Tracks:
        """Observed objects of iterations ``0 .. num_samples - 1`` (union of tokens)."""
        return recorded_tracks(self._records[:num_samples])

    # ------------------------------------------------------------------------------- updating
    def update(self, iteration: int, next_iteration: int, ego_state: FloatArray) -> None:
        """Propagate every agent from ``iteration`` to ``next_iteration`` (spec §4.4)."""
        s = self._require()
        cfg = self.config
        self.observation()  # the current iteration is recorded even if nobody read it
        t0_us, t1_us = int(s.time_us[s.index(iteration)]), int(s.time_us[s.index(next_iteration)])
        tspan = t1_us * 1e-6 - t0_us * 1e-6  # float seconds of absolute times, as the reference
        nxt = s.index(next_iteration)
        key = s.traffic_lights.status[nxt].tobytes()
        if key != self._light_key:  # the route checks' answers hold while the lights do
            self._light_key, self._light_sets, self._stuck[:] = key, self._lights(nxt), False
        green, red = self._light_sets
        self._iteration = next_iteration
        self._observation = None
        self.last_updates = []

        ego_c = self._ego_center(ego_state)
        act = self._act
        if not len(act):
            return
        # Fixed entries: the ego box of this iteration, the open-loop objects of the next one.
        ol = np.flatnonzero(s.tracks.valid[nxt] & self._open_loop_mask)
        self._ol_at = (nxt, ol)
        ol_states = s.tracks.states[nxt, ol]
        ego_speed = math.hypot(float(ego_state[EgoIndex.VELOCITY_X]),
                               float(ego_state[EgoIndex.VELOCITY_Y]))
        ego_heading = float(ego_state[EgoIndex.HEADING])
        if compiled_enabled():
            while True:  # the kernel stops at the first checks where one has work for Python
                stop_lines = self._stop_lines(act, red)
                bounded = np.minimum(np.maximum(self._progress, self._start), self._end)
                done = self._compiled.step(
                    act=act, occ=self._occ, bounded=bounded, ego=ego_c, ego_speed=ego_speed,
                    ego_heading=ego_heading, ego_length=self._ego_length,
                    ego_width=self._ego_width, objects=ol_states, stop_lines=stop_lines,
                    tspan=tspan, progress=self._progress, velocity=self._velocity,
                    pose=self._pose, target=self._target, end_limit=self._end_limit,
                    start=self._start, end=self._end, stuck=self._stuck)
                if not isinstance(done, Screened):
                    break
                act = self._retire(act, done.keep, done.n_keep, done.gone, done.n_gone)
                if not len(act):
                    return
                for k in done.need.tolist():
                    self._plan_route(k, green, red)
            if done is not None:  # the target speeds are set by the kernel
                if self.record_updates:
                    self._record_pass(act, done, self._fixed_ids(ol), stop_lines)
                return
        else:
            # Agents out of range are removed for good.
            d = np.hypot(self._pose[act, 0] - ego_c[0], self._pose[act, 1] - ego_c[1])
            keep, gone = d <= cfg.radius_m, d > cfg.radius_m
            act = self._retire(act, keep, int(keep.sum()), gone, int(gone.sum()))
            if not len(act):
                return
            # Route planning depends only on each agent's own state and the lights.
            need = act[self._end[act] - self._progress[act]
                       < cfg.minimum_path_length_m + self._target[act] * cfg.headway_time_s]
            for k in need[~self._stuck[need]].tolist():
                self._plan_route(k, green, red)
            stop_lines = self._stop_lines(act, red)
            bounded = np.minimum(np.maximum(self._progress, self._start), self._end)
        # Target speed: the last route segment's limit, where it has one.
        limit = self._end_limit[act]
        self._target[act] = np.where(limit > 0.0, limit, self._target[act])
        fixed_pose = np.vstack([ego_c[None, :], ol_states[:, :3]])
        fixed_len = np.concatenate([[self._ego_length], ol_states[:, AgentIndex.LENGTH]])
        fixed_wid = np.concatenate([[self._ego_width], ol_states[:, AgentIndex.WIDTH]])
        fixed_corners, fixed_bbox = fixed_boxes(fixed_pose, fixed_len, fixed_wid)
        near, cover = (self._compiled.near_entries(
            act, self._progress, self._velocity, self._start, self._end, self._occ.bbox, bounded,
            fixed_bbox, tspan) if compiled_enabled() else self._shapes.near_entries(
            act, self._progress, self._velocity, self._start, self._end, self._occ.bbox, bounded,
            fixed_bbox, tspan, self.config.accel_max_mps2, self.config.headway_time_s))
        interacting: BoolArray = np.asarray(near.any(axis=1), dtype=bool)
        interacting[list(stop_lines)] = True
        fixed_ids = self._fixed_ids(ol)
        fixed_moving = np.concatenate([[True], np.zeros(len(ol), dtype=bool)])
        fixed_speed = np.concatenate([[ego_speed], np.zeros(len(ol))])
        fixed_heading = np.concatenate([[ego_heading], np.zeros(len(ol))])
        self._compiled.forget(act)

        step = None
        rows = np.flatnonzero(interacting)
        if len(rows):
            step = _Step(
                act=act, near=near, cover=cover, tspan=tspan, bounded=bounded,
                old=self._occ.copy(),
                old_pose=self._pose.copy(), old_velocity=self._velocity.copy(),
                fixed_parts=np.asarray(shapely.polygons(fixed_corners)),
                fixed_bbox=fixed_bbox,
                fixed_ids=fixed_ids,
                fixed_moving=fixed_moving,
                fixed_speed=fixed_speed,
                fixed_heading=fixed_heading,
                stop_lines=stop_lines,
            )

        # Free road: one vectorised IDM step.
        free = act[~interacting]
        if len(free):
            gap = self._end[free] - self._progress[free]
            half = self._length[free] / 2.0
            self._idm_step(free, gap, np.zeros(len(free)), half, tspan)
            self._after_steps(free, [None] * len(free), gap, np.zeros(len(free)), half)

        # The others, with polygons: first the entries that do not depend on the update order
        # (later agents, the ego, objects, stop lines), then, in waves, the earlier agents that
        # could still be nearer.
        if step is not None:
            self._exact(rows, step)
        self._shapes.footprint_bounds(self._occ, act, self._pose)
        if self.record_updates:
            order = {tok: i for i, tok in enumerate(self._tokens)}
            self.last_updates.sort(key=lambda u: order[u.token])

    def _retire(self, act: IntArray, keep: BoolArray, n_keep: int, gone: BoolArray,
                n_gone: int) -> IntArray:
        """Deactivate the rows ``gone`` of ``act`` for good; the rows ``keep`` go on."""
        if n_gone:
            self._active[act[gone]] = False
            self._set_active(np.flatnonzero(self._active))
        return act[keep] if n_keep < len(act) else act

    def _stop_lines(self, act: IntArray, red: set[str]) -> dict[int, list[tuple[str, Any]]]:
        """The red stop lines on each agent's route, by row of ``act``."""
        stop_lines: dict[int, list[tuple[str, Any]]] = {}
        if red:
            for r, k in enumerate(act.tolist()):
                if self._signalised[k] & red:
                    lines = self._red_stop_lines(k, red)
                    if lines:
                        stop_lines[r] = lines
        return stop_lines

    def _fixed_ids(self, ol: IntArray) -> list[str]:
        """Ids of the fixed entries: the ego, then the open-loop objects ``ol``."""
        return ["ego", *(self._require().tracks.tokens[k] for k in ol)]

    def _record_pass(self, act: IntArray, done: PassResult, fixed_ids: list[str],
                     stop_lines: dict[int, list[tuple[str, Any]]]) -> None:
        """``last_updates`` of a compiled pass (creation order)."""
        n = len(act)
        stop_ids = [f"stop_line_{sid}" for r in sorted(stop_lines) for sid, _ in stop_lines[r]]
        for r, k in enumerate(act.tolist()):
            key = int(done.lead_key[r])
            lead = (None if key < 0 else self._tokens[int(act[key])] if key < n
                    else fixed_ids[key - n] if key < n + len(fixed_ids)
                    else stop_ids[key - n - len(fixed_ids)])
            distance, v_lead, rear = done.lead[r].tolist()
            self.last_updates.append(AgentUpdate(
                self._tokens[k], lead, distance, v_lead, rear, float(self._progress[k]),
                float(self._velocity[k]), float(self._target[k]), tuple(self._routes[k])))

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
        self._store.set(k, path)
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
                self._stuck[k] = True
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

    # -------------------------------------------------------------------------------- waves
    def _exact(self, rows: IntArray, step: _Step) -> None:
        """Lead search with polygons and IDM step of the agents ``act[rows]``."""
        act, na = step.act, len(step.act)
        agents = act[rows]
        m = len(agents)
        pr, col = np.nonzero(step.near[rows])  # candidate pairs, occupancy order per agent
        is_agent = col < na
        j = np.where(is_agent, act[np.minimum(col, na - 1)], -1)
        newer = is_agent & (j < agents[pr])  # earlier agents: seen after their update
        corridors = self._shapes.corridors(agents, step.bounded[agents])
        old = step.old
        self._shapes.materialise(old, np.unique(np.concatenate([agents, j[is_agent & ~newer]])))
        search = LeadSearch(corridors, old.part0[agents], old.part1[agents], old.bbox[agents])

        # Entries independent of the order, and the stop lines of red connectors on the route.
        ind = np.flatnonzero(~newer)
        jj = np.maximum(j[ind], 0)
        fx = np.where(is_agent[ind], 0, col[ind] - na)
        ag = is_agent[ind]
        p0 = np.where(ag, old.part0[jj], step.fixed_parts[fx])
        p1 = np.where(ag, old.part1[jj], EMPTY)
        box = np.where(ag[:, None], old.bbox[jj], step.fixed_bbox[fx])
        speed = np.where(ag, step.old_velocity[jj], step.fixed_speed[fx])
        heading = np.where(ag, step.old_pose[jj, 2], step.fixed_heading[fx])
        moving = ag | step.fixed_moving[fx]
        key = col[ind].astype(np.float64)
        ids = [self._tokens[a] if a >= 0 else step.fixed_ids[f]
               for a, f in zip(j[ind].tolist(), fx.tolist(), strict=True)]
        owner = pr[ind]
        extra = [(i, sid, poly) for i, r in enumerate(rows.tolist())
                 for sid, poly in step.stop_lines.get(r, [])]
        if extra:
            polys = np.array([e[2] for e in extra], dtype=object)
            owner = np.concatenate([owner, [e[0] for e in extra]]).astype(np.int64)
            p0 = np.concatenate([p0, polys])
            p1 = np.concatenate([p1, np.full(len(extra), EMPTY, dtype=object)])
            box = np.vstack([box, shapely.bounds(polys)])
            speed = np.concatenate([speed, np.zeros(len(extra))])
            heading = np.concatenate([heading, np.zeros(len(extra))])
            moving = np.concatenate([moving, np.zeros(len(extra), dtype=bool)])
            key = np.concatenate([key, step.near.shape[1] + np.arange(len(extra), dtype=np.float64)])
            ids += [f"stop_line_{e[1]}" for e in extra]
        search.run(owner, p0, p1, box, key, ids, moving, speed, heading)

        # Earlier agents that could still be nearer (their updated box is covered by ``cover``).
        nw = np.flatnonzero(newer)
        own_box = old.bbox[agents]
        bound = box_gap(own_box[pr[nw]], step.cover[col[nw]])
        nw = nw[bound <= search.best_d[pr[nw]]]
        pos = np.full(na, -1, dtype=np.int64)
        pos[rows] = np.arange(m)
        dep_a, dep_b = pr[nw], pos[col[nw]]
        keep = dep_b >= 0  # dependencies on agents updated in this pass (free ones are done)
        dep_a, dep_b = dep_a[keep], dep_b[keep]
        level = np.zeros(m, dtype=np.int64)
        for _ in range(m):
            deeper = level.copy()
            np.maximum.at(deeper, dep_a, level[dep_b] + 1)
            if np.array_equal(deeper, level):
                break
            level = deeper
        wave_of_pair = level[pr[nw]]
        for lv in range(int(level.max()) + 1 if m else 0):
            mine = nw[wave_of_pair == lv]
            if len(mine):
                jn = j[mine]
                self._shapes.materialise(self._occ, np.unique(jn))
                search.run(pr[mine], self._occ.part0[jn], self._occ.part1[jn], step.cover[col[mine]],
                           col[mine].astype(np.float64), [self._tokens[a] for a in jn.tolist()],
                           np.ones(len(mine), dtype=bool), self._velocity[jn], self._pose[jn, 2])
            wave = np.flatnonzero(level == lv)
            self._finish(agents[wave], search, wave, step)

    def _finish(self, agents: IntArray, search: LeadSearch, idx: IntArray, step: _Step) -> None:
        """IDM step of agents whose lead search is complete (``idx`` into the search arrays)."""
        lead = search.best_key[idx] < np.inf
        distance = np.where(lead, search.best_d[idx], self._end[agents] - self._progress[agents])
        length_rear = np.where(lead, 0.0, self._length[agents] / 2.0)
        rel = principal_angle(search.lead_heading[idx] - step.old_pose[agents, 2])
        v_lead = np.where(lead & search.lead_moving[idx], search.lead_speed[idx] * np.cos(rel), 0.0)
        leads = [search.lead_id[i] for i in idx.tolist()]
        self._idm_step(agents, distance, v_lead, length_rear, step.tspan)
        self._after_steps(agents, leads, distance, v_lead, length_rear)

    def _idm_step(self, agents: IntArray, lead_distance: FloatArray, lead_velocity: FloatArray,
                  length_rear: FloatArray, tspan: float) -> None:
        """Forward-Euler IDM step from position 0 (nuPlan's ``solve_forward_euler_idm_policy``),
        vectorised over agents."""
        cfg = self.config
        v = self._velocity[agents]
        s0, a, b = cfg.min_gap_to_lead_agent_m, cfg.accel_max_mps2, cfg.decel_max_mps2
        v_dot = idm_acceleration(v, lead_velocity, lead_distance - length_rear,
                                 self._target[agents], s0, cfg.headway_time_s, a, b,
                                 cfg.acceleration_exponent)
        self._progress[agents] += tspan * v
        self._velocity[agents] = np.maximum(v + tspan * clip(v_dot, -b, a), 0.0)

    def _after_steps(self, agents: IntArray, leads: list[str | None], distance: FloatArray,
                     v_lead: FloatArray, length_rear: FloatArray) -> None:
        """New poses and footprints of agents after their IDM step; record the updates."""
        p, v = self._progress[agents], self._velocity[agents]
        start, end = self._start[agents], self._end[agents]
        if len(agents) <= SMALL_BATCH:
            for k in agents.tolist():
                path = self._paths[k]
                self._pose[k] = path.state(path.clamp(float(self._progress[k])))
        else:
            self._pose[agents] = self._store.poses(agents, clip(p, start, end))
        length = self._length[agents]
        occ = self._occ
        occ.is_footprint[agents] = True
        occ.start[agents] = clip(p - length / 2.0, start, end)
        occ.end[agents] = clip(p + length / 2.0 + v * self.config.headway_time_s, start, end)
        occ.pose[agents] = self._pose[agents]
        occ.version[agents] = self._store.version[agents]
        occ.part0[agents] = None
        occ.part1[agents] = None
        for k in agents.tolist():
            occ.paths[k] = self._paths[k]
        if self.record_updates:
            for i, k in enumerate(agents.tolist()):
                self.last_updates.append(AgentUpdate(
                    self._tokens[k], leads[i], float(distance[i]), float(v_lead[i]),
                    float(length_rear[i]), float(p[i]), float(v[i]), float(self._target[k]),
                    tuple(self._routes[k]),
                ))
