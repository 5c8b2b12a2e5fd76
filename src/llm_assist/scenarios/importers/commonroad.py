"""Importer for CommonRoad XML scenarios (``commonroad-io``, the ``commonroad`` extra).

* **Lanelets** -> ``lanegraph`` source lanes with their exact left / right edges; lanelets that an
  intersection lists as outgoing (or typed ``intersection``) are lane connectors, the others are
  split by geometry like Waymo lanes. Crosswalk lanelets become crosswalks, sidewalks walkways.
* **Speed limits**: the lanelet's ``MAX_SPEED`` traffic sign (m/s), else the nearest signed
  predecessor's, else ``SPEED_LIMIT_DEFAULTS_MPS`` by lanelet type (documented table).
* **Traffic lights** on a lanelet control the lanelets after it (its successors); their cycle
  gives the status per step (``RED_YELLOW`` counts as red, inactive lights as unknown).
* **Obstacles** -> tracks: dynamic obstacles' initial state plus trajectory, static obstacles at
  every step; boxes from rectangles (circles: diameter, polygons: minimum rotated rectangle);
  resampled to the 10 Hz time base when the scenario's step differs.
* **Planning problem** -> one scenario each. CommonRoad logs no ego trajectory, so the expert is
  synthetic and documented as such in ``Scenario.metadata["expert"]``: it follows the centre
  line of the shortest lanelet path from the initial lanelet to the goal lanelets at its initial
  speed, slowing behind logged objects on that path (IDM), with the history extrapolated
  backwards at the initial speed. The route
  is the roadblocks that path drives through; the goal pose is the goal region's centre.
  Files without a planning problem get one ego on the longest lanelet (``planning_problem:
  false`` in the metadata).
* **Length**: the obstacles' horizon or the goal's time, capped at ``duration_s``.
"""

from __future__ import annotations

import contextlib
import gzip
import logging
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.core.units import DT_S, KMH_TO_MPS, NUM_HISTORY_SAMPLES, US_PER_S
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.scenarios.importers.commonroad_expert import _expert, _position, _problems, _value
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.lanegraph import LaneGraph, build_lane_graph
from llm_assist.scenarios.importers.lanesource import (
    DEFAULT_LANE_GRAPH,
    LaneGraphConfig,
    SourceLane,
)
from llm_assist.scenarios.importers.route import route_or_nearest
from llm_assist.world.map import Area, Layer
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights

FloatArray = npt.NDArray[np.float64]

SPEED_LIMIT_DEFAULTS_MPS: dict[str, float] = {
    "interstate": 130 * KMH_TO_MPS,
    "highway": 130 * KMH_TO_MPS,
    "mainCarriageWay": 130 * KMH_TO_MPS,
    "accessRamp": 80 * KMH_TO_MPS,
    "exitRamp": 80 * KMH_TO_MPS,
    "country": 100 * KMH_TO_MPS,
    "urban": 50 * KMH_TO_MPS,
    "bicycleLane": 25 * KMH_TO_MPS,
    "unknown": 50 * KMH_TO_MPS,
}
"""Speed limits [m/s] by CommonRoad lanelet type where no MAX_SPEED sign applies (the most
restrictive of a lanelet's types wins; untyped lanelets use ``unknown``)."""

_OBSTACLE_TYPES: dict[str, ObjectType] = {
    "car": ObjectType.VEHICLE, "truck": ObjectType.VEHICLE, "bus": ObjectType.VEHICLE,
    "taxi": ObjectType.VEHICLE, "priorityVehicle": ObjectType.VEHICLE,
    "parkedVehicle": ObjectType.VEHICLE, "motorcycle": ObjectType.VEHICLE,
    "train": ObjectType.VEHICLE, "bicycle": ObjectType.BICYCLE,
    "pedestrian": ObjectType.PEDESTRIAN, "constructionZone": ObjectType.CZONE_SIGN,
    "roadBoundary": ObjectType.BARRIER, "building": ObjectType.BARRIER,
    "pillar": ObjectType.BARRIER, "medianStrip": ObjectType.BARRIER,
}
_LIGHT_STATES = {"red": TrafficLightStatus.RED, "redYellow": TrafficLightStatus.RED,
                 "yellow": TrafficLightStatus.YELLOW, "green": TrafficLightStatus.GREEN}
_NOT_ROAD = {"sidewalk", "crosswalk", "busStop", "border", "parking"}


@dataclass(frozen=True, slots=True)
class CommonRoadConfig:
    """How CommonRoad files become scenarios.

    Attributes:
        duration_s: Longest scenario [s] (shorter when the obstacles / goal end earlier).
        min_duration_s: Shortest scenario [s].
        history_samples: Samples before iteration 0 (the synthetic expert's extrapolation).
        lane_graph: Lane-graph builder thresholds.
        vehicle: Ego vehicle.
        speed_limit_defaults_mps: Speed limit by lanelet type where no sign applies.
    """

    duration_s: float = 15.0
    min_duration_s: float = 3.0
    history_samples: int = NUM_HISTORY_SAMPLES
    lane_graph: LaneGraphConfig = DEFAULT_LANE_GRAPH
    vehicle: VehicleParameters = PACIFICA
    speed_limit_defaults_mps: Mapping[str, float] = field(
        default_factory=lambda: dict(SPEED_LIMIT_DEFAULTS_MPS)
    )

    def __post_init__(self) -> None:
        if not 0 < self.min_duration_s <= self.duration_s:
            raise ValueError("CommonRoadConfig: need 0 < min_duration_s <= duration_s")
        if self.history_samples < 0:
            raise ValueError("CommonRoadConfig.history_samples must be >= 0")


DEFAULT_COMMONROAD = CommonRoadConfig()


def _require_commonroad() -> Any:
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise ImportError(
            "CommonRoad import needs commonroad-io: pip install 'llm-assist[commonroad]'"
        ) from None
    return CommonRoadFileReader


@contextlib.contextmanager
def _quiet_commonroad() -> Iterator[None]:
    """commonroad-io logs a warning per deprecated XML element; keep errors only."""
    logger = logging.getLogger("commonroad")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def read_commonroad(path: str | FsPath) -> tuple[Any, Any]:
    """``(scenario, planning_problem_set)`` of a ``.xml`` or ``.xml.gz`` file.

    Raises:
        ScenarioImportError: commonroad-io missing, or the file unreadable / malformed.
    """
    p = FsPath(path)
    try:
        reader = _require_commonroad()
    except ImportError as exc:
        raise ScenarioImportError(str(p), str(exc)) from None
    try:
        data = p.read_bytes()
        if data[:2] == b"\x1f\x8b":
            data = gzip.decompress(data)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise ScenarioImportError(str(p), f"cannot read file ({exc})") from None
    with tempfile.TemporaryDirectory() as tmp:
        xml = FsPath(tmp) / "scenario.xml"
        xml.write_bytes(data)
        try:
            with _quiet_commonroad():
                return tuple(reader(str(xml)).open())
        except Exception as exc:
            raise ScenarioImportError(str(p), f"not a readable CommonRoad scenario "
                                              f"({type(exc).__name__}: {exc})") from None


def import_commonroad_file(path: str | FsPath, config: CommonRoadConfig = DEFAULT_COMMONROAD
                           ) -> list[Scenario]:
    """Scenarios (one per planning problem) of one CommonRoad file.

    Raises:
        ScenarioImportError: naming the file and the problem.
    """
    scenario, problems = read_commonroad(path)
    try:
        return _convert(scenario, problems, config, FsPath(path).name)
    except (ValueError, KeyError, AttributeError, TypeError, IndexError) as exc:
        if isinstance(exc, ScenarioImportError):
            raise
        raise ScenarioImportError(str(path), f"cannot convert ({type(exc).__name__}: {exc})"
                                  ) from None


# ---------------------------------------------------------------------------------- lanelets
def _types(lanelet: Any) -> set[str]:
    return {str(getattr(t, "value", t)) for t in (lanelet.lanelet_type or ())}


def _sign_speed(network: Any, lanelet: Any) -> float | None:
    limits = []
    for sid in lanelet.traffic_signs or ():
        sign = network.find_traffic_sign_by_id(sid)
        for el in getattr(sign, "traffic_sign_elements", ()) if sign is not None else ():
            if str(el.traffic_sign_element_id).endswith("MAX_SPEED") and el.additional_values:
                try:
                    limits.append(float(el.additional_values[0]))
                except (TypeError, ValueError):
                    continue
    limits = [v for v in limits if np.isfinite(v) and v > 0]
    return min(limits) if limits else None


def _speed_limits(network: Any, lanelets: Sequence[Any], cfg: CommonRoadConfig
                  ) -> dict[int, float | None]:
    """Own sign, else the nearest signed predecessor's (BFS downstream), else the type default."""
    by_id = {ll.lanelet_id: ll for ll in lanelets}
    limit: dict[int, float | None] = {ll.lanelet_id: _sign_speed(network, ll) for ll in lanelets}
    queue = [i for i, v in limit.items() if v is not None]
    while queue:
        nxt = []
        for i in queue:
            for j in by_id[i].successor or ():
                if j in limit and limit[j] is None:
                    limit[j] = limit[i]
                    nxt.append(j)
        queue = nxt
    for i, v in limit.items():
        if v is None:
            known = [cfg.speed_limit_defaults_mps[t] for t in _types(by_id[i])
                     if t in cfg.speed_limit_defaults_mps]
            limit[i] = min(known) if known else cfg.speed_limit_defaults_mps.get("unknown")
    return limit


def _intersection_lanelets(network: Any) -> set[int]:
    out: set[int] = set()
    for ix in network.intersections or ():
        for inc in getattr(ix, "incomings", ()):
            for attr in ("outgoing_left", "outgoing_right", "outgoing_straight",
                         "successors_left", "successors_right", "successors_straight"):
                out |= {int(x) for x in (getattr(inc, attr, None) or ())}
    return out


def _source_lanes(scenario: Any, cfg: CommonRoadConfig) -> tuple[list[SourceLane], list[Area],
                                                                  dict[str, int]]:
    network = scenario.lanelet_network
    lanelets = list(network.lanelets)
    if not lanelets:
        raise ValueError("the lanelet network is empty")
    junction = _intersection_lanelets(network)
    limits = _speed_limits(network, lanelets, cfg)
    areas: list[Area] = []
    road = []
    for ll in lanelets:
        types = _types(ll)
        if types & _NOT_ROAD:
            poly = shapely.make_valid(ll.polygon.shapely_object)
            if isinstance(poly, shapely.Polygon) and poly.area > 0:
                layer = Layer.CROSSWALK if "crosswalk" in types else Layer.WALKWAY
                areas.append(Area(str(ll.lanelet_id), layer, poly))
            continue
        road.append(ll)
    road_ids = {ll.lanelet_id for ll in road}
    controlled: dict[str, int] = {}  # lanelet id -> traffic light id controlling it
    for ll in road:
        for tl_id in ll.traffic_lights or ():
            light = network.find_traffic_light_by_id(tl_id)
            if light is None or not getattr(light, "active", True):
                continue
            for succ in ll.successor or ():
                if succ in road_ids:
                    controlled.setdefault(str(succ), int(tl_id))
    lanes = []
    for ll in road:
        lid = str(ll.lanelet_id)
        types = _types(ll)
        hint = True if (ll.lanelet_id in junction or "intersection" in types) else None
        lanes.append(SourceLane(
            id=lid, centerline=np.asarray(ll.center_vertices, dtype=np.float64),
            successors=tuple(str(x) for x in ll.successor or () if x in road_ids),
            predecessors=tuple(str(x) for x in ll.predecessor or () if x in road_ids),
            left_boundary=np.asarray(ll.left_vertices, dtype=np.float64),
            right_boundary=np.asarray(ll.right_vertices, dtype=np.float64),
            speed_limit_mps=limits[ll.lanelet_id], is_connector=hint,
            traffic_light_s_m=0.0 if lid in controlled else None,
            kind="bike" if "bicycleLane" in types else "vehicle",
        ))
    return lanes, areas, controlled


# --------------------------------------------------------------------------------- obstacles
def _box_size(shape: Any) -> tuple[float, float]:
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius)
    geom = getattr(shape, "shapely_object", None)
    if geom is not None and not geom.is_empty:
        rect = np.asarray(shapely.minimum_rotated_rectangle(geom).exterior.coords)[:4]
        sides = np.hypot(*np.diff(rect[:3], axis=0).T)
        return float(max(sides.max(), 0.1)), float(max(sides.min(), 0.1))
    return 1.0, 1.0


def _state_rows(states: Sequence[Any], dt_src: float) -> FloatArray:
    """``(K, 5)`` rows t [s], x, y, heading (unwrapped), speed of CommonRoad states."""
    rows = []
    for st in states:
        pos = _position(getattr(st, "position", None))
        if pos is None:
            continue
        step = _value(getattr(st, "time_step", 0))
        heading = _value(getattr(st, "orientation", 0.0))
        speed = _value(getattr(st, "velocity", 0.0))
        rows.append((step * dt_src, pos[0], pos[1], heading, speed))
    arr = np.array(sorted(rows), dtype=np.float64).reshape(-1, 5)
    if len(arr):
        arr[:, 3] = np.unwrap(arr[:, 3])
    return arr


def _obstacle_position_center(ob: Any) -> tuple[float, float] | None:
    geom = getattr(ob.obstacle_shape, "shapely_object", None)
    if geom is None or geom.is_empty or hasattr(ob.obstacle_shape, "length"):
        return None
    c = geom.centroid
    return float(c.x), float(c.y)


def _tracks(scenario: Any, t_grid: FloatArray) -> Tracks:
    dt_src = float(scenario.dt)
    tokens, types, states, valid = [], [], [], []
    for ob, static in [(o, False) for o in scenario.dynamic_obstacles] + [
            (o, True) for o in scenario.static_obstacles]:
        length, width = _box_size(ob.obstacle_shape)
        traj = [ob.initial_state]
        if not static and getattr(ob, "prediction", None) is not None:
            traj += list(getattr(getattr(ob.prediction, "trajectory", None), "state_list", []))
        rows = _state_rows(traj, dt_src)
        if len(rows) == 0:
            continue
        st = np.zeros((len(t_grid), len(AgentIndex)))
        if static:
            ok = np.ones(len(t_grid), dtype=bool)
            picked = np.repeat(rows[:1], len(t_grid), axis=0)
            centre = _obstacle_position_center(ob)
            if centre is not None:  # polygons: their own centre (the state is the origin)
                picked[:, 1], picked[:, 2] = centre
            picked[:, 4] = 0.0
        else:
            ok = (t_grid >= rows[0, 0] - 1e-9) & (t_grid <= rows[-1, 0] + 1e-9)
            picked = np.column_stack([t_grid] + [np.interp(t_grid, rows[:, 0], rows[:, c])
                                                 for c in range(1, 5)])
        if not ok.any():
            continue
        st[:, AgentIndex.X], st[:, AgentIndex.Y] = picked[:, 1], picked[:, 2]
        st[:, AgentIndex.HEADING] = wrap_angle(picked[:, 3])
        st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH] = length, width
        st[:, AgentIndex.VELOCITY_X] = picked[:, 4] * np.cos(picked[:, 3])
        st[:, AgentIndex.VELOCITY_Y] = picked[:, 4] * np.sin(picked[:, 3])
        st[~ok] = 0.0
        name = str(getattr(ob.obstacle_type, "value", ob.obstacle_type))
        tokens.append(str(ob.obstacle_id))
        types.append(int(_OBSTACLE_TYPES.get(name, ObjectType.GENERIC_OBJECT)))
        states.append(st)
        valid.append(ok)
    if not tokens:
        return Tracks.empty(len(t_grid))
    return Tracks(tuple(tokens), np.asarray(types, np.int8), np.stack(states, axis=1),
                  np.stack(valid, axis=1))


# ------------------------------------------------------------------------------ ego and route
def _light_status(network: Any, graph: LaneGraph, controlled: Mapping[str, int],
                  t_grid: FloatArray, dt_src: float) -> TrafficLights:
    ids = tuple(sorted(graph.traffic_light_sources))
    status = np.full((len(t_grid), len(ids)), TrafficLightStatus.UNKNOWN, dtype=np.int8)
    steps = np.maximum(0, np.round(t_grid / dt_src)).astype(int)
    cache: dict[tuple[int, int], int] = {}
    for m, cid in enumerate(ids):
        light_id = controlled.get(graph.traffic_light_sources[cid])
        light = network.find_traffic_light_by_id(light_id) if light_id is not None else None
        if light is None:
            continue
        for k, step in enumerate(steps):
            key = (int(light_id), int(step))  # type: ignore[arg-type]
            if key not in cache:
                try:
                    state = light.get_state_at_time_step(int(step))
                    name = str(getattr(state, "value", state))
                    cache[key] = int(_LIGHT_STATES.get(name, TrafficLightStatus.UNKNOWN))
                except Exception:
                    cache[key] = int(TrafficLightStatus.UNKNOWN)
            status[k, m] = cache[key]
    return TrafficLights(ids, status)


def _convert(scenario: Any, problems: Any, cfg: CommonRoadConfig, source: str) -> list[Scenario]:
    lanes, areas, controlled = _source_lanes(scenario, cfg)
    sid = str(scenario.scenario_id)
    graph = build_lane_graph(sid, lanes, areas=areas, config=cfg.lane_graph)
    by_id = {lane.id: lane for lane in lanes}
    dt_src = float(scenario.dt)
    horizons = [dt_src * float(getattr(getattr(o, "prediction", None), "final_time_step", 0) or 0)
                for o in scenario.dynamic_obstacles]
    out = []
    plist = _problems(problems, scenario, lanes, cfg.history_samples * DT_S)
    for problem in plist:
        horizon = max([*horizons, problem.goal_time_s or 0.0])
        duration = float(np.clip(horizon, cfg.min_duration_s, cfg.duration_s))
        n_iter = max(2, round(duration / DT_S))
        t_grid = DT_S * np.arange(-cfg.history_samples, n_iter, dtype=np.float64)
        tracks = _tracks(scenario, t_grid)
        ego = _expert(problem, by_id, t_grid, cfg.vehicle, tracks)
        route = route_or_nearest(graph.map, ego[:, :2])
        if problem.goal_xy is not None:
            goal = np.array([*problem.goal_xy, problem.goal_heading
                             if problem.goal_heading is not None else ego[-1, 2]])
        else:
            goal = ego[-1, :3].copy()
        time_us = np.round((t_grid - t_grid[0]) * US_PER_S).astype(np.int64)
        token = sid if len(plist) == 1 else f"{sid}-pp{problem.key}"
        out.append(Scenario(
            token=token, scenario_type="unknown", log_name=f"commonroad/{sid}", map=graph.map,
            route_roadblock_ids=route, mission_goal=goal, time_us=time_us, ego_states=ego,
            tracks=tracks,
            traffic_lights=_light_status(scenario.lanelet_network, graph, controlled, t_grid,
                                         dt_src),
            num_history=cfg.history_samples, vehicle=cfg.vehicle,
            metadata={"source": "commonroad", "source_file": source, "scenario_id": sid,
                      "planning_problem": problem.real, "planning_problem_id": problem.key,
                      "expert": "synthetic: initial speed along the lanelet path to the goal, "
                                "IDM behind logged objects", "source_dt_s": dt_src},
        ))
    return out
