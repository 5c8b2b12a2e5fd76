"""ScenarioNet importer on the real Waymo and nuScenes samples, plus synthetic bad input."""

from __future__ import annotations

import gzip
import itertools
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from llm_assist.core.geometry import box_corners, wrap_angle
from llm_assist.core.indices import EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.metrics.evaluate import evaluate_history
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.pickle_safe import safe_load_file
from llm_assist.scenarios.importers.scenarionet import (
    ScenarioNetConfig,
    import_scenarionet_file,
    scenarios_from_description,
)
from llm_assist.scenarios.importers.windows import WindowConfig
from llm_assist.world.files import load_scenario, save_scenario, scenario_equal
from llm_assist.world.map import Layer
from llm_assist.world.scenario import Scenario
from tests.importers.replay import imported, log_replay_history
from tests.support.paths import shared_data_dir

MAX_IMPORT_S = 10.0
"""CPU seconds per sample (load, lane graph, drivable area, expert kinematics, type tags): a
guard against pathological slow-downs, not a benchmark. Imports take 1-3.3 s CPU here, and CPU
time itself drifts by tens of percent on a shared machine, so a tight bound only flakes."""


def _files(pattern: str) -> list[Path]:
    return sorted(shared_data_dir("scenarionet").glob(pattern))


@pytest.fixture(scope="module", params=["waymo_*.pkl.gz"])
def waymo(request: pytest.FixtureRequest) -> list[Scenario]:
    files = _files(request.param)
    assert len(files) == 2
    return [imported(f)[0][0] for f in files]


@pytest.mark.parametrize("name", [
    "waymo_2a1e44d405a6833f", "waymo_c403d5992cab9e0", "nuscenes_scene-0061",
    "nuscenes_scene-0103", "nuscenes_scene-0553", "nuscenes_scene-0655"])
def test_every_sample_imports_fast(name: str) -> None:
    path = shared_data_dir("scenarionet") / f"{name}.pkl.gz"
    scenarios, seconds = imported(path)
    print(f"import {name}: {seconds:.2f} s CPU")  # reported by pytest -s
    assert seconds < MAX_IMPORT_S
    assert len(scenarios) == 1
    s = scenarios[0]
    assert s.metadata["source"] == "scenarionet"
    # Typed by the nuPlan tags the log shows (every sample is in dense traffic).
    tags = s.metadata["scenario_tags"]
    assert s.scenario_type == tags[0] and "near_multiple_vehicles" in tags
    if name.startswith("waymo"):  # 9.1 s log: full history, shorter scenario
        assert (s.num_history, s.num_iterations) == (20, 71)
    else:  # ~19 s log: a full 15 s nuPlan-length scenario
        assert (s.num_history, s.num_iterations) == (20, 150)
    assert np.allclose(np.diff(s.time_us), 100_000)
    lanes = [ln for ln in s.map.lanes.values() if not ln.is_connector]
    assert len(lanes) > 50 and len(s.map.roadblocks) > 50
    assert s.route_roadblock_ids and s.tracks.num_tracks > 20


def test_waymo_model_content(waymo: list[Scenario]) -> None:
    for s in waymo:
        m = s.map
        lanes = [ln for ln in m.lanes.values() if not ln.is_connector]
        conns = [ln for ln in m.lanes.values() if ln.is_connector]
        # Lane graph: lanes and connectors alternate, every connector joins lanes.
        assert conns and all(m.lanes[o].is_connector for ln in lanes for o in ln.outgoing)
        assert all(not m.lanes[o].is_connector for c in conns for o in (*c.incoming, *c.outgoing))
        assert sum(bool(c.incoming) and bool(c.outgoing) for c in conns) > 0.8 * len(conns)
        # Speed limits everywhere (Waymo's own where given, defaults elsewhere).
        assert all(ln.speed_limit_mps is not None and ln.speed_limit_mps > 0
                   for ln in m.lanes.values())
        # Roadblocks group several lanes; roadblock connectors alternate with roadblocks.
        assert max(len(rb.lane_ids) for rb in m.roadblocks.values() if not rb.is_connector) >= 3
        for rb in m.roadblocks.values():
            assert all(m.roadblocks[o].is_connector != rb.is_connector for o in rb.outgoing)
        # Tracks: vehicles and pedestrians with finite valid states.
        types = set(s.tracks.types.tolist())
        assert {ObjectType.VEHICLE, ObjectType.PEDESTRIAN} <= types
        # Traffic lights: 8 controlled lanes in each scene, on signalised connectors.
        tl = s.traffic_lights
        assert len(tl.connector_ids) == 8
        assert all(m.lanes[c].is_connector and m.lanes[c].has_traffic_light
                   for c in tl.connector_ids)
        assert set(np.unique(tl.status).tolist()) <= {int(x) for x in TrafficLightStatus}
        assert m.areas[Layer.CROSSWALK] and m.areas[Layer.INTERSECTION]
        # Route: connected roadblocks, the first containing the ego at iteration 0.
        route = s.route_roadblock_ids
        assert len(route) >= 3
        assert all(b in m.roadblocks[a].outgoing for a, b in itertools.pairwise(route))
        x, y = s.initial_ego_state[:2]
        assert any(rid in route for rid in m.objects_at_point(Layer.ROADBLOCK, x, y)
                   + m.objects_at_point(Layer.ROADBLOCK_CONNECTOR, x, y))


def test_waymo_lights_reflect_logged_states(waymo: list[Scenario]) -> None:
    first, second = waymo
    assert (first.traffic_lights.status == TrafficLightStatus.RED).any()
    assert (second.traffic_lights.status == TrafficLightStatus.GREEN).all()


def test_ego_is_rear_axle_and_kinematically_consistent(waymo: list[Scenario]) -> None:
    path = shared_data_dir("scenarionet") / "waymo_2a1e44d405a6833f.pkl.gz"
    raw = safe_load_file(path)
    sdc = raw["tracks"][raw["metadata"]["sdc_id"]]["state"]
    s = waymo[0]
    e = s.ego_states
    centre = s.vehicle.rear_axle_to_center(e[:, :3])
    np.testing.assert_allclose(centre[:, :2], sdc["position"][:91, :2], atol=1e-3)
    speed = np.hypot(*sdc["velocity"][:91].T)
    assert np.median(np.abs(e[:, EgoIndex.VELOCITY_X] - speed)) < 0.2
    assert np.all(np.abs(e[:, EgoIndex.VELOCITY_Y]) < 1.0)
    dh = wrap_angle(np.diff(e[:, EgoIndex.HEADING])) / 0.1
    assert np.median(np.abs(e[1:-1, EgoIndex.ANGULAR_VELOCITY] - dh[1:])) < 0.05
    v = e[:, EgoIndex.VELOCITY_X]
    steer = np.arctan(s.vehicle.wheel_base_m * e[:, EgoIndex.ANGULAR_VELOCITY] / v)
    np.testing.assert_allclose(e[:, EgoIndex.STEERING_ANGLE], steer, atol=1e-9)
    assert np.all(np.abs(e[:, EgoIndex.ACCELERATION_X]) < 4.0)


@pytest.mark.parametrize("pattern", ["waymo_*.pkl.gz", "nuscenes_*.pkl.gz"])
def test_logged_ego_stays_on_the_drivable_area_in_the_driving_direction(pattern: str) -> None:
    """Tracks and map line up: computed directly from the map."""
    for path in _files(pattern):
        s = imported(path)[0][0]
        m, e = s.map, s.ego_states
        centre = s.vehicle.rear_axle_to_center(e[:, :3])
        corners = box_corners(centre, s.vehicle.length_m, s.vehicle.width_m).reshape(-1, 2)
        on_lane = np.array([bool(a or b) for a, b in zip(
            m.objects_at_points(Layer.LANE, corners),
            m.objects_at_points(Layer.LANE_CONNECTOR, corners), strict=True)])
        near = m.distance_to_drivable_area(corners) < 0.3
        drivable = (on_lane | near).reshape(-1, 4).all(axis=1).mean()
        agree = []
        for (x, y, h), lane_ids, conn_ids in zip(
                centre, m.objects_at_points(Layer.LANE, centre[:, :2]),
                m.objects_at_points(Layer.LANE_CONNECTOR, centre[:, :2]), strict=True):
            errors = [abs(float(wrap_angle(b.interpolate(b.project(np.array([x, y])))[2] - h)))
                      for b in (m.lanes[i].baseline for i in (*lane_ids, *conn_ids))]
            agree.append(bool(errors) and min(errors) < np.pi / 4)
        assert drivable >= 0.9, f"{path.name}: drivable-area fraction {drivable:.2f}"
        assert np.mean(agree) >= 0.9, f"{path.name}: driving-direction fraction {np.mean(agree)}"
        # And with the nuPlan metrics on a log-replay history.
        ev = evaluate_history(log_replay_history(s), s)
        assert ev.metric_score("drivable_area_compliance") >= 0.9
        assert ev.metric_score("driving_direction_compliance") >= 0.9


def test_windows_of_requested_length() -> None:
    path = shared_data_dir("scenarionet") / "nuscenes_scene-0103.pkl.gz"
    cfg = ScenarioNetConfig(window=WindowConfig(duration_s=5.0, stride_s=5.0))
    scenarios = import_scenarionet_file(path, cfg)
    assert len(scenarios) == 3  # 196 samples: iteration 0 at 2 s, 7 s, 12 s
    assert [s.num_iterations for s in scenarios] == [50, 50, 50]
    assert scenarios[0].map is scenarios[1].map
    assert scenarios[1].time_us[scenarios[1].num_history] == 7_000_000
    assert len({s.token for s in scenarios}) == 3


def test_scenario_file_round_trip(tmp_path: Path) -> None:
    s = imported(shared_data_dir("scenarionet") / "waymo_c403d5992cab9e0.pkl.gz")[0][0]
    back = load_scenario(save_scenario(s, tmp_path / f"{s.token}.scn.npz"))
    assert scenario_equal(s, back)


# --------------------------------------------------------------------------------- bad input
def _tiny_description() -> dict:
    """A minimal nuScenes-like description: two lanes end to end, no connectivity."""
    t = 40
    x = np.linspace(0, 39, t)
    ego = {"type": "VEHICLE", "state": {
        "position": np.column_stack([x, np.zeros(t), np.zeros(t)]), "heading": np.zeros(t),
        "velocity": np.column_stack([np.full(t, 10.0), np.zeros(t)]), "valid": np.ones(t),
        "length": np.full(t, 4.5), "width": np.full(t, 2.0)}, "metadata": {}}
    lane = {"type": "LANE_SURFACE_STREET"}
    return {
        "id": "tiny", "version": "test", "length": t,
        "metadata": {"sdc_id": "ego", "dataset": "synthetic", "ts": np.arange(t) * 0.1},
        "tracks": {"ego": ego},
        "dynamic_map_states": {},
        "map_features": {
            "a": {**lane, "polyline": np.column_stack([np.linspace(-20, 20, 41), np.zeros(41)])},
            "b": {**lane, "polyline": np.column_stack([np.linspace(20, 60, 41), np.zeros(41)])},
        },
    }


def test_inferred_connectivity_and_defaults() -> None:
    (s,) = scenarios_from_description(_tiny_description())
    m = s.map
    # a -> joint connector -> b, inferred from the touching end points.
    assert m.lanes["a"].outgoing and m.lanes[m.lanes["a"].outgoing[0]].outgoing == ("b",)
    assert m.lanes["a"].speed_limit_mps == pytest.approx(50 / 3.6)
    assert s.num_history == 20 and s.num_iterations == 20
    assert s.tracks.num_tracks == 0


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d.pop("map_features"), "map_features"),
    (lambda d: d["metadata"].update(sdc_id="nobody"), "sdc_id"),
    (lambda d: d.update(map_features={}), "no lanes"),
    (lambda d: d["tracks"]["ego"]["state"].update(heading=np.zeros(3)), "heading"),
])
def test_malformed_descriptions_name_the_problem(mutate, needle: str, tmp_path: Path) -> None:
    d = _tiny_description()
    mutate(d)
    path = tmp_path / "bad.pkl"
    path.write_bytes(pickle.dumps(d))
    with pytest.raises(ScenarioImportError) as err:
        import_scenarionet_file(path)
    assert needle in str(err.value) and "bad.pkl" in str(err.value)


def test_unreadable_and_unsafe_files(tmp_path: Path) -> None:
    truncated = tmp_path / "truncated.pkl.gz"
    truncated.write_bytes(gzip.compress(pickle.dumps(_tiny_description()))[:200])
    garbage = tmp_path / "garbage.pkl"
    garbage.write_bytes(os.urandom(64))

    class Evil:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return (os.system, ("echo pwned",))

    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps({"tracks": Evil()}))
    for path, needle in ((truncated, "readable"), (garbage, "readable"), (evil, "unsafe")):
        with pytest.raises(ScenarioImportError) as err:
            import_scenarionet_file(path)
        assert needle in str(err.value) and path.name in str(err.value)


def test_nuscenes_ego_is_logged_at_the_rear_axle() -> None:
    """In turns a rear-axle point has no lateral velocity; a point d ahead has d * yaw rate."""
    s = imported(shared_data_dir("scenarionet") / "nuscenes_scene-0061.pkl.gz")[0][0]
    assert s.metadata["ego_logged_at"] == "rear_axle"
    e = s.ego_states
    turning = np.abs(e[:, EgoIndex.ANGULAR_VELOCITY]) > 0.1
    assert turning.sum() > 20
    ratio = np.median(e[turning, EgoIndex.VELOCITY_Y] / e[turning, EgoIndex.ANGULAR_VELOCITY])
    assert abs(ratio) < 0.3  # vs about -1.46 m had the centre been moved back to a rear axle


def test_descriptions_with_defaultdicts_import(tmp_path: Path) -> None:
    """Real ScenarioNet files (the Waymo converter's) hold defaultdicts; they load as data."""
    import collections

    d = _tiny_description()
    d["map_features"] = collections.defaultdict(dict, d["map_features"])
    d["metadata"] = collections.defaultdict(list, d["metadata"])
    d["dynamic_map_states"] = collections.defaultdict(None)
    path = tmp_path / "dd.pkl.gz"
    path.write_bytes(gzip.compress(pickle.dumps(d, protocol=4)))
    (s,) = import_scenarionet_file(path)
    assert s.metadata["scenario_id"] == "tiny" and "a" in s.map.lanes


def test_pickle_bomb_file_is_a_named_import_error(tmp_path: Path) -> None:
    path = tmp_path / "bomb.pkl"
    path.write_bytes(b"cbuiltins\nbytearray\nJ\x00\x2f\x68\x59\x85R.")  # bytearray(1.5e9)
    with pytest.raises(ScenarioImportError) as err:
        import_scenarionet_file(path)
    assert "bomb.pkl" in str(err.value) and "max_call_bytes" in str(err.value)


@pytest.mark.parametrize("name,scenario_type", [
    ("nuscenes_scene-0553", "stationary"),  # the ego stands still for the whole log
    ("nuscenes_scene-0061", "starting_left_turn"),  # it turns left through a junction
])
def test_scenario_types_from_the_log(name: str, scenario_type: str) -> None:
    s = imported(shared_data_dir("scenarionet") / f"{name}.pkl.gz")[0][0]
    assert s.scenario_type == scenario_type
    untyped = import_scenarionet_file(shared_data_dir("scenarionet") / f"{name}.pkl.gz",
                                      ScenarioNetConfig(derive_types=False))[0]
    assert untyped.scenario_type == "unknown" and "scenario_tags" not in untyped.metadata


def _long_description(seconds: float) -> dict:
    """A Waymo-shaped synthetic log of ``seconds`` at 10 Hz, with defaultdicts as the
    ScenarioNet converters write them: the ego drives 10 m/s along a 400 m road."""
    import collections

    t = round(seconds * 10) + 1
    d = _tiny_description()
    x = np.linspace(0, 10 * seconds, t)
    d["tracks"]["ego"]["state"] = {
        "position": np.column_stack([x, np.zeros(t), np.zeros(t)]), "heading": np.zeros(t),
        "velocity": np.column_stack([np.full(t, 10.0), np.zeros(t)]), "valid": np.ones(t),
        "length": np.full(t, 4.8), "width": np.full(t, 2.0)}
    d["metadata"] = collections.defaultdict(list, {**d["metadata"], "dataset": "waymo",
                                                   "ts": np.arange(t) * 0.1})
    lane = {"type": "LANE_SURFACE_STREET"}
    d["map_features"] = collections.defaultdict(dict, {
        "a": {**lane, "polyline": np.column_stack([np.linspace(-20, 200, 221), np.zeros(221)])},
        "b": {**lane, "polyline": np.column_stack([np.linspace(200, 420, 221), np.zeros(221)])},
    })
    d["length"] = t
    return d


def test_a_20_s_log_becomes_15_s_scenarios(tmp_path: Path) -> None:
    path = tmp_path / "waymo_20s.pkl.gz"
    path.write_bytes(gzip.compress(pickle.dumps(_long_description(20.0), protocol=4)))
    (one,) = import_scenarionet_file(path)  # default: one 15 s scenario from the log start
    assert (one.num_history, one.num_iterations) == (20, 150)
    split = import_scenarionet_file(path, ScenarioNetConfig(window=WindowConfig(split=True)))
    assert [(s.num_history, s.num_iterations) for s in split] == [(20, 150), (20, 150)]
    assert [s.token for s in split] == ["tiny-w0", "tiny-w1"]
    # Together they cover the log after the first 2 s of history but its last second.
    assert split[0].time_us[20] == 2_000_000 and split[1].time_us[-1] == 19_000_000
    assert all(s.metadata["expert_corners_in_drivable_area"] == 1.0 for s in split)
    assert all(s.scenario_type == (s.metadata["scenario_tags"] or ["unknown"])[0] for s in split)


@pytest.mark.parametrize("samples,windows", [(170, 1), (190, 1), (191, 2), (201, 2), (330, 2),
                                             (480, 3), (600, 4)])
def test_split_windows_cover_the_log(samples: int, windows: int) -> None:
    from llm_assist.scenarios.importers.windows import plan_windows

    got = plan_windows(samples, WindowConfig(split=True))
    assert len(got) == windows
    assert all(w.num_iterations == 150 and w.num_history == 20 for w in got)
    assert got[0].iteration0 == 20
    assert all(b.iteration0 - a.iteration0 <= 150 for a, b in itertools.pairwise(got))
    if windows > 1:  # the last second is left out (and at most one more)
        assert 10 <= samples - got[-1].stop <= 20
