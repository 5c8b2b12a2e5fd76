"""Importer for ScenarioNet scenario descriptions (Waymo, nuScenes, nuPlan, Argoverse 2 exports).

A description is a pickled dict ``{id, version, length, tracks, dynamic_map_states, map_features,
metadata}`` (see ``ecosystem_notes.md``), loaded here with the restricted unpickler. Conversion:

* **Lanes** (``LANE_*`` features) go through ``lanegraph.build_lane_graph``. Waymo lanes carry
  entry / exit lanes and per-vertex widths; nuScenes lanes carry a polygon, nuScenes lane
  connectors only a polyline, and neither has connectivity, which is inferred from end points
  (``infer_connectivity``). nuScenes' lane / connector split is kept (a feature without a polygon
  is a connector); Waymo lanes are split into lanes and connectors by geometry.
* **Speed limits**: ``speed_limit_kmh`` where positive, else ``SPEED_LIMIT_DEFAULTS_MPS`` by lane
  type (documented table, overridable in ``ScenarioNetConfig``).
* **Traffic lights**: each ``dynamic_map_states`` entry controls one lane; the connectors built
  from that lane (from its stop point on) get its per-step state.
* **Areas**: ``CROSSWALK`` -> crosswalks, ``DRIVEWAY`` -> generic drivable areas, ``STOP_SIGN``
  -> stop lines across the lanes it lists.
* **Ego**: ``metadata.sdc_id`` is the logged expert. Waymo logs its box centre, which is moved
  to the rear axle of ``ScenarioNetConfig.vehicle``; nuScenes logs the rear axle itself (see
  ``ScenarioNetConfig.ego_at_center``). Velocities, accelerations, yaw rate and steering are
  derived from the poses (``kinematics``).
* **Route**: roadblocks the logged ego drove (nuPlan's ``get_roadblock_ids_from_trajectory``)
  over the whole log; the mission goal is the last logged rear-axle pose.
* **Windows**: ``windows.plan_windows`` (15 s by default, or what the log has; Waymo: 9.1 s
  gives 20 history samples + 71 iterations).
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.core.units import KMH_TO_MPS, MPH_TO_MPS, US_PER_S
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.scenarios.importers.drivable import (
    DEFAULT_DRIVABLE,
    DrivableConfig,
    complete_drivable_area,
    expert_corner_fraction,
)
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.kinematics import (
    DEFAULT_EGO_KINEMATICS,
    EgoKinematicsConfig,
    ego_states_from_poses,
    vehicle_from_logged_box,
)
from llm_assist.scenarios.importers.lanegraph import build_lane_graph, infer_connectivity
from llm_assist.scenarios.importers.lanesource import (
    DEFAULT_LANE_GRAPH,
    LaneGraphConfig,
    SourceLane,
)
from llm_assist.scenarios.importers.pickle_safe import (
    PickleSizeError,
    UnsafePickleError,
    safe_load_file,
)
from llm_assist.scenarios.importers.route import route_or_nearest
from llm_assist.scenarios.importers.tags import with_log_tags
from llm_assist.scenarios.importers.windows import DEFAULT_WINDOW, WindowConfig, plan_windows
from llm_assist.world.map import Area, Layer
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights

FloatArray = npt.NDArray[np.float64]

SPEED_LIMIT_DEFAULTS_MPS: dict[str, float] = {
    "LANE_FREEWAY": 65 * MPH_TO_MPS,  # 29.1 m/s, a common US freeway limit
    "LANE_SURFACE_STREET": 50 * KMH_TO_MPS,  # 13.9 m/s, the usual urban default
    "LANE_BIKE_LANE": 25 * KMH_TO_MPS,  # 6.9 m/s
    "LANE_UNKNOWN": 50 * KMH_TO_MPS,
}
"""Speed limits [m/s] by ScenarioNet lane type where the source has none (nuScenes never has one;
Waymo reports 0 for some lanes)."""

_OBJECT_TYPES: dict[str, ObjectType] = {
    "VEHICLE": ObjectType.VEHICLE,
    "PEDESTRIAN": ObjectType.PEDESTRIAN,
    "CYCLIST": ObjectType.BICYCLE,
    "BICYCLE": ObjectType.BICYCLE,
    "TRAFFIC_CONE": ObjectType.TRAFFIC_CONE,
    "TRAFFIC_BARRIER": ObjectType.BARRIER,
    "BARRIER": ObjectType.BARRIER,
}

_REAR_AXLE_DATASETS = frozenset({"nuscenes"})
"""Datasets whose logged ego position is the rear axle rather than the box centre."""

_LIGHT_STATES: dict[str, TrafficLightStatus] = {
    # Waymo lane states (as ScenarioNet stores them) ...
    "LANE_STATE_STOP": TrafficLightStatus.RED,
    "LANE_STATE_ARROW_STOP": TrafficLightStatus.RED,
    "LANE_STATE_FLASHING_STOP": TrafficLightStatus.RED,
    "LANE_STATE_CAUTION": TrafficLightStatus.YELLOW,
    "LANE_STATE_ARROW_CAUTION": TrafficLightStatus.YELLOW,
    "LANE_STATE_FLASHING_CAUTION": TrafficLightStatus.YELLOW,
    "LANE_STATE_GO": TrafficLightStatus.GREEN,
    "LANE_STATE_ARROW_GO": TrafficLightStatus.GREEN,
    # ... and MetaDrive's unified names.
    "TRAFFIC_LIGHT_RED": TrafficLightStatus.RED,
    "TRAFFIC_LIGHT_YELLOW": TrafficLightStatus.YELLOW,
    "TRAFFIC_LIGHT_GREEN": TrafficLightStatus.GREEN,
    "LIGHT_RED": TrafficLightStatus.RED,
    "LIGHT_YELLOW": TrafficLightStatus.YELLOW,
    "LIGHT_GREEN": TrafficLightStatus.GREEN,
}


@dataclass(frozen=True, slots=True)
class ScenarioNetConfig:
    """How ScenarioNet descriptions become scenarios.

    Attributes:
        window: Scenario length, history and windowing.
        lane_graph: Lane-graph builder thresholds.
        kinematics: Derivative estimation for the expert ego states.
        vehicle: Ego vehicle of the scenarios (the logged centre is moved to its rear axle);
            None: the logged ego box with the Pacifica's proportions
            (``kinematics.vehicle_from_logged_box``), as nuPlan's ego is the logging vehicle.
        drivable: How the drivable area is completed from the source (``drivable``).
        speed_limit_defaults_mps: Speed limit by lane type where the source has none.
        ego_at_center: The logged ego position is the box centre (then moved to the rear
            axle) or already the rear axle; None decides by dataset: nuScenes logs the rear axle
            (its ego poses are rear-axle poses; the logged track's lateral velocity in turns
            confirms it), the other datasets the box centre.
        derive_types: Type the scenarios by the nuPlan tags their log shows (``tags``);
            False: ``unknown``.
    """

    window: WindowConfig = DEFAULT_WINDOW
    lane_graph: LaneGraphConfig = DEFAULT_LANE_GRAPH
    kinematics: EgoKinematicsConfig = DEFAULT_EGO_KINEMATICS
    vehicle: VehicleParameters | None = None
    drivable: DrivableConfig = DEFAULT_DRIVABLE
    speed_limit_defaults_mps: Mapping[str, float] = field(
        default_factory=lambda: dict(SPEED_LIMIT_DEFAULTS_MPS)
    )
    ego_at_center: bool | None = None
    derive_types: bool = True


DEFAULT_SCENARIONET = ScenarioNetConfig()


# --------------------------------------------------------------------------------- field access
class _Bad(Exception):
    """Internal: a malformed field (turned into ScenarioImportError with the file name)."""


def _get(d: Any, key: str, where: str) -> Any:
    if not isinstance(d, Mapping):
        raise _Bad(f"{where}: expected a dict, got {type(d).__name__}")
    if key not in d:
        raise _Bad(f"{where}: missing key {key!r}")
    return d[key]


def _array(v: Any, where: str, *, ndim: int | None = None, dtype: Any = np.float64) -> np.ndarray:
    try:
        arr = np.asarray(v, dtype=dtype)
    except (TypeError, ValueError):
        raise _Bad(f"{where}: not a numeric array") from None
    if ndim is not None and arr.ndim != ndim:
        raise _Bad(f"{where}: expected {ndim} dimensions, got shape {arr.shape}")
    return arr


def _ids(v: Any) -> tuple[str, ...]:
    if v is None:
        return ()
    if isinstance(v, str | int | np.integer):
        return (str(v),)
    try:
        return tuple(str(x) for x in v)
    except TypeError:
        return ()


# ------------------------------------------------------------------------------------ loading
def load_description(path: str | FsPath) -> dict[str, Any]:
    """Read one ScenarioNet ``.pkl`` / ``.pkl.gz`` with the restricted unpickler.

    Raises:
        ScenarioImportError: unreadable, unsafe or not a scenario description.
    """
    p = FsPath(path)
    try:
        data = safe_load_file(p)
    except UnsafePickleError as exc:
        raise ScenarioImportError(str(p), f"unsafe pickle: {exc.module}.{exc.name} is not allowed"
                                  ) from None
    except PickleSizeError as exc:
        raise ScenarioImportError(str(p), f"pickle too large: {exc.what} needs {exc.requested}, "
                                          f"over PickleLimits.{exc.limit} = {exc.allowed}"
                                  ) from None
    except (pickle.UnpicklingError, EOFError, OSError, ValueError, TypeError, AttributeError,
            IndexError, MemoryError, OverflowError, RecursionError) as exc:
        raise ScenarioImportError(str(p), f"not a readable pickle ({type(exc).__name__}: {exc})"
                                  ) from None
    if not isinstance(data, dict):
        raise ScenarioImportError(str(p), f"expected a dict, got {type(data).__name__}")
    missing = [k for k in ("tracks", "map_features", "metadata") if k not in data]
    if missing:
        raise ScenarioImportError(str(p), f"not a ScenarioNet scenario description "
                                          f"(missing {', '.join(missing)})")
    return data


def import_scenarionet_file(
    path: str | FsPath, config: ScenarioNetConfig = DEFAULT_SCENARIONET
) -> list[Scenario]:
    """Scenarios (one per window) from one ScenarioNet file.

    Raises:
        ScenarioImportError: naming the file and what is wrong.
    """
    data = load_description(path)
    return scenarios_from_description(data, config, source=str(path))


def scenarios_from_description(
    data: Mapping[str, Any], config: ScenarioNetConfig = DEFAULT_SCENARIONET, *,
    source: str = "<memory>",
) -> list[Scenario]:
    """Scenarios from an already loaded description dict.

    Raises:
        ScenarioImportError: a malformed description or a log too short for one window.
    """
    try:
        return _convert(data, config, source)
    except _Bad as exc:
        raise ScenarioImportError(source, str(exc)) from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        if isinstance(exc, ScenarioImportError):
            raise
        raise ScenarioImportError(source, f"malformed description ({type(exc).__name__}: {exc})"
                                  ) from None


# --------------------------------------------------------------------------------- conversion
def _time_axis(meta: Mapping[str, Any], n: int) -> FloatArray:
    """Sample times [s] from 0. Logged times within a quarter step of the nominal grid (Waymo's
    0.09998 s jitter) are snapped to it, so that fixed-horizon planners see whole steps."""
    rate = meta.get("sample_rate")
    dt = float(rate) if isinstance(rate, int | float) and 0 < float(rate) < 10 else 0.1
    grid = np.arange(n, dtype=np.float64) * dt
    ts = meta.get("ts")
    if ts is not None:
        t = np.asarray(ts, dtype=np.float64).reshape(-1)
        if len(t) == n and np.all(np.isfinite(t)) and np.all(np.diff(t) > 0):
            t = t - t[0]
            return grid if np.max(np.abs(t - grid)) < dt / 4 else t
    return grid


def _speed_limit(feat: Mapping[str, Any], ftype: str, cfg: ScenarioNetConfig) -> float | None:
    for key, scale in (("speed_limit_kmh", KMH_TO_MPS), ("speed_limit_mph", MPH_TO_MPS),
                       ("speed_limit_mps", 1.0)):
        v = feat.get(key)
        if isinstance(v, int | float | np.number) and np.isfinite(v) and v > 0:
            return float(v) * scale
    default = cfg.speed_limit_defaults_mps.get(ftype, cfg.speed_limit_defaults_mps.get(
        "LANE_UNKNOWN"))
    return None if default is None else float(default)


def _polygon(v: Any) -> shapely.Polygon | None:
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[1] < 2 or len(arr) < 3 or not np.all(np.isfinite(arr[:, :2])):
        return None
    geom = shapely.make_valid(shapely.Polygon(arr[:, :2]))
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, shapely.Polygon)]
    parts = [g for g in parts if g.area > 1e-6]
    return max(parts, key=lambda g: g.area) if parts else None


def _source_lanes(data: Mapping[str, Any], cfg: ScenarioNetConfig) -> list[SourceLane]:
    features = _get(data, "map_features", "description")
    if not isinstance(features, Mapping):
        raise _Bad("map_features: expected a dict")
    meta = data.get("metadata", {})
    dataset = str(meta.get("dataset", "")).lower() if isinstance(meta, Mapping) else ""
    lights: dict[str, Any] = {}  # controlled lane id -> stop point (or None)
    for st in (data.get("dynamic_map_states") or {}).values():
        if isinstance(st, Mapping) and str(st.get("type", "TRAFFIC_LIGHT")) == "TRAFFIC_LIGHT":
            for lane_id in _ids(st.get("lane")):
                lights[lane_id] = st.get("stop_point")

    raw: list[tuple[str, Mapping[str, Any], str]] = []
    for fid, feat in features.items():
        if isinstance(feat, Mapping) and str(feat.get("type", "")).startswith("LANE"):
            raw.append((str(fid), feat, str(feat["type"])))
    if not raw:
        raise _Bad("map_features: no lanes (LANE_* features)")
    has_edges = any(_ids(f.get("entry_lanes")) or _ids(f.get("exit_lanes")) for _, f, _ in raw)
    with_polygon = sum(1 for _, f, _ in raw if _polygon(f.get("polygon")) is not None)
    # nuScenes keeps lanes (with polygons) apart from lane connectors (without).
    hint_connectors = not has_edges and (dataset == "nuscenes" or 0 < with_polygon < len(raw))

    lanes: list[SourceLane] = []
    for fid, feat, ftype in raw:
        xy = _array(_get(feat, "polyline", f"map_features[{fid}]"), f"map_features[{fid}].polyline")
        if xy.ndim != 2 or xy.shape[-1] < 2:
            continue
        xy = xy[:, :2]
        poly = _polygon(feat.get("polygon"))
        width = feat.get("width")
        half = None
        if width is not None:
            w = np.asarray(width, dtype=np.float64)
            if w.shape == (len(xy), 2):
                half = w
        stop_s = None
        if fid in lights and len(xy) >= 2:
            stop_s = 0.0  # without a usable stop point the light controls the whole lane
            try:
                sp = np.asarray(lights[fid], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                sp = np.zeros(0)
            if len(sp) >= 2 and np.all(np.isfinite(sp[:2])):
                stop_s = float(Path(xy).project(sp[:2]))
        lanes.append(SourceLane(
            id=fid, centerline=xy,
            successors=_ids(feat.get("exit_lanes")), predecessors=_ids(feat.get("entry_lanes")),
            polygon=poly, half_width_m=half, speed_limit_mps=_speed_limit(feat, ftype, cfg),
            is_connector=(poly is None) if hint_connectors else None,
            traffic_light_s_m=stop_s, kind="bike" if "BIKE" in ftype else "vehicle",
        ))
    if not has_edges:
        lanes = infer_connectivity(lanes, cfg.lane_graph)
    return lanes


def _areas(data: Mapping[str, Any], lanes: Sequence[SourceLane], cfg: ScenarioNetConfig
           ) -> list[Area]:
    features = data["map_features"]
    by_id = {lane.id: lane for lane in lanes}
    out: list[Area] = []
    for fid, feat in features.items():
        if not isinstance(feat, Mapping):
            continue
        ftype = str(feat.get("type", ""))
        if ftype in ("CROSSWALK", "DRIVEWAY"):
            poly = _polygon(feat.get("polygon", feat.get("polyline")))
            if poly is not None:
                layer = Layer.CROSSWALK if ftype == "CROSSWALK" else Layer.GENERIC_DRIVABLE_AREA
                out.append(Area(str(fid), layer, poly))
        elif ftype == "STOP_SIGN":
            pos = np.asarray(feat.get("position", [np.nan, np.nan]), dtype=np.float64).reshape(-1)
            if len(pos) < 2 or not np.all(np.isfinite(pos[:2])):
                continue
            for lane_id in _ids(feat.get("lane")):
                lane = by_id.get(lane_id)
                if lane is None or len(lane.centerline) < 2:
                    continue
                path = Path(np.asarray(lane.centerline, dtype=np.float64)[:, :2])
                if path.length < 0.6:
                    continue
                s = float(np.clip(path.project(pos[:2]), 0.25, path.length - 0.25))
                sub = path.substring(s - 0.25, s + 0.25)
                half = cfg.lane_graph.default_lane_width_m / 2
                poly = shapely.buffer(sub.linestring, half, cap_style="flat")
                if isinstance(poly, shapely.Polygon) and poly.area > 0:
                    out.append(Area(f"stop-{fid}-{lane_id}", Layer.STOP_LINE, poly, "STOP_SIGN"))
    return out


def _object_type(track: Mapping[str, Any]) -> ObjectType:
    t = str(track.get("type", "")).upper()
    if t in _OBJECT_TYPES:
        return _OBJECT_TYPES[t]
    return ObjectType.GENERIC_OBJECT


def _track_arrays(track: Mapping[str, Any], n: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``(T, 7)`` states (``AgentIndex``) and ``(T,)`` validity of one ScenarioNet track."""
    st = _get(track, "state", where)
    pos = _array(_get(st, "position", f"{where}.state"), f"{where}.state.position")
    if pos.ndim != 2 or pos.shape[0] != n or pos.shape[1] < 2:
        raise _Bad(f"{where}.state.position: expected shape ({n}, 2|3), got {pos.shape}")
    heading = _array(_get(st, "heading", f"{where}.state"), f"{where}.state.heading").reshape(-1)
    vel = _array(st.get("velocity", np.zeros((n, 2))), f"{where}.state.velocity")
    valid = _array(_get(st, "valid", f"{where}.state"), f"{where}.state.valid").reshape(-1) > 0
    length = _array(st.get("length", np.ones(n)), f"{where}.state.length").reshape(-1)
    width = _array(st.get("width", np.ones(n)), f"{where}.state.width").reshape(-1)
    if length.size == 1:
        length = np.full(n, float(length[0]))
    if width.size == 1:
        width = np.full(n, float(width[0]))
    for name, arr in (("heading", heading), ("valid", valid), ("length", length),
                      ("width", width)):
        if len(arr) != n:
            raise _Bad(f"{where}.state.{name}: expected {n} values, got {len(arr)}")
    if vel.shape != (n, 2):
        vel = np.zeros((n, 2))
    states = np.zeros((n, len(AgentIndex)))
    states[:, AgentIndex.X] = pos[:, 0]
    states[:, AgentIndex.Y] = pos[:, 1]
    states[:, AgentIndex.HEADING] = wrap_angle(heading)
    states[:, AgentIndex.LENGTH] = length
    states[:, AgentIndex.WIDTH] = width
    states[:, AgentIndex.VELOCITY_X] = vel[:, 0]
    states[:, AgentIndex.VELOCITY_Y] = vel[:, 1]
    bad_vel = ~np.all(np.isfinite(states[:, AgentIndex.VELOCITY_X:]), axis=1)
    states[bad_vel, AgentIndex.VELOCITY_X:] = 0.0
    valid &= np.all(np.isfinite(states), axis=1) & (length > 0) & (width > 0)
    states[~valid] = 0.0
    return states, valid


def _ego_log(data: Mapping[str, Any], n: int
             ) -> tuple[str, FloatArray, FloatArray, tuple[float, float]]:
    """Ego track key, ``(T, 2)`` positions, ``(T,)`` headings and the median logged box
    ``(length, width)``; gaps are interpolated."""
    meta = data["metadata"]
    sdc = str(_get(meta, "sdc_id", "metadata"))
    tracks = data["tracks"]
    if not isinstance(tracks, Mapping):
        raise _Bad("tracks: expected a dict")
    key = sdc if sdc in tracks else next((k for k in tracks if str(k) == sdc), None)
    if key is None:
        raise _Bad(f"metadata.sdc_id {sdc!r} is not among the tracks")
    states, valid = _track_arrays(tracks[key], n, f"tracks[{sdc}]")
    if valid.sum() < 2:
        raise _Bad(f"tracks[{sdc}]: the ego has fewer than 2 valid samples")
    if not valid.all():  # gaps: interpolate the pose linearly over the valid samples
        idx = np.arange(n)
        for col in (AgentIndex.X, AgentIndex.Y):
            states[:, col] = np.interp(idx, idx[valid], states[valid, col])
        h = np.unwrap(states[valid, AgentIndex.HEADING])
        states[:, AgentIndex.HEADING] = np.interp(idx, idx[valid], h)
    box = (float(np.median(states[valid, AgentIndex.LENGTH])),
           float(np.median(states[valid, AgentIndex.WIDTH])))
    return str(key), states[:, :2], states[:, AgentIndex.HEADING], box


def _log_length(data: Mapping[str, Any]) -> int:
    tracks = data["tracks"]
    meta = data["metadata"]
    sdc = str(meta.get("sdc_id")) if isinstance(meta, Mapping) else None
    for key in (sdc, *list(tracks)[:1]):
        if key is not None and key in tracks:
            pos = np.asarray(tracks[key]["state"]["position"])
            return int(pos.shape[0])
    raise _Bad("tracks: empty")


def _light_status(states: Any, n: int) -> np.ndarray:
    out = np.full(n, TrafficLightStatus.UNKNOWN, dtype=np.int8)
    if not isinstance(states, Sequence | np.ndarray):
        return out
    for k, v in enumerate(list(states)[:n]):
        out[k] = _LIGHT_STATES.get(str(v).upper(), TrafficLightStatus.UNKNOWN)
    return out


def _convert(data: Mapping[str, Any], cfg: ScenarioNetConfig, source: str) -> list[Scenario]:
    meta = _get(data, "metadata", "description")
    if not isinstance(meta, Mapping):
        raise _Bad("metadata: expected a dict")
    n = _log_length(data)
    time_s = _time_axis(meta, n)
    dt_s = float(np.median(np.diff(time_s))) if n > 1 else 0.1
    windows = plan_windows(n, cfg.window, dt_s)
    if not windows:
        raise _Bad(f"log too short ({n} samples) for a scenario of "
                   f">= {cfg.window.min_iterations} iterations")
    scenario_id = str(meta.get("scenario_id", data.get("id", FsPath(source).name)))
    dataset = str(meta.get("dataset", "unknown"))

    lanes = _source_lanes(data, cfg)
    try:
        graph = build_lane_graph(f"{dataset}-{scenario_id}", lanes, areas=_areas(data, lanes, cfg),
                                 config=cfg.lane_graph)
    except ValueError as exc:
        raise _Bad(f"map: {exc}") from None

    scn_map = complete_drivable_area(
        graph.map, _polylines(data, cfg.drivable.types_for(dataset)), cfg.drivable,
        edges=_polylines(data, cfg.drivable.edge_types))
    ego_key, ego_xy, ego_h, ego_box = _ego_log(data, n)
    vehicle = cfg.vehicle or vehicle_from_logged_box(*ego_box, name=f"{dataset}-ego")
    at_center = cfg.ego_at_center if cfg.ego_at_center is not None else (
        dataset.lower() not in _REAR_AXLE_DATASETS)
    ego = ego_states_from_poses(time_s, ego_xy, ego_h, vehicle, at_center=at_center,
                                config=cfg.kinematics)
    route = route_or_nearest(scn_map, ego[:, :2])
    goal = ego[-1, :3].copy()

    tokens, types, states, valid = [], [], [], []
    for key, track in data["tracks"].items():
        if str(key) == ego_key or not isinstance(track, Mapping):
            continue
        st, va = _track_arrays(track, n, f"tracks[{key}]")
        if va.any():
            tokens.append(str(key))
            types.append(int(_object_type(track)))
            states.append(st)
            valid.append(va)
    all_states = np.stack(states, axis=1) if states else np.zeros((n, 0, len(AgentIndex)))
    all_valid = np.stack(valid, axis=1) if valid else np.zeros((n, 0), bool)
    type_arr = np.asarray(types, dtype=np.int8)

    light_ids = tuple(sorted(graph.traffic_light_sources))
    dyn = data.get("dynamic_map_states") or {}
    per_lane: dict[str, np.ndarray] = {}
    for st in dyn.values() if isinstance(dyn, Mapping) else ():
        if isinstance(st, Mapping):
            obj = st.get("state", {})
            status = _light_status(obj.get("object_state") if isinstance(obj, Mapping) else None, n)
            for lane_id in _ids(st.get("lane")):
                per_lane[lane_id] = status
    light_status = np.full((n, len(light_ids)), TrafficLightStatus.UNKNOWN, dtype=np.int8)
    for m, cid in enumerate(light_ids):
        src = graph.traffic_light_sources[cid]
        if src in per_lane:
            light_status[:, m] = per_lane[src]

    time_us = np.round(time_s * US_PER_S).astype(np.int64)
    out = []
    for k, w in enumerate(windows):
        sl = slice(w.start, w.stop)
        keep = np.asarray(all_valid[sl].any(axis=0), dtype=bool)
        tracks = Tracks(
            tuple(t for t, kk in zip(tokens, keep.tolist(), strict=True) if kk), type_arr[keep],
            all_states[sl][:, keep].copy(), all_valid[sl][:, keep].copy(),
        )
        token = scenario_id if len(windows) == 1 else f"{scenario_id}-w{k}"
        scenario = Scenario(
            token=token,
            scenario_type="unknown",
            log_name=f"{dataset}/{scenario_id}",
            map=scn_map,
            route_roadblock_ids=route,
            mission_goal=goal,
            time_us=time_us[sl].copy(),
            ego_states=ego[sl].copy(),
            tracks=tracks,
            traffic_lights=TrafficLights(light_ids, light_status[sl].copy()),
            num_history=w.num_history,
            vehicle=vehicle,
            metadata={
                "source": "scenarionet",
                "dataset": dataset,
                "scenario_id": scenario_id,
                "source_file": FsPath(source).name,
                "window_start_index": w.start,
                "num_source_lanes": len(lanes),
                "dropped_source_lanes": len(graph.dropped),
                "ego_logged_at": "box_centre" if at_center else "rear_axle",
            },
        )
        scenario = replace(scenario, metadata={
            **scenario.metadata, "expert_corners_in_drivable_area": expert_corner_fraction(scenario)})
        out.append(with_log_tags(scenario) if cfg.derive_types else scenario)
    return out


def _polylines(data: Mapping[str, Any], types: Sequence[str]) -> list[FloatArray]:
    """``(N, 2)`` polylines of the map features of the given types."""
    wanted = set(types)
    rings = []
    for feat in data["map_features"].values():
        if isinstance(feat, Mapping) and str(feat.get("type", "")) in wanted:
            try:
                xy = np.asarray(feat.get("polyline"), dtype=np.float64)
            except (TypeError, ValueError):
                continue
            if xy.ndim == 2 and xy.shape[1] >= 2 and np.all(np.isfinite(xy[:, :2])):
                rings.append(xy[:, :2])
    return rings
