"""Readers of the devkit simulation reference fixtures (``../shared/data/devkit_references/
simulation``) for the simulator tests."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.indices import EgoIndex
from llm_assist.world.map import Map
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from llm_assist.world.serialize import map_from_dict
from tests.support.devkit_scenes import ego_record_to_state, lights_to_array, objects_to_tracks
from tests.support.paths import shared_data_dir

EGO_KEYS = ("x", "y", "heading", "vx", "vy", "ax", "ay", "steering_angle", "steering_rate",
            "yaw_rate", "yaw_accel")


def simulation_dir(*parts: str) -> Path:
    """``devkit_references/simulation/<parts>`` in the shared data, or skip the test."""
    return shared_data_dir("devkit_references", "simulation", *parts)


def fixture_names(kind: str) -> list[str]:
    """Names of the fixtures of a kind (``controller_step``, ``controller_sequence``, ``idm``);
    empty when the shared data is absent (the tests using them are then skipped)."""
    root = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "devkit_references"
    folder = root / "simulation" / kind / ("expected" if kind == "idm" else "")
    return sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []


def read_json(path: Path) -> dict[str, Any]:
    """A JSON fixture."""
    return json.loads(path.read_text())  # type: ignore[no-any-return]


def state(rec: dict[str, Any]) -> np.ndarray:
    """An ``EgoState`` record as an ``EgoIndex`` row."""
    return np.array([float(rec[k]) for k in EGO_KEYS])


def trajectory(records: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """``(time_us, states)`` of a list of ego state records."""
    return (np.array([r["time_us"] for r in records], np.int64),
            np.stack([state(r) for r in records]))


def state_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` with the heading difference wrapped."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., EgoIndex.HEADING] = (d[..., EgoIndex.HEADING] + np.pi) % (2 * np.pi) - np.pi
    return d


def load_idm_scene(path: Path) -> Scenario:
    """An IDM reference scene (150 logged iterations) as a scenario without pre-roll history:
    the expert is the ego log, the history's objects and lights are the log."""
    raw = json.loads(gzip.decompress(path.read_bytes()))
    hist = raw["history"]
    goal = raw["mission_goal"]
    return Scenario(
        token=raw["scenario"]["token"], scenario_type="idm_reference", log_name="devkit",
        map=map_from_dict(raw["map"]), route_roadblock_ids=tuple(raw["route_roadblock_ids"]),
        mission_goal=np.array([goal["x"], goal["y"], goal["heading"]], float),
        time_us=np.array([e["time_us"] for e in raw["expert"]], np.int64),
        ego_states=np.stack([ego_record_to_state(e) for e in raw["expert"]]),
        tracks=objects_to_tracks([s["objects"] for s in hist]),
        traffic_lights=lights_to_array([s.get("traffic_lights", []) for s in hist]),
        num_history=0,
    )


def log_scenario(token: str, time_us: np.ndarray, ego: np.ndarray, scn_map: Map) -> Scenario:
    """A scenario whose log is just an ego trajectory (no objects, no lights, no history)."""
    t = len(time_us)
    rb = next(iter(scn_map.roadblocks))
    return Scenario(
        token=token, scenario_type="reference", log_name="devkit", map=scn_map,
        route_roadblock_ids=(rb,), mission_goal=ego[-1, :3].copy(), time_us=time_us,
        ego_states=ego, tracks=Tracks.empty(t), traffic_lights=TrafficLights.empty(t),
        num_history=0,
    )
