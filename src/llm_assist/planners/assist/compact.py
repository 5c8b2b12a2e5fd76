"""The compact scene: the few facts a parameter decision needs, in about 150-250 tokens.

The paper's scene text lists every entity's poses at three time points (1,900 tokens on a busy
scene), which a small local model cannot read in time on two cores and which still omits what a
decision turns on. This view is computed in the ego frame (x forward, y left, metres) along the
route corridor and says:

* the ego's speed, the lane's speed limit and the ego's offset from its lane centre;
* the ego lane and its same-direction neighbours: whether each exists, the lateral offset of its
  centre from the ego (the value a ``lateral_offsets`` entry needs to drive there), whether it
  continues on the route, and whether it is free or what occupies it (distance, size, speed);
* the route's next manoeuvre within ``lookahead_m``: a turn at an intersection, a sharp bend
  (radius and the comfortable speed for ``comfort_lat_accel``), the lane narrowing below the
  ego's width;
* the nearest agents relative to the ego, the next traffic light on the route, and the nearest
  pedestrian or cyclist ahead beside the ego lane (within ``roadside_m`` of its edge: someone
  who may step out, listed even when parked cars are nearer);
* PDM's proposals summarised: the best score and what fails (collisions, leaving the road,
  no progress), and how far the chosen plan moves against what the free route allows.

Numbers are rounded to whole metres / one decimal, because the model's tokenizer spends one
token per digit. Facts come from the map and the tracked objects only; nothing from the data
files (ids, tokens) is copied into the text.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import to_local
from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.planners.assist.hazards import curvature_ahead
from llm_assist.planners.assist.pdm_view import PDMOutcome
from llm_assist.sim.planner import PlannerInput
from llm_assist.world.map import Map

__all__ = [
    "CompactConfig",
    "CompactScene",
    "EgoLaneState",
    "LaneFact",
    "ObjectFact",
    "describe_compact",
    "ego_lane_state",
    "format_compact",
]

FloatArray = npt.NDArray[np.float64]

_KIND = {ObjectType.VEHICLE: "vehicle", ObjectType.PEDESTRIAN: "pedestrian",
         ObjectType.BICYCLE: "cyclist", ObjectType.TRAFFIC_CONE: "cone",
         ObjectType.BARRIER: "barrier", ObjectType.CZONE_SIGN: "sign",
         ObjectType.GENERIC_OBJECT: "object"}
_AGENT_KINDS = frozenset({"vehicle", "pedestrian", "cyclist"})
_FRONT_M = PACIFICA.front_length_m
_NEEDED_WIDTH_M = PACIFICA.width_m + 0.4  # free width a lane must keep for the ego to pass


@dataclass(frozen=True, slots=True)
class CompactConfig:
    """What the compact scene looks at.

    Attributes:
        lookahead_m: How far ahead along the route lanes are checked [m].
        behind_m: How far behind objects in neighbour lanes count (lane changes) [m].
        max_agents: Nearest agents listed.
        comfort_lat_accel: Lateral acceleration of the comfortable bend speed [m/s^2].
        sharp_radius_m: Bends tighter than this are reported [m].
        horizon_s: PDM's planning horizon, for the free-route distance [s].
        roadside_m: Pedestrians and cyclists ahead this far beyond the ego lane's edge (or
            in it) are reported as roadside hazards [m].
    """

    lookahead_m: float = 80.0
    behind_m: float = 15.0
    max_agents: int = 3
    comfort_lat_accel: float = 2.0
    sharp_radius_m: float = 40.0
    horizon_s: float = 8.0
    roadside_m: float = 4.0

    def __post_init__(self) -> None:
        for name in ("lookahead_m", "behind_m", "comfort_lat_accel", "sharp_radius_m",
                     "horizon_s", "roadside_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"CompactConfig.{name} must be > 0, got {v}")
        if not 0 <= self.max_agents <= 10:
            raise ValueError("CompactConfig.max_agents must be in [0, 10]")


@dataclass(frozen=True, slots=True)
class ObjectFact:
    """An object relative to the ego (ego frame at the rear axle, + y = left).

    Attributes:
        kind: ``"vehicle"``, ``"pedestrian"``, ``"cyclist"``, ``"cone"``, ...
        ahead_m: Gap along the lane from the ego's front bumper to the object's near end [m]
            (negative: behind the ego's rear).
        left_m: Lateral position of its centre [m].
        length_m: Box length [m].
        width_m: Box width [m].
        speed_mps: Speed [m/s].
        token: The track's token (for bookkeeping; never printed).
    """

    kind: str
    ahead_m: float
    left_m: float
    length_m: float
    width_m: float
    speed_mps: float
    token: str = ""

    @property
    def stopped(self) -> bool:
        """Whether it stands still."""
        return self.speed_mps < 0.5


@dataclass(frozen=True, slots=True)
class LaneFact:
    """The ego lane or a neighbour.

    Attributes:
        name: ``"ego lane"``, ``"left lane"`` or ``"right lane"``.
        exists: Whether there is such a same-direction lane.
        offset_m: Lateral offset of its centre from the ego [m], + = left.
        on_route: Whether it continues along the route.
        blocker: The nearest object ahead that leaves too little free width, if any.
        free_width_m: Free width beside that blocker [m].
        nearest: The nearest other object in the lane (ahead or just behind), if any.
        lead: The nearest agent (vehicle, pedestrian, cyclist) ahead in the lane, if any.
    """

    name: str
    exists: bool
    offset_m: float = 0.0
    on_route: bool = False
    blocker: ObjectFact | None = None
    free_width_m: float | None = None
    nearest: ObjectFact | None = None
    lead: ObjectFact | None = None


@dataclass(frozen=True, slots=True)
class CompactScene:
    """The facts of one step.

    Attributes:
        speed_mps: Ego speed [m/s].
        limit_mps: Speed limit of the ego lane [m/s], None if unknown.
        lane_offset_m: Ego rear axle's offset from its lane centre [m], + = left.
        lanes: Ego lane, left lane, right lane.
        manoeuvre: The route's next manoeuvre in words.
        bend_radius_m: Tightest bend radius ahead [m], None if none is sharp.
        bend_ahead_m: Distance to it [m].
        comfort_speed_mps: The comfortable speed for that bend [m/s].
        narrowing_m: Distance to where the ego lane gets narrower than the ego [m], None if not.
        light: ``(status, distance_m)`` of the next light on the route, None if none.
        agents: The nearest agents (not static objects).
        pdm: One line summarising PDM's proposals, None without an outcome.
        pdm_progress_m: How far PDM's chosen plan moves over the horizon [m].
        free_progress_m: How far the free route allows over the horizon [m].
        roadside: The nearest pedestrian or cyclist ahead beside (or in) the ego lane, if any.
    """

    speed_mps: float
    limit_mps: float | None
    lane_offset_m: float
    lanes: tuple[LaneFact, ...]
    manoeuvre: str
    bend_radius_m: float | None = None
    bend_ahead_m: float | None = None
    comfort_speed_mps: float | None = None
    narrowing_m: float | None = None
    light: tuple[str, float] | None = None
    agents: tuple[ObjectFact, ...] = ()
    pdm: str | None = None
    pdm_progress_m: float | None = None
    free_progress_m: float | None = None
    roadside: ObjectFact | None = None

    def lane(self, name: str) -> LaneFact:
        """A lane fact by name."""
        return next(f for f in self.lanes if f.name == name)


# ------------------------------------------------------------------------------ geometry
def _corridor(m: Map, start: str, route: frozenset[str], length_m: float,
              s0: float) -> tuple[Path, list[str]]:
    """The lane ``start`` and its successors (on-route ones first) until ``length_m`` past
    ``s0``; returns the joined centre line and the lane ids."""
    ids = [start]
    total = m.lanes[start].baseline.length - s0
    while total < length_m:
        outs = [o for o in m.lanes[ids[-1]].outgoing if o in m.lanes]
        if not outs:
            break
        on = [o for o in outs if m.lanes[o].roadblock_id in route]
        nxt = (on or outs)[0]
        if nxt in ids:
            break
        ids.append(nxt)
        total += m.lanes[nxt].baseline.length
    return Path.concatenate([m.lanes[i].baseline for i in ids]), ids


def _neighbour(m: Map, lane_id: str, side: int) -> str | None:
    """The same-direction lane beside ``lane_id`` (side -1: left, +1: right), if any."""
    lane = m.lanes[lane_id]
    rb = m.roadblocks.get(lane.roadblock_id)
    if rb is None or lane_id not in rb.lane_ids:
        return None
    k = rb.lane_ids.index(lane_id) + side
    return rb.lane_ids[k] if 0 <= k < len(rb.lane_ids) else None


def _width_at(m: Map, lane_id: str, s: npt.ArrayLike) -> FloatArray:
    """Lane width [m] at arc lengths ``s`` of its centre line (vectorised)."""
    lane = m.lanes[lane_id]
    p = lane.baseline.interpolate(np.atleast_1d(np.asarray(s, np.float64)))[:, :2]
    left = lane.left_boundary.interpolate(lane.left_boundary.project(p))[:, :2]
    right = lane.right_boundary.interpolate(lane.right_boundary.project(p))[:, :2]
    out: FloatArray = np.hypot(*(left - right).T)
    return out


def _objects(planner_input: PlannerInput) -> list[tuple[str, FloatArray, str]]:
    obs = planner_input.observation
    return [(_KIND.get(ObjectType(int(t)), "object"), obs.states[i], obs.tokens[i])
            for i, t in enumerate(obs.types)]


def _lane_fact(name: str, m: Map, lane_id: str | None, ego: FloatArray, route: frozenset[str],
               objects: Sequence[tuple[str, FloatArray, str]], cfg: CompactConfig) -> LaneFact:
    if lane_id is None:
        return LaneFact(name, False)
    base = m.lanes[lane_id].baseline
    s_ego, lat_ego = (float(v) for v in base.frenet(ego[:2]))
    path, ids = _corridor(m, lane_id, route, cfg.lookahead_m, s_ego)
    on_route = all(m.lanes[i].roadblock_id in route for i in ids)
    half = float(_width_at(m, lane_id, s_ego)[0]) / 2.0
    blocker: ObjectFact | None = None
    free: float | None = None
    nearest: ObjectFact | None = None
    lead: ObjectFact | None = None
    if not objects:
        return LaneFact(name, True, -lat_ego, on_route)
    states = np.stack([o[1] for o in objects])
    fr = path.frenet(states[:, [AgentIndex.X, AgentIndex.Y]])
    rel_h = states[:, AgentIndex.HEADING] - path.interpolate(fr[:, 0])[:, 2]
    length, width = states[:, AgentIndex.LENGTH], states[:, AgentIndex.WIDTH]
    half_w = 0.5 * (np.abs(np.sin(rel_h)) * length + np.abs(np.cos(rel_h)) * width)
    gaps = fr[:, 0] - s_ego - 0.5 * length - _FRONT_M
    rear = fr[:, 0] - s_ego + 0.5 * length + PACIFICA.rear_length_m
    inside = (fr[:, 1] + half_w > -half) & (fr[:, 1] - half_w < half) & \
        (gaps <= cfg.lookahead_m) & (rear >= -cfg.behind_m)
    for i in (int(k) for k in np.flatnonzero(inside)):
        st = states[i]
        local = to_local(st[[AgentIndex.X, AgentIndex.Y]], ego[:3])
        gap = float(gaps[i])
        fact = ObjectFact(objects[i][0], gap, float(local[1]), float(length[i]),
                          float(width[i]),
                          float(np.hypot(st[AgentIndex.VELOCITY_X], st[AgentIndex.VELOCITY_Y])),
                          objects[i][2])
        if nearest is None or abs(gap) < abs(nearest.ahead_m):
            nearest = fact
        if fact.kind in _AGENT_KINDS and gap >= 0 and (lead is None or gap < lead.ahead_m):
            lead = fact
        lo, hi = float(fr[i, 1] - half_w[i]), float(fr[i, 1] + half_w[i])
        room = max(half - hi, lo + half, 0.0)
        if gap > -1.0 and fact.stopped and room < _NEEDED_WIDTH_M and (
                blocker is None or gap < blocker.ahead_m):
            blocker, free = fact, room
    return LaneFact(name, True, -lat_ego, on_route, blocker, free, nearest, lead)


def _roadside(m: Map, lane_id: str, path: Path, s_ego: float, ego: FloatArray,
              objects: Sequence[tuple[str, FloatArray, str]], cfg: CompactConfig
              ) -> ObjectFact | None:
    """The nearest pedestrian or cyclist ahead along ``path`` within ``cfg.roadside_m`` of the
    edge of lane ``lane_id`` (the ego's, at ``s_ego``); ``ahead_m`` is the gap from the ego's
    front."""
    half_m = float(_width_at(m, lane_id, s_ego)[0]) / 2.0
    best: ObjectFact | None = None
    for kind, st, token in objects:
        if kind not in ("pedestrian", "cyclist"):
            continue
        s, lat = (float(v) for v in path.frenet(st[[AgentIndex.X, AgentIndex.Y]]))
        gap = s - s_ego - _FRONT_M
        if not (0.0 <= gap <= cfg.lookahead_m and abs(lat) <= half_m + cfg.roadside_m):
            continue
        if best is None or gap < best.ahead_m:
            local = to_local(st[[AgentIndex.X, AgentIndex.Y]], ego[:3])
            best = ObjectFact(kind, gap, float(local[1]), float(st[AgentIndex.LENGTH]),
                              float(st[AgentIndex.WIDTH]),
                              float(np.hypot(st[AgentIndex.VELOCITY_X],
                                             st[AgentIndex.VELOCITY_Y])), token)
    return best


def _manoeuvre(m: Map, path: Path, ids: Sequence[str], s_ego: float,
               cfg: CompactConfig) -> tuple[str, float | None, float | None]:
    """The next turn in words, and the tightest bend ahead (radius, distance)."""
    run = -s_ego
    text = f"straight for {cfg.lookahead_m:.0f} m"
    for lid in ids:
        lane = m.lanes[lid]
        if lane.is_connector and lane.turn_type in ("LEFT", "RIGHT", "UTURN"):
            turn = "u-turn" if lane.turn_type == "UTURN" else f"{lane.turn_type.lower()} turn"
            text = f"{turn} in {max(run - _FRONT_M, 0.0):.0f} m"
            break
        run += lane.baseline.length
        if run > cfg.lookahead_m:
            break
    d, kappa = curvature_ahead(path, s_ego, cfg.lookahead_m)
    if not len(d):
        return text, None, None
    k = int(np.argmax(kappa))
    if kappa[k] <= 1.0 / cfg.sharp_radius_m:
        return text, None, None
    return text, float(1.0 / kappa[k]), float(d[k])


def _narrowing(m: Map, ids: Sequence[str], s_ego: float, cfg: CompactConfig) -> float | None:
    """Distance to where the ego lane gets narrower than the ego needs, if within reach."""
    run = -s_ego
    for lid in ids:
        length = m.lanes[lid].baseline.length
        s = np.arange(0.0, length, 2.0)
        d = run + s
        keep = (d >= 0.0) & (d <= cfg.lookahead_m)
        if keep.any():
            narrow = np.flatnonzero(_width_at(m, lid, s[keep]) < _NEEDED_WIDTH_M)
            if len(narrow):
                return max(float(d[keep][narrow[0]]) - _FRONT_M, 0.0)
        run += length
        if run > cfg.lookahead_m:
            break
    return None


def _light(planner_input: PlannerInput, m: Map, ids: Sequence[str], s_ego: float
           ) -> tuple[str, float] | None:
    run = -s_ego
    for lid in ids:
        status = planner_input.traffic_lights.get(lid)
        if status is not None and status != TrafficLightStatus.UNKNOWN:
            return TrafficLightStatus(int(status)).name.lower(), max(run - _FRONT_M, 0.0)
        run += m.lanes[lid].baseline.length
    return None


def _pdm_summary(outcome: PDMOutcome, free_m: float) -> tuple[str, float]:
    sc = outcome.scores
    n = sc.num_proposals
    bad = []
    for key, words in (("collision", "collide"), ("drivable", "leave the road"),
                       ("ttc", "get too close"), ("direction", "drive against traffic")):
        v = sc.metrics.get(key)
        if v is not None and len(v):
            k = int(np.sum(np.asarray(v) < 1.0))
            if k:
                bad.append(f"{k} {words}")
    xy = outcome.trajectory.states[:, :2]
    moved = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    text = (f"PDM: {n} plans, best score {sc.best_score:.1f}"
            + (f"; {', '.join(bad)}" if bad else "")
            + f"; its plan moves {moved:.0f} m of {free_m:.0f} m possible")
    if sc.emergency_brake:
        text += "; emergency brake"
    return text + ".", moved


@dataclass(frozen=True, slots=True)
class EgoLaneState:
    """What the stall triggers need: the ego lane's fact, its limit and the free distance.

    Attributes:
        lane: The ego lane's fact (blocker, nearest object).
        limit_mps: Its speed limit [m/s], None if unknown.
        free_m: How far the route allows the ego to drive over the horizon [m]: the limit's
            distance, shortened by a red light and by agents in the lane (to their gap plus
            their own travel), but not by a stopped blocker.
        path: The ego lane's centre line and its successors along the route (the corridor).
        s_ego: The ego's arc length on ``path`` [m].
        roadside: The nearest pedestrian or cyclist ahead beside the lane (:func:`_roadside`).
    """

    lane: LaneFact
    limit_mps: float | None
    free_m: float
    path: Path
    s_ego: float
    roadside: ObjectFact | None = None


def ego_lane_state(planner_input: PlannerInput, map_: Map, route_roadblock_ids: Sequence[str],
                   config: CompactConfig | None = None) -> EgoLaneState:
    """The ego lane's state for the stall triggers (cheaper than :func:`describe_compact`)."""
    cfg = config or CompactConfig()
    ego = planner_input.ego_state
    route = frozenset(route_roadblock_ids)
    ego_lane = map_.nearest_lane(float(ego[0]), float(ego[1]), float(ego[EgoIndex.HEADING]))
    lane = map_.lanes[ego_lane]
    objects = _objects(planner_input)
    fact = _lane_fact("ego lane", map_, ego_lane, ego, route, objects, cfg)
    s_ego = float(lane.baseline.project(ego[:2]))
    path, ids = _corridor(map_, ego_lane, route, cfg.lookahead_m, s_ego)
    return EgoLaneState(fact, lane.speed_limit_mps,
                        _free_distance(planner_input, map_, ids, s_ego, fact,
                                       lane.speed_limit_mps, cfg),
                        path, s_ego, _roadside(map_, ego_lane, path, s_ego, ego, objects, cfg))


def _free_distance(planner_input: PlannerInput, map_: Map, ids: Sequence[str], s_ego: float,
                   fact: LaneFact, limit: float | None, cfg: CompactConfig) -> float:
    free = (limit or 15.0) * cfg.horizon_s
    lead = fact.lead
    if lead is not None and lead is not fact.blocker:
        free = min(free, lead.ahead_m + lead.speed_mps * cfg.horizon_s)
    light = _light(planner_input, map_, ids, s_ego)
    if light is not None and light[0] in ("red", "yellow"):
        free = min(free, light[1])
    return free


def describe_compact(planner_input: PlannerInput, map_: Map, route_roadblock_ids: Sequence[str],
                     outcome: PDMOutcome | None = None,
                     config: CompactConfig | None = None) -> CompactScene:
    """The compact facts of the current step (see the module docstring)."""
    cfg = config or CompactConfig()
    ego = planner_input.ego_state
    speed = float(np.hypot(ego[EgoIndex.VELOCITY_X], ego[EgoIndex.VELOCITY_Y]))
    route = frozenset(route_roadblock_ids)
    ego_lane = map_.nearest_lane(float(ego[0]), float(ego[1]), float(ego[EgoIndex.HEADING]))
    lane = map_.lanes[ego_lane]
    s_ego, lat_ego = (float(v) for v in lane.baseline.frenet(ego[:2]))
    objects = _objects(planner_input)
    facts = (
        _lane_fact("ego lane", map_, ego_lane, ego, route, objects, cfg),
        _lane_fact("left lane", map_, _neighbour(map_, ego_lane, -1), ego, route, objects, cfg),
        _lane_fact("right lane", map_, _neighbour(map_, ego_lane, +1), ego, route, objects, cfg),
    )
    path, ids = _corridor(map_, ego_lane, route, cfg.lookahead_m, s_ego)
    text, radius, bend_at = _manoeuvre(map_, path, ids, s_ego, cfg)
    comfort = None if radius is None else math.sqrt(cfg.comfort_lat_accel * radius)
    limit = lane.speed_limit_mps
    free_m = _free_distance(planner_input, map_, ids, s_ego, facts[0], limit, cfg)
    light = _light(planner_input, map_, ids, s_ego)
    agents = []
    for kind, st, token in objects:
        if kind not in _AGENT_KINDS:
            continue
        local = to_local(st[[AgentIndex.X, AgentIndex.Y]], ego[:3])
        agents.append(ObjectFact(kind, float(local[0]), float(local[1]),
                                 float(st[AgentIndex.LENGTH]), float(st[AgentIndex.WIDTH]),
                                 float(np.hypot(st[AgentIndex.VELOCITY_X],
                                                st[AgentIndex.VELOCITY_Y])), token))
    agents.sort(key=lambda a: math.hypot(a.ahead_m, a.left_m))
    pdm, moved = (None, None) if outcome is None else _pdm_summary(outcome, free_m)
    return CompactScene(speed, limit, lat_ego, facts, text, radius, bend_at, comfort,
                        _narrowing(map_, ids, s_ego, cfg), light,
                        tuple(agents[: cfg.max_agents]), pdm, moved, free_m,
                        _roadside(map_, ego_lane, path, s_ego, ego, objects, cfg))


# ------------------------------------------------------------------------------ text
def _m(x: float) -> str:
    return f"{x:.0f}" if abs(x) >= 10 else f"{x:.1f}"


def _obj(o: ObjectFact) -> str:
    state = "stopped" if o.stopped else f"{o.speed_mps:.0f} m/s"
    where = f"{_m(o.ahead_m)} m ahead" if o.ahead_m >= 0 else f"{_m(-o.ahead_m)} m behind"
    return f"{o.kind} {where}, {o.length_m:.1f}x{o.width_m:.1f} m, {state}"


def _lane_line(f: LaneFact) -> str:
    if not f.exists:
        return f"- {f.name}: none."
    head = f"- {f.name}: centre {f.offset_m:+.1f} m"
    if not f.on_route:
        head += ", leaves the route"
    if f.blocker is not None:
        return (f"{head}; BLOCKED by {_obj(f.blocker)}, free width "
                f"{(f.free_width_m or 0.0):.1f} m.")
    if f.nearest is not None:
        return f"{head}; {_obj(f.nearest)}."
    return f"{head}; free."


def format_compact(scene: CompactScene, extra: Mapping[str, str] | None = None) -> str:
    """The compact scene text (one fact per line)."""
    limit = "unknown" if scene.limit_mps is None else f"{scene.limit_mps:.0f} m/s"
    lines = [f"Ego: {scene.speed_mps:.1f} m/s, limit {limit}, "
             f"{scene.lane_offset_m:+.1f} m from lane centre. Offsets: + = left."]
    lines += [_lane_line(f) for f in scene.lanes]
    route = f"Route: {scene.manoeuvre}"
    if scene.bend_radius_m is not None and scene.bend_ahead_m is not None:
        route += (f"; bend of radius {scene.bend_radius_m:.0f} m in {scene.bend_ahead_m:.0f} m "
                  f"(comfortable below {(scene.comfort_speed_mps or 0.0):.0f} m/s)")
    if scene.narrowing_m is not None:
        route += f"; ego lane narrower than the ego in {scene.narrowing_m:.0f} m"
    lines.append(route + ".")
    if scene.light is not None:
        lines.append(f"Light: {scene.light[0]} in {scene.light[1]:.0f} m.")
    if scene.agents:
        lines.append("Near: " + "; ".join(
            f"{a.kind} at x {_m(a.ahead_m)} y {_m(a.left_m)} m, {a.speed_mps:.0f} m/s"
            for a in scene.agents) + ".")
    ped = scene.roadside
    if ped is not None and ped.token not in {a.token for a in scene.agents}:
        lines.append(f"Roadside: {ped.kind} {_m(ped.ahead_m)} m ahead at y {_m(ped.left_m)} m, "
                     f"{ped.speed_mps:.0f} m/s.")
    if scene.pdm:
        lines.append(scene.pdm)
    for k, v in (extra or {}).items():
        lines.append(f"{k}: {v}")
    return "\n".join(lines)
