"""Simulation history: every step of one closed-loop run, the input to metrics and rendering.

Arrays cover the ``H`` simulated samples (iterations 0 .. H-1; a 150-iteration scenario gives
H = 149, as nuPlan never computes the last iteration's plan).

File format ``llm-assist-history`` version 1 (``*.hist.npz``, see ``docs/simulator.md``): a zip
archive (readable with ``numpy.load``) holding

* ``history.json``: format, version, identity (scenario token / type, planner, mode), error,
  metadata, track tokens and types, traffic-light connector ids, planner reports (one JSON object
  per sample; non-finite numbers as the strings "nan", "inf", "-inf");
* ``time_us.npy`` (H,) int64, ``ego_states.npy`` (H, 11) float64 (``EgoIndex``),
  ``track_states.npy`` (H, N, 7) float64 (``AgentIndex``, 0 where not valid),
  ``track_valid.npy`` (H, N) bool, ``traffic_light_status.npy`` (H, M) int8,
  ``planner_runtime_s.npy`` (H,) float64;
* the planned trajectories, concatenated: ``trajectory_offsets.npy`` (H + 1,) int64 (sample i owns
  rows ``offsets[i]:offsets[i + 1]``), ``trajectory_time_us.npy`` (K,) int64,
  ``trajectory_states.npy`` (K, 11) float64;
* optionally ``scenario.scn.npz``: the simulated scenario as a scenario file, so that a history can
  be rendered on its own.

Files are written deterministically (fixed zip timestamps, canonical JSON). Loading validates
shapes, dtypes and references and raises ``HistoryFileError`` naming the file and the field.
"""

from __future__ import annotations

import io
import itertools
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType
from llm_assist.core.jsonio import canonical_json, safe_file_name, to_json_data
from llm_assist.world.container import npy_bytes, pack, read_array, write_atomic
from llm_assist.world.scenario import Observation, Tracks, TrafficLights
from llm_assist.world.serialize import FieldError, as_str_list

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SimulationHistory:
    """The record of one run.

    Attributes:
        scenario_token: Token of the simulated scenario.
        scenario_type: Its type.
        planner_name: Name of the planner.
        mode: ``"nonreactive"`` or ``"reactive"``.
        time_us: ``(H,)`` int64 timestamps.
        ego_states: ``(H, 11)`` simulated ego (``EgoIndex``, rear axle, body-frame velocities).
        tracks: Observed objects per sample (tokens are the union over the run).
        traffic_lights: Traffic lights per sample.
        trajectories: Planned trajectory per sample, ``(K_i, 11)`` states each (rear axle).
        trajectory_time_us: Timestamps of each planned trajectory ``(K_i,)``.
        planner_runtime_s: ``(H,)`` wall time of each planner call.
        planner_reports: Per-sample JSON-safe planner details (empty dicts if none).
        error: Why the run stopped early, or None.
        metadata: Free-form JSON-safe details (versions, seeds, config).
    """

    scenario_token: str
    scenario_type: str
    planner_name: str
    mode: str
    time_us: npt.NDArray[np.int64]
    ego_states: FloatArray
    tracks: Tracks
    traffic_lights: TrafficLights
    trajectories: tuple[FloatArray, ...]
    trajectory_time_us: tuple[npt.NDArray[np.int64], ...]
    planner_runtime_s: FloatArray
    planner_reports: tuple[Mapping[str, Any], ...] = ()
    error: str | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        """H, the number of simulated samples."""
        return len(self.time_us)

    def observation(self, index: int) -> Observation:
        """Observed objects at sample ``index``."""
        return self.tracks.observation(index)


# ------------------------------------------------------------------------------- file format
HISTORY_FORMAT = "llm-assist-history"
HISTORY_VERSION = 1
HISTORY_SUFFIX = ".hist.npz"
_HISTORY_ARRAYS: dict[str, tuple[type, int]] = {
    "time_us": (np.int64, 1),
    "ego_states": (np.float64, 2),
    "track_states": (np.float64, 3),
    "track_valid": (np.bool_, 2),
    "traffic_light_status": (np.int8, 2),
    "planner_runtime_s": (np.float64, 1),
    "trajectory_offsets": (np.int64, 1),
    "trajectory_time_us": (np.int64, 1),
    "trajectory_states": (np.float64, 2),
}


class HistoryFileError(ValueError):
    """A history file that cannot be loaded; names the file and the offending field."""

    def __init__(self, path: str, field: str, message: str) -> None:
        super().__init__(f"{path}: {field}: {message}")
        self.path = path
        self.field = field
        self.message = message


def history_to_bytes(history: SimulationHistory, scenario: Any = None) -> bytes:
    """Serialise a history (and optionally its ``Scenario``) to the bytes of a history file."""
    h = history
    n = h.num_samples
    if not (len(h.trajectories) == len(h.trajectory_time_us) == len(h.planner_runtime_s) == n):
        raise ValueError("history: trajectories, their times and runtimes need one entry per sample")
    lengths = [len(t) for t in h.trajectories]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    width = len(EgoIndex)
    traj_states = (np.concatenate([np.asarray(t, np.float64).reshape(-1, width)
                                   for t in h.trajectories])
                   if n else np.zeros((0, width)))
    traj_time = (np.concatenate([np.asarray(t, np.int64).reshape(-1) for t in h.trajectory_time_us])
                 if n else np.zeros(0, np.int64))
    header = {
        "format": HISTORY_FORMAT,
        "version": HISTORY_VERSION,
        "scenario_token": h.scenario_token,
        "scenario_type": h.scenario_type,
        "planner_name": h.planner_name,
        "mode": h.mode,
        "error": h.error,
        "metadata": to_json_data(dict(h.metadata)),
        "tracks": {"tokens": list(h.tracks.tokens),
                   "types": [ObjectType(int(t)).name.lower() for t in h.tracks.types]},
        "traffic_lights": {"connector_ids": list(h.traffic_lights.connector_ids)},
        "planner_reports": to_json_data([dict(r) for r in h.planner_reports]),
        "has_scenario": scenario is not None,
    }
    arrays = {
        "time_us": np.ascontiguousarray(h.time_us, np.int64),
        "ego_states": np.ascontiguousarray(h.ego_states, np.float64),
        "track_states": np.ascontiguousarray(
            np.where(h.tracks.valid[..., None], h.tracks.states, 0.0), np.float64),
        "track_valid": np.ascontiguousarray(h.tracks.valid, np.bool_),
        "traffic_light_status": np.ascontiguousarray(h.traffic_lights.status, np.int8),
        "planner_runtime_s": np.ascontiguousarray(h.planner_runtime_s, np.float64),
        "trajectory_offsets": offsets,
        "trajectory_time_us": np.ascontiguousarray(traj_time, np.int64),
        "trajectory_states": np.ascontiguousarray(traj_states, np.float64),
    }
    text = canonical_json(header)
    members = {"history.json": text.encode()}
    members.update({f"{name}.npy": npy_bytes(arr) for name, arr in arrays.items()})
    if scenario is not None:
        from llm_assist.world.files import scenario_to_bytes

        members["scenario.scn.npz"] = scenario_to_bytes(scenario)
    return pack(members)


def history_file_name(token: str) -> str:
    """File name of a scenario's history: the token with unsafe characters replaced."""
    return f"{safe_file_name(token)}{HISTORY_SUFFIX}"


def save_history(history: SimulationHistory, path: str | FsPath, *, scenario: Any = None
                 ) -> FsPath:
    """Write a history file (atomically); a folder gets ``<token>.hist.npz``.

    Args:
        history: The run.
        path: File or folder.
        scenario: The simulated ``Scenario``, embedded when given.
    """
    p = FsPath(path)
    if p.is_dir():
        p = p / history_file_name(history.scenario_token)
    return write_atomic(p, history_to_bytes(history, scenario))


def _history_from_parts(header: Any, arrays: dict[str, np.ndarray]) -> SimulationHistory:
    if not isinstance(header, dict):
        raise FieldError("history.json", "expected an object")
    if header.get("format") != HISTORY_FORMAT:
        raise FieldError("format", f"expected {HISTORY_FORMAT!r}, got {header.get('format')!r}")
    if header.get("version") != HISTORY_VERSION:
        raise FieldError("version", f"unsupported version {header.get('version')!r} "
                                       f"(this reader: {HISTORY_VERSION})")
    strings = {}
    for key in ("scenario_token", "scenario_type", "planner_name", "mode"):
        v = header.get(key)
        if not isinstance(v, str):
            raise FieldError(key, "expected a string")
        strings[key] = v
    error = header.get("error")
    if error is not None and not isinstance(error, str):
        raise FieldError("error", "expected a string or null")
    metadata = header.get("metadata", {})
    if not isinstance(metadata, dict):
        raise FieldError("metadata", "expected an object")
    tracks_h = header.get("tracks")
    if not isinstance(tracks_h, dict):
        raise FieldError("tracks", "expected an object")
    tokens = as_str_list(tracks_h.get("tokens"), "tracks.tokens")
    try:
        types = np.array([ObjectType.parse(t) for t in as_str_list(tracks_h.get("types"),
                                                                 "tracks.types")], np.int8)
    except ValueError as exc:
        raise FieldError("tracks.types", str(exc)) from None
    lights_h = header.get("traffic_lights")
    if not isinstance(lights_h, dict):
        raise FieldError("traffic_lights", "expected an object")
    tl_ids = as_str_list(lights_h.get("connector_ids"), "traffic_lights.connector_ids")
    reports = header.get("planner_reports", [])
    if not isinstance(reports, list) or not all(isinstance(r, dict) for r in reports):
        raise FieldError("planner_reports", "expected a list of objects")

    t = arrays["time_us"]
    n = len(t)
    checks = {
        "ego_states": (n, len(EgoIndex)),
        "track_states": (n, len(tokens), len(AgentIndex)),
        "track_valid": (n, len(tokens)),
        "traffic_light_status": (n, len(tl_ids)),
        "planner_runtime_s": (n,),
        "trajectory_offsets": (n + 1,),
    }
    for name, shape in checks.items():
        if arrays[name].shape != shape:
            raise FieldError(name, f"expected shape {shape}, got {arrays[name].shape}")
    if types.shape != (len(tokens),):
        raise FieldError("tracks.types", "one type per token expected")
    if reports and len(reports) != n:
        raise FieldError("planner_reports", f"expected {n} entries, got {len(reports)}")
    offsets = arrays["trajectory_offsets"]
    ts, tt = arrays["trajectory_states"], arrays["trajectory_time_us"]
    if ts.ndim != 2 or ts.shape[1] != len(EgoIndex) or len(tt) != len(ts):
        raise FieldError("trajectory_states", "expected (K, 11) states with K timestamps")
    if offsets[0] != 0 or offsets[-1] != len(ts) or np.any(np.diff(offsets) < 0):
        raise FieldError("trajectory_offsets", "offsets must rise from 0 to the state count")
    if not np.all(np.isfinite(arrays["ego_states"])):
        raise FieldError("ego_states", "non-finite value")
    try:
        track_obj = Tracks(tokens, types, arrays["track_states"], arrays["track_valid"])
    except ValueError as exc:
        raise FieldError("tracks", str(exc)) from None
    bounds = offsets.tolist()
    return SimulationHistory(
        scenario_token=strings["scenario_token"],
        scenario_type=strings["scenario_type"],
        planner_name=strings["planner_name"],
        mode=strings["mode"],
        time_us=t,
        ego_states=arrays["ego_states"],
        tracks=track_obj,
        traffic_lights=TrafficLights(tl_ids, arrays["traffic_light_status"]),
        trajectories=tuple(ts[a:b] for a, b in itertools.pairwise(bounds)),
        trajectory_time_us=tuple(tt[a:b] for a, b in itertools.pairwise(bounds)),
        planner_runtime_s=arrays["planner_runtime_s"],
        planner_reports=tuple(reports) if reports else tuple({} for _ in range(n)),
        error=error,
        metadata=metadata,
    )


def _open_history(path: str | FsPath) -> tuple[str, zipfile.ZipFile]:
    p = FsPath(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise HistoryFileError(str(p), "<file>", str(exc)) from None
    try:
        return str(p), zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as exc:
        raise HistoryFileError(str(p), "<archive>", f"not a readable history archive ({exc})"
                               ) from None


def load_history(path: str | FsPath) -> SimulationHistory:
    """Load and validate a history file; raises ``HistoryFileError``."""
    name, zf = _open_history(path)
    try:
        with zf:
            try:
                header = json.loads(zf.read("history.json"))
            except KeyError:
                raise FieldError("history.json", "missing from the archive") from None
            except ValueError as exc:
                raise FieldError("history.json", f"invalid JSON ({exc})") from None
            arrays = {k: read_array(zf, k, *_HISTORY_ARRAYS[k]) for k in _HISTORY_ARRAYS}
        return _history_from_parts(header, arrays)
    except FieldError as exc:
        raise HistoryFileError(name, exc.field, exc.message) from None
    except Exception as exc:  # zlib errors on truncated members and the like
        raise HistoryFileError(name, "<archive>", f"corrupt archive ({type(exc).__name__}: {exc})"
                               ) from None


def load_history_scenario(path: str | FsPath) -> Any:
    """The ``Scenario`` embedded in a history file, or None if it has none."""
    name, zf = _open_history(path)
    with zf:
        if "scenario.scn.npz" not in zf.namelist():
            return None
        data = zf.read("scenario.scn.npz")
    from llm_assist.world.files import scenario_from_bytes

    return scenario_from_bytes(data, f"{name}!scenario.scn.npz")
