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
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.sim.agents.base import AgentsModel
from llm_assist.sim.agents.idm_path import AgentPath, path_from_states, polyline_curvature
from llm_assist.sim.config import IDMAgentsConfig
from llm_assist.world.map import Lane, Layer, Map
from llm_assist.world.scenario import Observation, Scenario, Tracks

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
ObjArray = npt.NDArray[np.object_]

_HEADING_LOOKAHEAD_M = 0.5
"""Distance along a baseline used for the heading of a snapped pose (nuPlan's map objects)."""

_SMALL_BATCH = 6
"""Below this many footprints, polygons are set up one by one instead of with arrays."""

_BUFFER_SLACK = 1.05
"""GEOS may simplify a buffered line by up to 1 % of the distance; bounds allow 5 %."""

_EMPTY = shapely.Polygon()


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    """``np.clip`` without its Python-level wrapper (this runs hundreds of times per step)."""
    return np.minimum(np.maximum(x, lo), hi)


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


# ------------------------------------------------------------------------------ box helpers
def _box_bounds(pose: FloatArray, length: FloatArray, width: FloatArray) -> FloatArray:
    """Bounding boxes ``(n, 4)`` (xmin, ymin, xmax, ymax) of oriented boxes ``(n, 3)``."""
    c, s = np.abs(np.cos(pose[:, 2])), np.abs(np.sin(pose[:, 2]))
    ex = length / 2.0 * c + width / 2.0 * s
    ey = length / 2.0 * s + width / 2.0 * c
    return _cols(pose[:, 0] - ex, pose[:, 1] - ey, pose[:, 0] + ex, pose[:, 1] + ey)


def _max_abs_cos_sin(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """max |cos h| and max |sin h| over each heading interval ``[lo, hi]``."""
    wide = hi - lo >= math.pi
    has_cos_peak = np.floor(hi / math.pi) > np.floor(lo / math.pi) - (np.mod(lo, math.pi) == 0)
    slo, shi = lo - math.pi / 2, hi - math.pi / 2
    has_sin_peak = np.floor(shi / math.pi) > np.floor(slo / math.pi) - (np.mod(slo, math.pi) == 0)
    cmax = np.where(wide | has_cos_peak, 1.0, np.maximum(np.abs(np.cos(lo)), np.abs(np.cos(hi))))
    smax = np.where(wide | has_sin_peak, 1.0, np.maximum(np.abs(np.sin(lo)), np.abs(np.sin(hi))))
    return cmax, smax


def _cols(first: FloatArray, *rest: Any) -> FloatArray:
    """Columns ``(n,)`` side by side as ``(n, k)`` (cheaper than ``column_stack``); the first must
    be an array, the others may be scalars."""
    out = np.empty((len(first), 1 + len(rest)))
    out[:, 0] = first
    for i, c in enumerate(rest, start=1):
        out[:, i] = c
    return out


def _lines(pieces: list[FloatArray]) -> ObjArray:
    """Shapely line strings from vertex arrays, in one call."""
    lengths = [len(p) for p in pieces]
    return np.asarray(shapely.linestrings(np.vstack(pieces),
                                          indices=np.repeat(np.arange(len(pieces)), lengths)))


def _rectangles(a: FloatArray, b: FloatArray, radius: FloatArray) -> FloatArray:
    """Corners ``(n, 4, 2)`` of the flat-capped buffers of segments ``a -> b`` ``(n, 2)``."""
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(length > 0, length, 1.0)
    nx, ny = -d[:, 1] / safe * radius, d[:, 0] / safe * radius
    out = np.empty((len(a), 4, 2))
    out[:, 0, 0], out[:, 0, 1] = a[:, 0] + nx, a[:, 1] + ny
    out[:, 1, 0], out[:, 1, 1] = a[:, 0] - nx, a[:, 1] - ny
    out[:, 2, 0], out[:, 2, 1] = b[:, 0] - nx, b[:, 1] - ny
    out[:, 3, 0], out[:, 3, 1] = b[:, 0] + nx, b[:, 1] + ny
    return out


# ------------------------------------------------------------------------------ path store
class _PathStore:
    """Every agent's path concatenated into flat arrays, for vectorised poses, bounds and
    straight pieces: arc lengths, coordinates, unwrapped headings and the straight-run id of each
    vertex's outgoing segment. A row's vertices are found by ``searchsorted`` on a global key
    (arc length + a per-row base), so queries cost O(agents · log vertices). The store is rebuilt
    whenever a path changes (route extensions, rare)."""

    def __init__(self, paths: list[AgentPath]) -> None:
        self.paths = list(paths)
        self.version = np.zeros(len(paths), dtype=np.int64)
        self._rebuild()

    def set(self, k: int, path: AgentPath) -> None:
        self.paths[k] = path
        self.version[k] += 1
        self._dirty = True

    def _rebuild(self) -> None:
        paths = self.paths
        n = np.array([len(p.s) for p in paths], dtype=np.int64)
        self.n_vertices = n
        self.offset = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        span = max((p.end - p.start for p in paths), default=0.0) + 1.0
        self.base = span * np.arange(len(paths), dtype=np.float64)
        # One padding element at the end keeps every reduceat index in range.
        def cat(values: list[np.ndarray], pad: float) -> np.ndarray:
            return np.concatenate([*values, [pad]]) if values else np.array([pad])
        self.s = cat([p.s for p in paths], np.inf)
        self.key = cat([p.s + self.base[k] for k, p in enumerate(paths)], np.inf)
        self.x = cat([p.x for p in paths], 0.0)
        self.y = cat([p.y for p in paths], 0.0)
        self.h = cat([p.heading_unwrapped for p in paths], 0.0)
        self.run = cat([np.append(p.runs, -1) for p in paths], -1).astype(np.int64)
        self._dirty = False

    def _fresh(self) -> None:
        if self._dirty:
            self._rebuild()

    def count(self, rows: IntArray, p: FloatArray, *, strict: bool = False) -> IntArray:
        """Vertices of each row with ``s <= p`` (``strict``: ``s < p``): bisect right / left."""
        self._fresh()
        found = np.searchsorted(self.key, p + self.base[rows], side="left" if strict else "right")
        return _clip(found - self.offset[rows], 0, self.n_vertices[rows])

    def _ranges(self, rows: IntArray, lo: FloatArray, hi: FloatArray) -> tuple[IntArray, IntArray]:
        """Flat index ranges ``[a, b)`` of the vertices of ``[lo, hi]`` and the ones bracketing it."""
        self._fresh()
        n = self.n_vertices[rows]
        first = np.maximum(self.count(rows, lo, strict=True) - 1, 0)
        last = np.minimum(self.count(rows, hi), n - 1)
        return self.offset[rows] + first, self.offset[rows] + np.maximum(last, first) + 1

    def bounds(self, rows: IntArray, lo: FloatArray, hi: FloatArray, *,
               headings: bool = False) -> FloatArray:
        """Bounding boxes ``(n, 4)`` (xmin, ymin, xmax, ymax) of the path pieces ``[lo, hi]``
        (with bracketing vertices); with ``headings``, two more columns: the smallest and largest
        unwrapped heading over the piece."""
        a, b = self._ranges(rows, lo, hi)
        idx = np.empty(2 * len(a), dtype=np.int64)
        idx[0::2], idx[1::2] = a, b
        out = np.empty((len(a), 6 if headings else 4))
        out[:, 0] = np.minimum.reduceat(self.x, idx)[0::2]
        out[:, 1] = np.minimum.reduceat(self.y, idx)[0::2]
        out[:, 2] = np.maximum.reduceat(self.x, idx)[0::2]
        out[:, 3] = np.maximum.reduceat(self.y, idx)[0::2]
        if headings:
            out[:, 4] = np.minimum.reduceat(self.h, idx)[0::2]
            out[:, 5] = np.maximum.reduceat(self.h, idx)[0::2]
        return out

    def poses(self, rows: IntArray, p: FloatArray) -> FloatArray:
        """Poses ``(n, 3)`` at arc lengths inside the paths (``AgentPath.state`` arithmetic)."""
        self._fresh()
        n = self.n_vertices[rows]
        i = self.offset[rows] + _clip(self.count(rows, p) - 1, 0, n - 2)
        last = self.offset[rows] + n - 1
        s0 = self.s[i]
        dp, ds = p - s0, self.s[i + 1] - s0
        at_end = p >= self.s[last]
        out = np.empty((len(rows), 3))
        for col, arr in enumerate((self.x, self.y, self.h)):
            v0 = arr[i]
            out[:, col] = np.where(at_end, arr[last], (arr[i + 1] - v0) / ds * dp + v0)
        out[:, 2] = principal_angle(out[:, 2])
        return out

    def vertex(self, rows: IntArray, idx: IntArray) -> FloatArray:
        """Vertices ``(n, 2)`` by index within their row."""
        self._fresh()
        f = self.offset[rows] + idx
        return _cols(self.x[f], self.y[f])

    def runs(self, rows: IntArray, idx: IntArray) -> IntArray:
        """Straight-run ids of segments by index within their row."""
        self._fresh()
        return self.run[self.offset[rows] + idx]


# ------------------------------------------------------------------------------- occupancy
class _Occupancy:
    """Every agent's occupancy entry: its snapped box (before its first update) or its projected
    footprint, as parameters with lazily built polygons (``part0`` the footprint's path piece or
    the box, ``part1`` the footprint's box or empty) and a bounding box."""

    def __init__(self, n: int) -> None:
        self.is_footprint = np.zeros(n, dtype=bool)
        self.start = np.zeros(n)
        self.end = np.zeros(n)
        self.pose = np.zeros((n, 3))
        self.version = np.zeros(n, dtype=np.int64)  # path version the footprint was made on
        self.paths: list[AgentPath | None] = [None] * n
        self.part0: ObjArray = np.full(n, None, dtype=object)
        self.part1: ObjArray = np.full(n, None, dtype=object)
        self.bbox = np.zeros((n, 4))

    def copy(self) -> _Occupancy:
        out = _Occupancy.__new__(_Occupancy)
        for name in ("is_footprint", "start", "end", "pose", "version", "part0", "part1", "bbox"):
            setattr(out, name, getattr(self, name).copy())
        out.paths = list(self.paths)
        return out


# --------------------------------------------------------------------------------- lanes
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


def _box_gap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance between axis-aligned boxes ``(n, 4)`` (0 where they overlap): a lower bound of
    the distance between any shapes inside them."""
    gx = np.maximum(0.0, np.maximum(b[:, 0] - a[:, 2], a[:, 0] - b[:, 2]))
    gy = np.maximum(0.0, np.maximum(b[:, 1] - a[:, 3], a[:, 1] - b[:, 3]))
    return np.hypot(gx, gy)


class _Search:
    """The nearest corridor-intersecting entry of each agent, over successive groups of
    candidate pairs. Candidates are evaluated in rounds, smallest box-distance bound first; a
    candidate whose bound exceeds the agent's best distance can neither win nor tie."""

    def __init__(self, corridors: ObjArray, own0: ObjArray, own1: ObjArray, own_box: FloatArray
                 ) -> None:
        n = len(corridors)
        self.corridors, self.own0, self.own1, self.own_box = corridors, own0, own1, own_box
        self.best_d = np.full(n, np.inf)
        self.best_key = np.full(n, np.inf)  # occupancy order of the best entry (ties)
        self.lead_id: list[str | None] = [None] * n
        self.lead_moving = np.zeros(n, dtype=bool)
        self.lead_speed = np.zeros(n)
        self.lead_heading = np.zeros(n)

    def run(self, owner: IntArray, part0: ObjArray, part1: ObjArray, box: FloatArray,
            key: FloatArray, ids: list[str], moving: BoolArray, speed: FloatArray,
            heading: FloatArray) -> None:
        """Consider candidate pairs (``owner``: agent index of each)."""
        if not len(owner):
            return
        bound = _box_gap(self.own_box[owner], box)
        order = np.lexsort((key, bound, owner))  # per agent, smallest bound first
        pending = np.ones(len(owner), dtype=bool)
        while True:
            live = pending & (bound <= self.best_d[owner])
            if not live.any():
                return
            # This round: per agent, its live pairs with the smallest bound (ties together).
            cand = order[live[order]]
            first = np.ones(len(cand), dtype=bool)
            first[1:] = owner[cand[1:]] != owner[cand[:-1]]
            group_start = np.maximum.accumulate(np.where(first, np.arange(len(cand)), 0))
            pick = cand[bound[cand] <= bound[cand][group_start]]
            pending[pick] = False
            corridor = self.corridors[owner[pick]]
            hit = shapely.intersects(part0[pick], corridor) | shapely.intersects(part1[pick], corridor)
            pick = pick[hit]
            if not len(pick):
                continue
            o0, o1 = self.own0[owner[pick]], self.own1[owner[pick]]
            d = np.nanmin(np.stack([shapely.distance(o0, part0[pick]),
                                    shapely.distance(o0, part1[pick]),
                                    shapely.distance(o1, part0[pick]),
                                    shapely.distance(o1, part1[pick])]), axis=0)
            for q, dq in zip(pick.tolist(), d.tolist(), strict=True):
                a = int(owner[q])
                if dq < self.best_d[a] or (dq == self.best_d[a] and key[q] < self.best_key[a]):
                    self.best_d[a], self.best_key[a] = dq, key[q]
                    self.lead_id[a] = ids[q]
                    self.lead_moving[a], self.lead_speed[a] = moving[q], speed[q]
                    self.lead_heading[a] = heading[q]


@dataclass(frozen=True, slots=True, eq=False)
class _Step:
    """One update's shared inputs: the state before it and the fixed occupancy entries."""

    act: IntArray
    near: BoolArray
    cover: FloatArray
    tspan: float
    bounded: FloatArray
    old: _Occupancy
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
        boxes: list[Any] = []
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
            snapped = np.array([self._nearest_pose(lane, float(state[0]), float(state[1]))])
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
        self._paths: list[AgentPath] = list(paths)
        self._store = _PathStore(paths)
        self._start = np.array([p.start for p in paths], dtype=np.float64)
        self._end = np.array([p.end for p in paths], dtype=np.float64)
        self._seg = np.array([max(self._lanes.max_segment_m, p.max_segment_m) for p in paths],
                             dtype=np.float64)
        lanes = [scenario.map.lanes[r[-1]] for r in routes]
        self._end_limit = np.array([lane.speed_limit_mps or 0.0 for lane in lanes], np.float64)
        self._signalised = [{lane.id} if lane.has_traffic_light else set() for lane in lanes]
        rows = np.arange(n)
        self._pose = (self._store.poses(rows, _clip(self._progress, self._start, self._end))
                      if n else np.zeros((0, 3)))
        self._occ = _Occupancy(n)
        for k, box in enumerate(boxes):
            self._occ.part0[k], self._occ.part1[k] = box, _EMPTY
        if n:
            self._occ.bbox[:] = shapely.bounds(np.array(boxes, dtype=object))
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
        agents = _cols(
            pose[:, 0], pose[:, 1], pose[:, 2], self._length[act], self._width[act],
            v * np.cos(pose[:, 2]), v * np.sin(pose[:, 2]),
        ) if len(act) else np.zeros((0, len(AgentIndex)))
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

        # Fixed entries: the ego box of this iteration, the open-loop objects of the next one.
        ol = np.flatnonzero(s.tracks.valid[nxt] & self._open_loop_mask)
        ol_states = s.tracks.states[nxt, ol]
        bounded = np.minimum(np.maximum(self._progress, self._start), self._end)
        near, cover = self._near_entries(act, bounded, tspan, ego_c, ol_states)
        interacting: BoolArray = np.asarray(near.any(axis=1), dtype=bool)
        stop_lines: dict[int, list[tuple[str, Any]]] = {}
        if red:
            for r, k in enumerate(act.tolist()):
                if self._signalised[k] & red:
                    lines = self._red_stop_lines(k, red)
                    if lines:
                        stop_lines[r] = lines
                        interacting[r] = True

        step = None
        rows = np.flatnonzero(interacting)
        if len(rows):
            fixed_pose = np.vstack([ego_c[None, :], ol_states[:, :3]])
            fixed_len = np.concatenate([[self._ego_length], ol_states[:, AgentIndex.LENGTH]])
            fixed_wid = np.concatenate([[self._ego_width], ol_states[:, AgentIndex.WIDTH]])
            step = _Step(
                act=act, near=near, cover=cover, tspan=tspan, bounded=bounded,
                old=self._occ.copy(),
                old_pose=self._pose.copy(), old_velocity=self._velocity.copy(),
                fixed_parts=np.asarray(shapely.polygons(box_corners(fixed_pose, fixed_len, fixed_wid))),
                fixed_bbox=_box_bounds(fixed_pose, fixed_len, fixed_wid),
                fixed_ids=["ego", *(s.tracks.tokens[k] for k in ol)],
                fixed_moving=np.concatenate([[True], np.zeros(len(ol), dtype=bool)]),
                fixed_speed=np.concatenate([[math.hypot(float(ego_state[EgoIndex.VELOCITY_X]),
                                                        float(ego_state[EgoIndex.VELOCITY_Y]))],
                                            np.zeros(len(ol))]),
                fixed_heading=np.concatenate([[float(ego_state[EgoIndex.HEADING])],
                                              np.zeros(len(ol))]),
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
        self._footprint_bounds(act)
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

    # -------------------------------------------------------------------------- broad phase
    def _near_entries(self, act: IntArray, bounded: FloatArray, tspan: float, ego_c: FloatArray,
                      ol_states: FloatArray) -> tuple[BoolArray, FloatArray]:
        """``(agents, entries)``: may the entry (agents, then the ego, then the open-loop
        objects) touch the agent's corridor? Conservative: False means it cannot. Also returns
        the boxes ``(agents, 4)`` covering each agent's entry before and after this update."""
        cfg = self.config
        pad = self._store
        lk, wk, vk = self._length[act], self._width[act], self._velocity[act]
        half_w = wk / 2.0 * _BUFFER_SLACK + 1e-6
        start, end = self._start[act], self._end[act]
        # Three path pieces per agent, bounded together: its corridor (from its bounded progress
        # to the end), the longest footprint it can have after this update, and the stretch its
        # box centre can move along.
        n_act = len(act)
        p = self._progress[act]
        v_max = vk + cfg.accel_max_mps2 * tspan
        c_lo, c_hi = bounded[act], _clip(p + vk * tspan, start, end)
        lo = np.concatenate([c_lo, _clip(p - lk / 2.0, start, end), c_lo])
        hi = np.concatenate([np.full(n_act, np.inf),
                             _clip(p + vk * tspan + lk / 2.0 + cfg.headway_time_s * v_max, start, end),
                             c_hi])
        rows3 = np.concatenate([act, act, act])
        piece = pad.bounds(rows3, lo, hi, headings=True)
        piece[: 2 * n_act, :2] -= np.concatenate([half_w, half_w])[:, None]
        piece[: 2 * n_act, 2:4] += np.concatenate([half_w, half_w])[:, None]
        corridor, new = piece[:n_act, :4], piece[n_act : 2 * n_act, :4]
        centres = piece[2 * n_act :, :4]
        h_lo, h_hi = piece[2 * n_act :, 4], piece[2 * n_act :, 5]
        cmax, smax = _max_abs_cos_sin(h_lo, h_hi)
        ex = lk / 2.0 * cmax + wk / 2.0 * smax + 1e-6
        ey = lk / 2.0 * smax + wk / 2.0 * cmax + 1e-6
        old = self._occ.bbox[act]
        cover = _cols(
            np.minimum.reduce([old[:, 0], new[:, 0], centres[:, 0] - ex]),
            np.minimum.reduce([old[:, 1], new[:, 1], centres[:, 1] - ey]),
            np.maximum.reduce([old[:, 2], new[:, 2], centres[:, 2] + ex]),
            np.maximum.reduce([old[:, 3], new[:, 3], centres[:, 3] + ey]),
        )
        fixed = _box_bounds(np.vstack([ego_c[None, :], ol_states[:, :3]]),
                            np.concatenate([[self._ego_length], ol_states[:, AgentIndex.LENGTH]]),
                            np.concatenate([[self._ego_width], ol_states[:, AgentIndex.WIDTH]]))
        entries = np.vstack([cover, fixed])
        near = ((entries[None, :, 2] >= corridor[:, None, 0])
                & (entries[None, :, 0] <= corridor[:, None, 2])
                & (entries[None, :, 3] >= corridor[:, None, 1])
                & (entries[None, :, 1] <= corridor[:, None, 3]))
        near[np.arange(len(act)), np.arange(len(act))] = False
        return near, cover

    # ---------------------------------------------------------------------------- geometry
    def _materialise(self, occ: _Occupancy, agents: IntArray) -> None:
        """Build the polygons of the footprints of ``agents`` in ``occ`` that have none yet."""
        todo = agents[occ.part0[agents] == None]  # noqa: E711 (element-wise on an object array)
        if not len(todo):
            return
        w = self._width[todo] / 2.0
        if len(todo) <= _SMALL_BATCH:  # a few: plain Python beats array set-up
            self._materialise_few(occ, todo)
            return
        corners = box_corners(occ.pose[todo], self._length[todo], w * 2.0)
        pieces = np.empty(len(todo), dtype=object)
        current = occ.version[todo] == self._store.version[todo]  # made on the current path
        rect = np.zeros(len(todo), dtype=bool)
        quads = np.zeros((len(todo), 4, 2))
        if current.any():
            sel = np.flatnonzero(current)
            rows = todo[sel]
            ok, q = self._trim_rectangles(rows, occ.start[rows], occ.end[rows], w[sel])
            rect[sel[ok]] = True
            quads[sel[ok]] = q[ok]
        polys = np.asarray(shapely.polygons(np.concatenate([corners, quads[rect]])))
        boxes, rects = polys[: len(todo)], polys[len(todo):]
        pieces[rect] = rects
        curved = np.flatnonzero(~rect)
        if len(curved):
            xy = []
            for i in curved.tolist():
                path = occ.paths[int(todo[i])]
                assert path is not None
                _, piece_xy = path.trim_piece(float(occ.start[todo[i]]), float(occ.end[todo[i]]),
                                              float(w[i]))
                xy.append(piece_xy)
            pieces[curved] = shapely.buffer(_lines(xy), w[curved], cap_style="flat")
        occ.part0[todo] = pieces
        occ.part1[todo] = boxes

    def _materialise_few(self, occ: _Occupancy, todo: IntArray) -> None:
        """``_materialise`` for a few footprints, one at a time (same geometry)."""
        quads: list[FloatArray] = []
        curved: list[FloatArray] = []
        curved_w: list[float] = []
        plan: list[tuple[int, int]] = []  # (box index, piece index; < 0: curved)
        for k in todo.tolist():
            path = occ.paths[k]
            assert path is not None
            w = float(self._width[k]) / 2.0
            rect, xy = path.trim_piece(float(occ.start[k]), float(occ.end[k]), w)
            box_i = len(quads)
            x, y, h = occ.pose[k].tolist()
            c, sn = math.cos(h), math.sin(h)
            half_l = float(self._length[k]) / 2.0
            lx, ly, wx, wy = half_l * c, half_l * sn, -w * sn, w * c
            quads.append(np.array([[x + lx + wx, y + ly + wy], [x - lx + wx, y - ly + wy],
                                   [x - lx - wx, y - ly - wy], [x + lx - wx, y + ly - wy]]))
            if rect is not None:
                plan.append((box_i, len(quads)))
                quads.append(rect)
            else:
                plan.append((box_i, -1 - len(curved)))
                curved.append(xy)
                curved_w.append(w)
        polys = shapely.polygons(np.stack(quads))
        buffers = (shapely.buffer(_lines(curved), np.array(curved_w), cap_style="flat")
                   if curved else [])
        for k, (box_i, piece_i) in zip(todo.tolist(), plan, strict=True):
            occ.part1[k] = polys[box_i]
            occ.part0[k] = polys[piece_i] if piece_i >= 0 else buffers[-1 - piece_i]

    def _trim_rectangles(self, rows: IntArray, start: FloatArray, end: FloatArray,
                         radius: FloatArray) -> tuple[BoolArray, FloatArray]:
        """``trim_path`` pieces of the current paths as rectangles where they are straight:
        (straight mask, corners ``(n, 4, 2)``)."""
        pad = self._store
        front = pad.count(rows, start)
        n = pad.n_vertices[rows]
        tail = pad.count(rows, end, strict=True) - 1
        last_two, first_two = front >= n, tail < 0
        a = pad.poses(rows, start)[:, :2]
        b = pad.poses(rows, end)[:, :2]
        first = np.maximum(front - 1, 0)
        last = np.minimum(np.maximum(tail, front - 1), n - 2)
        a = np.where(last_two[:, None], pad.vertex(rows, n - 2),
                     np.where(first_two[:, None], pad.vertex(rows, np.zeros_like(n)), a))
        b = np.where(last_two[:, None], pad.vertex(rows, n - 1),
                     np.where(first_two[:, None], pad.vertex(rows, np.ones_like(n)), b))
        first = np.where(last_two, n - 2, np.where(first_two, 0, first))
        last = np.where(last_two, n - 2, np.where(first_two, 0, last))
        straight = ((pad.runs(rows, first) == pad.runs(rows, last))
                    & (np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]) > 0))
        return straight, _rectangles(a, b, radius)

    def _corridors(self, agents: IntArray, bounded: FloatArray) -> ObjArray:
        """Corridor polygons (flat-capped buffers of the paths ahead) of ``agents``."""
        pad = self._store
        front = pad.count(agents, bounded)
        n = pad.n_vertices[agents]
        w = self._width[agents] / 2.0
        at_end = front >= n
        a = np.where(at_end[:, None], pad.vertex(agents, n - 2),
                     pad.poses(agents, bounded)[:, :2])
        b = pad.vertex(agents, n - 1)
        first = np.where(at_end, n - 2, front - 1)
        straight = ((pad.runs(agents, first) == pad.runs(agents, n - 2))
                    & (np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]) > 0))
        out = np.empty(len(agents), dtype=object)
        if straight.any():
            out[straight] = shapely.polygons(_rectangles(a[straight], b[straight], w[straight]))
        curved = np.flatnonzero(~straight)
        if len(curved):
            xy = [self._paths[int(agents[i])].to_go_piece(float(bounded[i]), float(w[i]))[1]
                  for i in curved.tolist()]
            out[curved] = shapely.buffer(_lines(xy), w[curved], cap_style="flat")
        return out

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
        corridors = self._corridors(agents, step.bounded[agents])
        old = step.old
        self._materialise(old, np.unique(np.concatenate([agents, j[is_agent & ~newer]])))
        search = _Search(corridors, old.part0[agents], old.part1[agents], old.bbox[agents])

        # Entries independent of the order, and the stop lines of red connectors on the route.
        ind = np.flatnonzero(~newer)
        jj = np.maximum(j[ind], 0)
        fx = np.where(is_agent[ind], 0, col[ind] - na)
        ag = is_agent[ind]
        p0 = np.where(ag, old.part0[jj], step.fixed_parts[fx])
        p1 = np.where(ag, old.part1[jj], _EMPTY)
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
            p1 = np.concatenate([p1, np.full(len(extra), _EMPTY, dtype=object)])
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
        bound = _box_gap(own_box[pr[nw]], step.cover[col[nw]])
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
                self._materialise(self._occ, np.unique(jn))
                search.run(pr[mine], self._occ.part0[jn], self._occ.part1[jn], step.cover[col[mine]],
                           col[mine].astype(np.float64), [self._tokens[a] for a in jn.tolist()],
                           np.ones(len(mine), dtype=bool), self._velocity[jn], self._pose[jn, 2])
            wave = np.flatnonzero(level == lv)
            self._finish(agents[wave], search, wave, step)

    def _finish(self, agents: IntArray, search: _Search, idx: IntArray, step: _Step) -> None:
        """IDM step of agents whose lead search is complete (``idx`` into the search arrays)."""
        lead = search.best_key[idx] < np.inf
        distance = np.where(lead, search.best_d[idx], self._end[agents] - self._progress[agents])
        length_rear = np.where(lead, 0.0, self._length[agents] / 2.0)
        rel = principal_angle(search.lead_heading[idx] - step.old_pose[agents, 2])
        v_lead = np.where(lead & search.lead_moving[idx], search.lead_speed[idx] * np.cos(rel), 0.0)
        leads = [search.lead_id[i] for i in idx.tolist()]
        self._idm_step(agents, distance, v_lead, length_rear, step.tspan)
        self._after_steps(agents, leads, distance, v_lead, length_rear)

    def _footprint_bounds(self, agents: IntArray) -> None:
        """Bounding boxes of the footprints made in this update: the path piece (with bracketing
        vertices) buffered, and the box."""
        occ = self._occ
        half_w = self._width[agents] / 2.0 * _BUFFER_SLACK + 1e-6
        piece = self._store.bounds(agents, occ.start[agents], occ.end[agents])
        box = _box_bounds(self._pose[agents], self._length[agents], self._width[agents])
        occ.bbox[agents] = _cols(
            np.minimum(piece[:, 0] - half_w, box[:, 0]), np.minimum(piece[:, 1] - half_w, box[:, 1]),
            np.maximum(piece[:, 2] + half_w, box[:, 2]), np.maximum(piece[:, 3] + half_w, box[:, 3]),
        )

    # ------------------------------------------------------------------------------ updates
    def _idm_step(self, agents: IntArray, lead_distance: FloatArray, lead_velocity: FloatArray,
                  length_rear: FloatArray, tspan: float) -> None:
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
        self._velocity[agents] = np.maximum(v + tspan * _clip(v_dot, -b, a), 0.0)

    def _after_steps(self, agents: IntArray, leads: list[str | None], distance: FloatArray,
                     v_lead: FloatArray, length_rear: FloatArray) -> None:
        """New poses and footprints of agents after their IDM step; record the updates."""
        p, v = self._progress[agents], self._velocity[agents]
        start, end = self._start[agents], self._end[agents]
        if len(agents) <= _SMALL_BATCH:
            for k in agents.tolist():
                path = self._paths[k]
                self._pose[k] = path.state(path.clamp(float(self._progress[k])))
        else:
            self._pose[agents] = self._store.poses(agents, _clip(p, start, end))
        length = self._length[agents]
        occ = self._occ
        occ.is_footprint[agents] = True
        occ.start[agents] = _clip(p - length / 2.0, start, end)
        occ.end[agents] = _clip(p + length / 2.0 + v * self.config.headway_time_s, start, end)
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
