"""Test-side reader of the devkit reference scene format (``nuplan-oracle-scene/1``).

A scene holds a map, the logged expert (150 states) and the evaluated run (149 history steps).
``load_scene`` returns our ``Scenario`` (the expert, no pre-roll history) and a
``SimulationHistory`` (the run), plus the raw JSON for anything else a test needs.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario, Tracks, TrafficLights
from llm_assist.world.serialize import map_from_dict

_EGO_KEYS = ("x", "y", "heading", "vx", "vy", "ax", "ay", "steering_angle", "steering_rate",
             "yaw_rate", "yaw_accel")


@dataclass(frozen=True)
class DevkitScene:
    """A parsed reference scene."""

    name: str
    scenario: Scenario
    history: SimulationHistory
    raw: dict[str, Any]


def ego_record_to_state(rec: dict[str, Any]) -> np.ndarray:
    """One ``EgoRecord`` to an ``EgoIndex`` row (missing members default to 0)."""
    state = np.zeros(len(EgoIndex))
    for i, key in enumerate(_EGO_KEYS):
        state[i] = float(rec.get(key, 0.0))
    return state


def objects_to_tracks(steps: list[list[dict[str, Any]]]) -> Tracks:
    """Per-step object lists to a ``Tracks`` over the union of tokens (first-seen order)."""
    order: dict[str, int] = {}
    types: list[int] = []
    for objs in steps:
        for o in objs:
            if o["token"] not in order:
                order[o["token"]] = len(order)
                types.append(ObjectType.parse(o["type"]))
    t, n = len(steps), len(order)
    states = np.zeros((t, n, len(AgentIndex)))
    valid = np.zeros((t, n), bool)
    for k, objs in enumerate(steps):
        for o in objs:
            j = order[o["token"]]
            states[k, j] = [o["x"], o["y"], o["heading"], o["length"], o["width"],
                            o.get("vx", 0.0), o.get("vy", 0.0)]
            valid[k, j] = True
    return Tracks(tuple(order), np.array(types, np.int8), states, valid)


def lights_to_array(steps: list[list[dict[str, Any]]]) -> TrafficLights:
    """Per-step light lists to ``TrafficLights`` (UNKNOWN where a connector is not listed)."""
    ids: dict[str, int] = {}
    for lights in steps:
        for tl in lights:
            ids.setdefault(tl["lane_connector_id"], len(ids))
    status = np.full((len(steps), len(ids)), TrafficLightStatus.UNKNOWN, np.int8)
    for k, lights in enumerate(steps):
        for tl in lights:
            status[k, ids[tl["lane_connector_id"]]] = TrafficLightStatus.parse(tl["status"])
    return TrafficLights(tuple(ids), status)


def load_scene(path: str | Path) -> DevkitScene:
    """Read one ``scenes/<name>.json.gz`` file."""
    p = Path(path)
    raw = json.loads(gzip.decompress(p.read_bytes()))
    if raw.get("format") != "nuplan-oracle-scene/1":
        raise ValueError(f"{p}: not a nuplan-oracle-scene/1 file")
    meta = raw["scenario"]
    scn_map = map_from_dict(raw["map"])
    expert = raw["expert"]
    t_exp = np.array([e["time_us"] for e in expert], np.int64)
    ego_exp = np.stack([ego_record_to_state(e) for e in expert])
    hist = raw["history"]
    # The expert log's objects/lights: the history's at each sample, the last one repeated.
    obj_steps = [s["objects"] for s in hist]
    tl_steps = [s.get("traffic_lights", []) for s in hist]
    exp_tracks = objects_to_tracks(obj_steps + [obj_steps[-1]])
    exp_lights = lights_to_array(tl_steps + [tl_steps[-1]])
    goal = raw["mission_goal"]
    scenario = Scenario(
        token=meta["token"],
        scenario_type=meta.get("type", "unknown"),
        log_name=meta.get("log_name", "devkit"),
        map=scn_map,
        route_roadblock_ids=tuple(raw["route_roadblock_ids"]),
        mission_goal=np.array([goal["x"], goal["y"], goal["heading"]], float),
        time_us=t_exp,
        ego_states=ego_exp,
        tracks=exp_tracks,
        traffic_lights=exp_lights,
        num_history=0,
        metadata={"family": meta.get("family", ""), "probe": meta.get("probe", "")},
    )
    h_tracks = objects_to_tracks(obj_steps)
    ego_hist = np.stack([ego_record_to_state(s["ego"]) for s in hist])
    history = SimulationHistory(
        scenario_token=meta["token"],
        scenario_type=scenario.scenario_type,
        planner_name="devkit_reference",
        mode="nonreactive",
        time_us=np.array([s["time_us"] for s in hist], np.int64),
        ego_states=ego_hist,
        tracks=h_tracks,
        traffic_lights=lights_to_array(tl_steps),
        trajectories=tuple(np.zeros((0, len(EgoIndex))) for _ in hist),
        trajectory_time_us=tuple(np.zeros(0, np.int64) for _ in hist),
        planner_runtime_s=np.zeros(len(hist)),
    )
    return DevkitScene(p.name.removesuffix(".json.gz"), scenario, history, raw)


def load_expected(path: str | Path) -> dict[str, Any]:
    """Read an ``expected/<name>.json`` file (non-finite numbers are strings there)."""
    def fix(v: Any) -> Any:
        if isinstance(v, str) and v in ("inf", "-inf", "nan"):
            return float(v)
        if isinstance(v, list):
            return [fix(x) for x in v]
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        return v

    return fix(json.loads(Path(path).read_text()))  # type: ignore[no-any-return]
