"""nuPlan log databases (``<log>.db``) read with sqlite3 only, without nuplan-devkit.

Scenarios are built the way the devkit builds them (``nuplan_data.md`` section 3):

* **candidates**: frames of the ``MergedPointCloud`` lidar in valid scenes (the first two and the
  last two scenes of a log by name are dropped) with a scenario tag, optionally of given types
  and / or tokens, optionally only in scenes whose goal pose exists (``remove_invalid_goals``);
  a frame with several tags gets the lexicographically largest type;
* **window**: 15 s from 3 s before the tagged frame, every second 20 Hz ``lidar_pc`` row
  (10 Hz), iteration i = frame i; history: every second row before iteration 0;
* **ego**: ``ego_pose`` of each frame at the frame's ``lidar_pc`` timestamp: rear-axle pose,
  body-frame velocity and acceleration; steering angle, yaw rate and yaw acceleration are 0 as in
  the devkit (``NuPlanConfig.logged_dynamics = "derived"`` estimates them from the poses);
* **objects**: ``lidar_box`` rows joined with ``track`` and ``category`` (id = track token);
  **traffic lights**: ``traffic_light_status`` rows per frame and lane connector;
* **mission**: goal = the tagged frame's scene's ``goal_ego_pose_token`` pose, route = its
  ``roadblock_ids`` split on spaces (looked up as lane groups, then lane-group connectors).

Val14 is supported through ``read_token_list`` (the flat ``scenario_tokens:`` list of the
tuplan_garage filter YAML, or one token per line).
"""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Literal

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.units import NUM_HISTORY_SAMPLES
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.kinematics import ego_states_from_poses
from llm_assist.scenarios.importers.nuplan_map import NuPlanMapSource
from llm_assist.scenarios.importers.route import route_or_nearest
from llm_assist.world.map import Map
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights

FloatArray = npt.NDArray[np.float64]
_TOKEN = re.compile(r"\b[0-9a-fA-F]{16}\b")
_CATEGORIES = {
    "vehicle": ObjectType.VEHICLE,
    "pedestrian": ObjectType.PEDESTRIAN,
    "bicycle": ObjectType.BICYCLE,
    "traffic_cone": ObjectType.TRAFFIC_CONE,
    "barrier": ObjectType.BARRIER,
    "czone_sign": ObjectType.CZONE_SIGN,
    "generic_object": ObjectType.GENERIC_OBJECT,
}
_REQUIRED_TABLES = ("log", "lidar", "lidar_pc", "ego_pose", "scene", "scenario_tag", "track",
                    "category", "lidar_box", "traffic_light_status")


@dataclass(frozen=True, slots=True)
class NuPlanConfig:
    """Scenario extraction settings (defaults: the benchmark's).

    Attributes:
        duration_s: Scenario length (all nuPlan types: 15 s).
        offset_s: Start relative to the tagged frame (all types: -3 s).
        history_samples: History samples at 10 Hz before iteration 0 (fewer near a log start).
        remove_invalid_goals: Only frames whose scene has an existing goal pose.
        tagged_only: Only frames with a scenario tag (the devkit also offers untagged frames
            as type ``unknown``).
        logged_dynamics: ``"devkit"``: steering, yaw rate and yaw acceleration 0 as the devkit
            builds logged states; ``"derived"``: estimated from the logged poses.
        map_margin_m: The map is cropped to the ego's window bounds grown by this margin.
        vehicle: Ego vehicle.
    """

    duration_s: float = 15.0
    offset_s: float = -3.0
    history_samples: int = NUM_HISTORY_SAMPLES
    remove_invalid_goals: bool = True
    tagged_only: bool = True
    logged_dynamics: Literal["devkit", "derived"] = "devkit"
    map_margin_m: float = 200.0
    vehicle: VehicleParameters = PACIFICA

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError("NuPlanConfig.duration_s must be > 0")
        if self.history_samples < 0:
            raise ValueError("NuPlanConfig.history_samples must be >= 0")
        if self.logged_dynamics not in ("devkit", "derived"):
            raise ValueError("NuPlanConfig.logged_dynamics must be 'devkit' or 'derived'")
        if not self.map_margin_m > 0:
            raise ValueError("NuPlanConfig.map_margin_m must be > 0")


DEFAULT_NUPLAN = NuPlanConfig()


@dataclass(frozen=True, slots=True)
class ScenarioCandidate:
    """A tagged frame that starts a scenario.

    Attributes:
        token: The frame's ``lidar_pc`` token (hex), the scenario token.
        timestamp_us: Its timestamp.
        scenario_type: MAX(tag type), ``unknown`` if untagged.
    """

    token: str
    timestamp_us: int
    scenario_type: str


def read_token_list(path: str | FsPath) -> list[str]:
    """Scenario tokens from a filter YAML's ``scenario_tokens:`` list or a one-per-line file.

    Order is kept, duplicates dropped.

    Raises:
        ScenarioImportError: unreadable, or no 16-hex-digit token in it.
    """
    p = FsPath(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioImportError(str(p), f"cannot read token list ({exc})") from None
    key = text.find("scenario_tokens:")
    if key >= 0:
        body = text[key + len("scenario_tokens:"):]
        # The list ends at the next top-level key.
        end = re.search(r"^[A-Za-z_][\w]*\s*:", body, flags=re.MULTILINE)
        text = body[: end.start()] if end else body
    tokens = list(dict.fromkeys(t.lower() for t in _TOKEN.findall(text)))
    if not tokens:
        raise ScenarioImportError(str(p), "no scenario tokens (16 hex digits) found")
    return tokens


def _blob(token: str) -> bytes:
    try:
        b = bytes.fromhex(token)
    except ValueError:
        raise ValueError(f"not a hex token: {token!r}") from None
    return b


def _yaw(qw: FloatArray, qx: FloatArray, qy: FloatArray, qz: FloatArray) -> FloatArray:
    """pyquaternion's ``yaw_pitch_roll[0]`` of the normalised quaternion."""
    norm = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    norm = np.where(norm > 0, norm, 1.0)
    w, x, y, z = qw / norm, qx / norm, qy / norm, qz / norm
    return np.asarray(np.arctan2(2 * (w * z - x * y), 1 - 2 * (y * y + z * z)), dtype=np.float64)


class NuPlanLog:
    """One nuPlan log database, opened read-only.

    Raises (on construction):
        ScenarioImportError: not a readable nuPlan log database.
    """

    def __init__(self, path: str | FsPath) -> None:
        self.path = FsPath(path)
        if not self.path.is_file():
            raise ScenarioImportError(str(self.path), "log database not found")
        try:
            self._con = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
            names = {r[0] for r in self._con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            raise ScenarioImportError(str(self.path), f"not an SQLite database ({exc})") from None
        missing = [t for t in _REQUIRED_TABLES if t not in names]
        if missing:
            self._con.close()
            raise ScenarioImportError(str(self.path), f"not a nuPlan log database (missing "
                                                      f"tables {', '.join(missing)})")
        row = self._con.execute("SELECT token FROM lidar WHERE channel = 'MergedPointCloud'"
                                ).fetchone()
        log = self._con.execute("SELECT logfile, map_version, location FROM log").fetchone()
        if row is None or log is None:
            self._con.close()
            raise ScenarioImportError(str(self.path), "no log row or no MergedPointCloud lidar")
        self._lidar = bytes(row[0])
        self.log_name = str(log[0] or self.path.stem)
        self.map_version = str(log[1])
        self.location = str(log[2])

    def close(self) -> None:
        """Close the database."""
        self._con.close()

    def __enter__(self) -> NuPlanLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------ candidates
    def _valid_scenes(self) -> list[bytes]:
        rows = self._con.execute("SELECT token FROM scene ORDER BY name").fetchall()
        n = len(rows)
        return [bytes(r[0]) for rank, r in enumerate(rows, start=1) if 3 <= rank < n - 1]

    def candidates(
        self, *, types: Sequence[str] | None = None, tokens: Sequence[str] | None = None,
        config: NuPlanConfig = DEFAULT_NUPLAN,
    ) -> list[ScenarioCandidate]:
        """Scenario candidates in timestamp order (``nuplan_data.md`` section 3.1)."""
        scenes = self._valid_scenes()
        if not scenes:
            return []
        where = ["lp.lidar_token = ?", f"lp.scene_token IN ({','.join('?' * len(scenes))})"]
        args: list[object] = [self._lidar, *scenes]
        if types:
            where.append(f"st.type IN ({','.join('?' * len(types))})")
            args += list(types)
        elif config.tagged_only:
            where.append("st.type IS NOT NULL")
        if tokens:
            blobs = [_blob(t) for t in tokens]
            where.append(f"lp.token IN ({','.join('?' * len(blobs))})")
            args += blobs
        if config.remove_invalid_goals:
            where.append("lp.scene_token IN (SELECT s.token FROM scene s JOIN ego_pose e "
                         "ON e.token = s.goal_ego_pose_token)")
        sql = (f"SELECT lp.token, lp.timestamp, MAX(st.type) FROM lidar_pc lp "
               f"LEFT JOIN scenario_tag st ON st.lidar_pc_token = lp.token "
               f"WHERE {' AND '.join(where)} GROUP BY lp.token ORDER BY lp.timestamp")
        return [ScenarioCandidate(bytes(t).hex(), int(ts), str(ty) if ty is not None else "unknown")
                for t, ts, ty in self._con.execute(sql, args)]

    # -------------------------------------------------------------------------------- scenario
    def _frames(self, start_us: int, end_us: int) -> list[tuple[bytes, int, bytes]]:
        rows = self._con.execute(
            "SELECT token, timestamp, ego_pose_token FROM lidar_pc WHERE lidar_token = ? AND "
            "timestamp >= ? AND timestamp <= ? ORDER BY timestamp", (self._lidar, start_us, end_us)
        ).fetchall()
        return [(bytes(t), int(ts), bytes(e)) for t, ts, e in rows[::2]]

    def _history(self, t0_us: int, count: int) -> list[tuple[bytes, int, bytes]]:
        if count == 0:
            return []
        rows = self._con.execute(
            "SELECT token, timestamp, ego_pose_token FROM lidar_pc WHERE lidar_token = ? AND "
            "timestamp <= ? ORDER BY timestamp DESC LIMIT ?", (self._lidar, t0_us, 2 * count + 1)
        ).fetchall()
        picked = rows[2::2][:count]
        return [(bytes(t), int(ts), bytes(e)) for t, ts, e in reversed(picked)]

    def _ego_poses(self, tokens: Sequence[bytes]) -> dict[bytes, tuple[float, ...]]:
        rows = self._con.execute(
            "SELECT token, x, y, qw, qx, qy, qz, vx, vy, acceleration_x, acceleration_y FROM "
            f"ego_pose WHERE token IN ({','.join('?' * len(tokens))})", list(tokens)
        ).fetchall()
        return {bytes(r[0]): tuple(float(v) if v is not None else 0.0 for v in r[1:])
                for r in rows}

    def build_scenario(self, candidate: ScenarioCandidate, maps: NuPlanMapSource,
                       config: NuPlanConfig = DEFAULT_NUPLAN) -> Scenario:
        """The scenario of one candidate.

        Raises:
            ScenarioImportError: missing frames / poses, or an inconsistent map.
        """
        try:
            return self._build(candidate, maps, config)
        except (ValueError, KeyError, sqlite3.DatabaseError) as exc:
            if isinstance(exc, ScenarioImportError):
                raise
            raise ScenarioImportError(str(self.path), f"scenario {candidate.token}: {exc}"
                                      ) from None

    def _build(self, cand: ScenarioCandidate, maps: NuPlanMapSource, cfg: NuPlanConfig
               ) -> Scenario:
        start = cand.timestamp_us + round(cfg.offset_s * 1e6)
        frames = self._frames(start, start + round(cfg.duration_s * 1e6))
        if len(frames) < 2:
            raise ValueError("fewer than 2 frames in the scenario window")
        history = self._history(frames[0][1], cfg.history_samples)
        samples = history + frames
        poses = self._ego_poses([s[2] for s in samples])
        missing = [s[2].hex() for s in samples if s[2] not in poses]
        if missing:
            raise ValueError(f"ego_pose rows missing for {len(missing)} frames (e.g. {missing[0]})")
        time_us = np.array([s[1] for s in samples], dtype=np.int64)
        p = np.array([poses[s[2]] for s in samples], dtype=np.float64)
        yaw = _yaw(p[:, 2], p[:, 3], p[:, 4], p[:, 5])
        if cfg.logged_dynamics == "derived":
            ego = ego_states_from_poses(time_us / 1e6, p[:, :2], yaw, cfg.vehicle, at_center=False)
        else:
            ego = np.zeros((len(samples), len(EgoIndex)))
            ego[:, EgoIndex.X], ego[:, EgoIndex.Y], ego[:, EgoIndex.HEADING] = p[:, 0], p[:, 1], yaw
        ego[:, EgoIndex.VELOCITY_X], ego[:, EgoIndex.VELOCITY_Y] = p[:, 6], p[:, 7]
        ego[:, EgoIndex.ACCELERATION_X], ego[:, EgoIndex.ACCELERATION_Y] = p[:, 8], p[:, 9]

        goal_row = self._con.execute(
            "SELECT e.x, e.y, e.qw, e.qx, e.qy, e.qz, s.roadblock_ids FROM lidar_pc lp JOIN scene s "
            "ON s.token = lp.scene_token LEFT JOIN ego_pose e ON e.token = s.goal_ego_pose_token "
            "WHERE lp.token = ?", (_blob(cand.token),)
        ).fetchone()
        if goal_row is not None and goal_row[0] is not None:
            g = np.array(goal_row[:6], dtype=np.float64)
            goal = np.array([g[0], g[1], float(_yaw(g[2], g[3], g[4], g[5]))])
        else:
            goal = ego[-1, :3].copy()

        margin = cfg.map_margin_m
        lo, hi = ego[:, :2].min(axis=0) - margin, ego[:, :2].max(axis=0) + margin
        map_ = maps.build((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
        route_ids = str(goal_row[6]).split(" ") if goal_row is not None and goal_row[6] else []
        route = tuple(r for x in route_ids if (r := maps.roadblock_id(x)) is not None
                      and r in map_.roadblocks)
        if not route:  # the log's route is not in this map crop: derive it from the drive
            route = route_or_nearest(map_, ego[:, :2])

        tracks = self._tracks([s[0] for s in samples])
        lights = self._lights([s[0] for s in samples], maps, map_)
        return Scenario(
            token=cand.token, scenario_type=cand.scenario_type, log_name=self.log_name, map=map_,
            route_roadblock_ids=route, mission_goal=goal, time_us=time_us, ego_states=ego,
            tracks=tracks, traffic_lights=lights, num_history=len(history), vehicle=cfg.vehicle,
            metadata={"source": "nuplan", "log_name": self.log_name,
                      "map_version": self.map_version, "anchor_timestamp_us": cand.timestamp_us},
        )

    def _tracks(self, frames: Sequence[bytes]) -> Tracks:
        index = {t: k for k, t in enumerate(frames)}
        rows = self._con.execute(
            "SELECT lb.lidar_pc_token, lb.track_token, lb.x, lb.y, lb.yaw, lb.length, lb.width, "
            "lb.vx, lb.vy, c.name FROM lidar_box lb JOIN track t ON t.token = lb.track_token "
            "JOIN category c ON c.token = t.category_token "
            f"WHERE lb.lidar_pc_token IN ({','.join('?' * len(frames))})", list(frames)
        ).fetchall()
        if not rows:
            return Tracks.empty(len(frames))
        tokens: dict[bytes, int] = {}
        types: list[int] = []
        for r in rows:
            tok = bytes(r[1])
            if tok not in tokens:
                tokens[tok] = len(tokens)
                types.append(int(_CATEGORIES.get(str(r[9]), ObjectType.GENERIC_OBJECT)))
        states = np.zeros((len(frames), len(tokens), len(AgentIndex)))
        valid = np.zeros((len(frames), len(tokens)), dtype=bool)
        k = np.array([index[bytes(r[0])] for r in rows])
        j = np.array([tokens[bytes(r[1])] for r in rows])
        vals = np.array([[v if v is not None else np.nan for v in r[2:9]] for r in rows],
                        dtype=np.float64)
        cols = [AgentIndex.X, AgentIndex.Y, AgentIndex.HEADING, AgentIndex.LENGTH,
                AgentIndex.WIDTH, AgentIndex.VELOCITY_X, AgentIndex.VELOCITY_Y]
        vals[:, 5:7] = np.nan_to_num(vals[:, 5:7])
        ok = np.all(np.isfinite(vals), axis=1) & (vals[:, 3] > 0) & (vals[:, 4] > 0)
        for c, col in enumerate(cols):
            states[k[ok], j[ok], col] = vals[ok, c]
        valid[k[ok], j[ok]] = True
        return Tracks(tuple(t.hex() for t in tokens), np.asarray(types, np.int8), states, valid)

    def _lights(self, frames: Sequence[bytes], maps: NuPlanMapSource, map_: Map
                ) -> TrafficLights:
        index = {t: k for k, t in enumerate(frames)}
        rows = self._con.execute(
            "SELECT lidar_pc_token, lane_connector_id, status FROM traffic_light_status "
            f"WHERE lidar_pc_token IN ({','.join('?' * len(frames))})", list(frames)
        ).fetchall()
        ids: dict[str, int] = {}
        entries = []
        for tok, conn, status in rows:
            cid = maps.connector_id(conn)
            lane = map_.lanes.get(cid)
            if lane is None or not lane.is_connector:
                continue
            ids.setdefault(cid, len(ids))
            try:
                code = int(TrafficLightStatus.parse(str(status)))
            except ValueError:
                code = int(TrafficLightStatus.UNKNOWN)
            entries.append((index[bytes(tok)], ids[cid], code))
        status_arr = np.full((len(frames), len(ids)), TrafficLightStatus.UNKNOWN, dtype=np.int8)
        for k, m, code in entries:
            status_arr[k, m] = code
        return TrafficLights(tuple(ids), status_arr)


def find_map_file(maps_root: str | FsPath, map_version: str) -> FsPath:
    """The ``map.gpkg`` of a map name under a maps root (``<root>/<name>/<version>/map.gpkg``),
    or ``maps_root`` itself when it is a ``.gpkg`` file.

    Raises:
        ScenarioImportError: no such map.
    """
    root = FsPath(maps_root)
    if root.is_file():
        return root
    versions = sorted((root / map_version).glob("*/map.gpkg"))
    if versions:
        return versions[-1]
    for c in (root / map_version / "map.gpkg", root / f"{map_version}.gpkg"):
        if c.is_file():
            return c
    raise ScenarioImportError(str(root), f"no map.gpkg for map {map_version!r}")


def import_nuplan(
    db_paths: Sequence[str | FsPath], maps_root: str | FsPath, *,
    types: Sequence[str] | None = None, tokens: Sequence[str] | None = None,
    config: NuPlanConfig = DEFAULT_NUPLAN,
) -> Iterator[Scenario | ScenarioImportError]:
    """Scenarios of several logs (each map loaded once); bad logs / scenarios are yielded as
    ``ScenarioImportError`` instead of stopping the import.

    Args:
        db_paths: Log databases.
        maps_root: Folder of ``<map>/<version>/map.gpkg`` files, or one ``.gpkg``.
        types: Scenario types to keep (None: all tagged).
        tokens: Scenario tokens to keep (e.g. ``read_token_list(val14.yaml)``).
        config: Extraction settings.
    """
    maps: dict[FsPath, NuPlanMapSource] = {}
    for db in sorted(FsPath(p) for p in db_paths):
        try:
            with NuPlanLog(db) as log:
                gpkg = find_map_file(maps_root, log.map_version)
                if gpkg not in maps:
                    maps[gpkg] = NuPlanMapSource.load(gpkg, map_name=log.map_version)
                for cand in log.candidates(types=types, tokens=tokens, config=config):
                    try:
                        yield log.build_scenario(cand, maps[gpkg], config)
                    except ScenarioImportError as exc:
                        yield exc
        except ScenarioImportError as exc:
            yield exc
        except (sqlite3.DatabaseError, ValueError) as exc:
            yield ScenarioImportError(str(db), str(exc))
