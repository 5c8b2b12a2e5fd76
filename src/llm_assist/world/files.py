"""The scenario file format ``llm-assist-scenario`` (version 1), one file per scenario.

A scenario file (``*.scn.npz``) is a zip archive holding

* ``scenario.json``: identity, route, mission goal, vehicle, metadata, track tokens and types,
  traffic-light connector ids, and the map (see ``world.serialize``);
* ``time_us.npy`` ``(T,)`` int64, ``ego_states.npy`` ``(T, 11)`` float64 (``EgoIndex``),
  ``track_states.npy`` ``(T, N, 7)`` float64 (``AgentIndex``), ``track_valid.npy`` ``(T, N)``
  bool, ``traffic_light_status.npy`` ``(T, M)`` int8 (``TrafficLightStatus``).

``numpy.load`` opens it directly. Files are written deterministically (fixed zip timestamps,
canonical JSON), so the same scenario gives byte-identical files. Loading validates everything
and raises ``ScenarioFileError`` naming the file and the field.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.jsonio import dumps
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.world.bounds import (
    AGENT_STATE_BOUNDS,
    EGO_STATE_BOUNDS,
    VEHICLE_DIMENSION_RANGE_M,
    first_out_of_range,
)
from llm_assist.world.container import npy_bytes, pack, read_array, write_atomic
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from llm_assist.world.serialize import (
    FieldError,
    as_float,
    as_str,
    as_str_list,
    map_from_dict,
    map_to_dict,
    req,
)

FORMAT_NAME = "llm-assist-scenario"
FORMAT_VERSION = 1
SUFFIX = ".scn.npz"

_ARRAYS: dict[str, tuple[type, int]] = {
    "time_us": (np.int64, 1),
    "ego_states": (np.float64, 2),
    "track_states": (np.float64, 3),
    "track_valid": (np.bool_, 2),
    "traffic_light_status": (np.int8, 2),
}


class ScenarioFileError(ValueError):
    """A scenario file that cannot be loaded; names the file and the offending field."""

    def __init__(self, path: str, field: str, message: str) -> None:
        super().__init__(f"{path}: {field}: {message}")
        self.path = path
        self.field = field
        self.message = message


class DuplicateTokenError(ScenarioFileError):
    """A scenario file whose token another file of the same folder already has (outputs are
    named by token: running both would overwrite one result with the other)."""


# ------------------------------------------------------------------------------------- writing
def scenario_to_header(s: Scenario) -> dict[str, Any]:
    """The JSON part of a scenario file."""
    v = s.vehicle
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "token": s.token,
        "scenario_type": s.scenario_type,
        "log_name": s.log_name,
        "num_history": s.num_history,
        "route_roadblock_ids": list(s.route_roadblock_ids),
        "mission_goal": [float(x) for x in s.mission_goal],
        "vehicle": {
            "name": v.name,
            "width_m": v.width_m,
            "front_length_m": v.front_length_m,
            "rear_length_m": v.rear_length_m,
            "wheel_base_m": v.wheel_base_m,
            "cog_position_from_rear_axle_m": v.cog_position_from_rear_axle_m,
            "height_m": v.height_m,
        },
        "metadata": dict(s.metadata),
        "tracks": {
            "tokens": list(s.tracks.tokens),
            "types": [ObjectType(int(t)).name.lower() for t in s.tracks.types],
        },
        "traffic_lights": {"connector_ids": list(s.traffic_lights.connector_ids)},
        "map": map_to_dict(s.map),
    }


def _scenario_arrays(s: Scenario) -> dict[str, np.ndarray]:
    states = np.where(s.tracks.valid[..., None], s.tracks.states, 0.0)  # canonical: 0 if invalid
    return {
        "time_us": np.ascontiguousarray(s.time_us, np.int64),
        "ego_states": np.ascontiguousarray(s.ego_states, np.float64),
        "track_states": np.ascontiguousarray(states, np.float64),
        "track_valid": np.ascontiguousarray(s.tracks.valid, np.bool_),
        "traffic_light_status": np.ascontiguousarray(s.traffic_lights.status, np.int8),
    }


def scenario_to_bytes(s: Scenario) -> bytes:
    """Serialise a scenario to the bytes of a scenario file (deterministic)."""
    header = dumps(scenario_to_header(s), compact=True)
    members = {"scenario.json": header.encode()}
    members.update({f"{name}.npy": npy_bytes(arr) for name, arr in _scenario_arrays(s).items()})
    return pack(members)


def save_scenario(s: Scenario, path: str | FsPath) -> FsPath:
    """Write a scenario file (atomically: a partial file never replaces a good one)."""
    p = FsPath(path)
    if p.is_dir():
        p = p / f"{s.token}{SUFFIX}"
    return write_atomic(p, scenario_to_bytes(s))


# ------------------------------------------------------------------------------------- reading
_VEHICLE_FIELDS = ("width_m", "front_length_m", "rear_length_m", "wheel_base_m",
                   "cog_position_from_rear_axle_m", "height_m")


def _vehicle(vd: Any) -> VehicleParameters:
    lo, hi = VEHICLE_DIMENSION_RANGE_M
    values: dict[str, float] = {}
    for k in _VEHICLE_FIELDS:
        v = as_float(req(vd, k, "vehicle"), f"vehicle.{k}")
        assert v is not None
        if not lo < v <= hi:
            raise FieldError(f"vehicle.{k}", f"{v:g} m outside ({lo:g}, {hi:g}]")
        values[k] = v
    try:
        return VehicleParameters(**values, name=as_str(vd.get("name", "vehicle"), "vehicle.name"))
    except ValueError as exc:
        raise FieldError("vehicle", str(exc)) from None


def _check_states(values: np.ndarray, bounds: Mapping[Any, tuple[float, float]], name: str,
                  index: type[IntEnum]) -> None:
    """Raise ``FieldError("<name>[<row...>, <COLUMN>]")`` for the first value out of range."""
    bad = first_out_of_range(values, bounds)
    if bad is not None:
        rows, col, value, (lo, hi) = bad
        where = ", ".join([*(str(r) for r in rows), index(col).name])
        raise FieldError(f"{name}[{where}]", f"{value:g} outside [{lo:g}, {hi:g}]")


def scenario_from_header(header: Any, arrays: dict[str, np.ndarray]) -> Scenario:
    """Build a scenario from a parsed header and its arrays; raises ``FieldError``."""
    fmt = req(header, "format", "")
    if fmt != FORMAT_NAME:
        raise FieldError("format", f"expected {FORMAT_NAME!r}, got {fmt!r}")
    version = req(header, "version", "")
    if version != FORMAT_VERSION:
        raise FieldError("version", f"unsupported version {version!r} (this reader: {FORMAT_VERSION})")
    token = as_str(req(header, "token", ""), "token")
    num_history = req(header, "num_history", "")
    if isinstance(num_history, bool) or not isinstance(num_history, int) or num_history < 0:
        raise FieldError("num_history", "expected a non-negative integer")
    vehicle = _vehicle(req(header, "vehicle", ""))
    goal = req(header, "mission_goal", "")
    if not isinstance(goal, list) or len(goal) != 3:
        raise FieldError("mission_goal", "expected [x, y, heading]")
    mission_goal = np.array([as_float(g, f"mission_goal[{i}]") for i, g in enumerate(goal)])
    _check_states(mission_goal[None, :], {k: EGO_STATE_BOUNDS[k] for k in EgoIndex if k < 3},
                  "mission_goal", EgoIndex)
    td = req(header, "tracks", "")
    tokens = as_str_list(req(td, "tokens", "tracks"), "tracks.tokens")
    type_names = as_str_list(req(td, "types", "tracks"), "tracks.types")
    try:
        types = np.array([ObjectType.parse(t) for t in type_names], dtype=np.int8)
    except ValueError as exc:
        raise FieldError("tracks.types", str(exc)) from None
    tl_ids = as_str_list(
        req(req(header, "traffic_lights", ""), "connector_ids", "traffic_lights"),
        "traffic_lights.connector_ids",
    )
    metadata = header.get("metadata", {})
    if not isinstance(metadata, dict):
        raise FieldError("metadata", "expected an object")
    scn_map = map_from_dict(req(header, "map", ""))

    t_us, ego = arrays["time_us"], arrays["ego_states"]
    t = len(t_us)
    if ego.shape != (t, len(EgoIndex)):
        raise FieldError("ego_states", f"expected shape ({t}, {len(EgoIndex)}), got {ego.shape}")
    if not np.all(np.isfinite(ego)):
        raise FieldError("ego_states", "non-finite value")
    _check_states(ego, EGO_STATE_BOUNDS, "ego_states", EgoIndex)
    states, valid = arrays["track_states"], arrays["track_valid"]
    if states.shape != (t, len(tokens), len(AgentIndex)):
        raise FieldError("track_states", f"expected shape ({t}, {len(tokens)}, 7), got {states.shape}")
    if valid.shape != (t, len(tokens)):
        raise FieldError("track_valid", f"expected shape ({t}, {len(tokens)}), got {valid.shape}")
    if not np.all(np.isfinite(states[valid])):
        raise FieldError("track_states", "non-finite value in a valid state")
    _check_states(np.where(valid[..., None], states, 0.0), AGENT_STATE_BOUNDS, "track_states",
                  AgentIndex)
    tl = arrays["traffic_light_status"]
    if tl.shape != (t, len(tl_ids)):
        raise FieldError("traffic_light_status", f"expected shape ({t}, {len(tl_ids)}), got {tl.shape}")
    if tl.size and (tl.min() < 0 or tl.max() > max(TrafficLightStatus)):
        bad = tuple(int(i) for i in np.argwhere((tl < 0) | (tl > max(TrafficLightStatus)))[0])
        raise FieldError(f"traffic_light_status[{bad[0]}, {tl_ids[bad[1]]!r}]",
                         f"unknown status code {int(tl[bad])} (known: "
                         f"{', '.join(f'{int(x)} {x.name}' for x in TrafficLightStatus)})")
    for cid in tl_ids:
        if cid not in scn_map.lanes:
            raise FieldError("traffic_lights.connector_ids", f"unknown lane connector {cid!r}")
    route = as_str_list(req(header, "route_roadblock_ids", ""), "route_roadblock_ids")
    if not route:
        raise FieldError("route_roadblock_ids", "empty route (a scenario needs the roadblocks "
                                                "of its mission)")
    for rb in route:
        if rb not in scn_map.roadblocks:
            raise FieldError("route_roadblock_ids", f"unknown roadblock {rb!r}")
    try:
        return Scenario(
            token=token,
            scenario_type=as_str(req(header, "scenario_type", ""), "scenario_type"),
            log_name=as_str(req(header, "log_name", ""), "log_name"),
            map=scn_map,
            route_roadblock_ids=route,
            mission_goal=mission_goal,
            time_us=t_us,
            ego_states=ego,
            tracks=Tracks(tokens, types, states, valid),
            traffic_lights=TrafficLights(tl_ids, tl),
            num_history=num_history,
            vehicle=vehicle,
            metadata=metadata,
        )
    except ValueError as exc:
        raise FieldError("scenario", str(exc)) from None


def scenario_from_bytes(data: bytes, name: str = "<bytes>") -> Scenario:
    """Parse the bytes of a scenario file; raises ``ScenarioFileError``."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            try:
                header = json.loads(zf.read("scenario.json"))
            except KeyError:
                raise FieldError("scenario.json", "missing from the archive") from None
            except json.JSONDecodeError as exc:
                raise FieldError("scenario.json", f"invalid JSON ({exc})") from None
            arrays = {n: read_array(zf, n, *_ARRAYS[n]) for n in _ARRAYS}
        return scenario_from_header(header, arrays)
    except FieldError as exc:
        raise ScenarioFileError(name, exc.field, exc.message) from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as exc:
        raise ScenarioFileError(name, "<archive>", f"not a readable scenario archive ({exc})") from None
    except Exception as exc:  # zlib errors on truncated members and the like
        raise ScenarioFileError(name, "<archive>", f"corrupt archive ({type(exc).__name__}: {exc})") from None


def load_scenario(path: str | FsPath) -> Scenario:
    """Load and validate one scenario file."""
    p = FsPath(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioFileError(str(p), "<file>", str(exc)) from None
    return scenario_from_bytes(data, str(p))


@dataclass
class LoadReport:
    """Result of loading a folder: the good scenarios and an error per bad file."""

    scenarios: list[Scenario] = field(default_factory=list)
    errors: list[ScenarioFileError] = field(default_factory=list)


def scenario_files(path: str | FsPath) -> list[FsPath]:
    """Scenario files under a folder (sorted), or the file itself."""
    p = FsPath(path)
    if p.is_file():
        return [p]
    return sorted(p.rglob(f"*{SUFFIX}"))


def load_folder(path: str | FsPath, *, types: Iterable[str] | None = None) -> LoadReport:
    """Load every scenario file under ``path``; bad files are reported, good ones kept.

    A file repeating the token of an earlier one is reported as a :class:`DuplicateTokenError`
    naming both files, and not kept.
    """
    wanted = set(types) if types else None
    report = LoadReport()
    first_file: dict[str, FsPath] = {}
    for f in scenario_files(path):
        try:
            s = load_scenario(f)
        except ScenarioFileError as exc:
            report.errors.append(exc)
            continue
        if s.token in first_file:
            report.errors.append(DuplicateTokenError(
                str(f), "token", f"{s.token!r} is also the token of {first_file[s.token]}"))
            continue
        first_file[s.token] = f
        if wanted is None or s.scenario_type in wanted:
            report.scenarios.append(s)
    return report


def scenario_equal(a: Scenario, b: Scenario) -> bool:
    """True if two scenarios serialise identically (deep equality of every field)."""
    if scenario_to_header(a) != scenario_to_header(b):
        return False
    aa, ba = _scenario_arrays(a), _scenario_arrays(b)
    return all(np.array_equal(aa[k], ba[k]) for k in aa)


def save_scenarios(scenarios: Iterable[Scenario], folder: str | FsPath) -> list[FsPath]:
    """Save scenarios as ``<token>.scn.npz`` into a folder."""
    out = FsPath(folder)
    out.mkdir(parents=True, exist_ok=True)
    return [save_scenario(s, out / f"{s.token}{SUFFIX}") for s in scenarios]


def array_summary(arr: npt.NDArray[Any]) -> str:
    """Short ``shape dtype`` description for listings."""
    return f"{arr.shape} {arr.dtype}"
