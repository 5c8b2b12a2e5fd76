"""nuPlan importer on a small log database and GeoPackage map written in the documented schema."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import shapely

from llm_assist.core.indices import EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.geopackage import (
    GeoPackageError,
    UtmZone,
    decode_geometry,
    encode_geometry,
    lonlat_to_utm,
)
from llm_assist.scenarios.importers.nuplan_db import (
    NuPlanConfig,
    NuPlanLog,
    find_map_file,
    import_nuplan,
    read_token_list,
)
from llm_assist.scenarios.importers.nuplan_map import NuPlanMapSource
from llm_assist.world.map import Layer
from llm_assist.world.scenario import Scenario
from tests.importers import nuplan_fixtures as fx

# (EPSG, lon, lat) -> (E, N) computed with PROJ (pyproj 3, always_xy) for reference.
UTM_REFERENCE = [
    (32617, -(79 + 23 / 60 + 13.7 / 3600), 43 + 38 / 60 + 33.24 / 3600, 630084.3105, 4833438.5488),
    (32611, -115.1728, 36.1147, 664450.9751, 3998216.3353),
    (32619, -71.0589, 42.3601, 330448.1065, 4691812.0595),
    (32617, -79.9959, 40.4406, 585156.9623, 4477145.4200),
    (32648, 103.787, 1.2995, 365047.8136, 143666.4429),
    (32611, -114.2, 36.9, 749486.8160, 4087441.0435),
]


@pytest.fixture(scope="module")
def fixture(tmp_path_factory: pytest.TempPathFactory) -> fx.NuPlanFixture:
    return fx.write_fixture(tmp_path_factory.mktemp("nuplan"))


@pytest.fixture(scope="module")
def scenario(fixture: fx.NuPlanFixture) -> Scenario:
    out = list(import_nuplan([fixture.db], fixture.maps_root))
    assert len(out) == 1 and isinstance(out[0], Scenario)
    return out[0]


# ------------------------------------------------------------------------------ geopackage
@pytest.mark.parametrize("epsg,lon,lat,east,north", UTM_REFERENCE)
def test_utm_projection_matches_proj(epsg: int, lon: float, lat: float, east: float,
                                     north: float) -> None:
    e, n = lonlat_to_utm(lon, lat, UtmZone.from_epsg(f"EPSG:{epsg}"))
    assert abs(float(e) - east) < 1e-3 and abs(float(n) - north) < 1e-3


def test_utm_zone_parsing_and_round_trip() -> None:
    zone = UtmZone.from_epsg("epsg:32611")
    assert (zone.number, zone.central_meridian_deg, zone.epsg) == (11, -117.0, 32611)
    assert UtmZone.from_epsg(32648).central_meridian_deg == 105.0
    with pytest.raises(GeoPackageError):
        UtmZone.from_epsg("EPSG:4326")
    en = fx.local_to_utm(np.array([[0.0, 0.0], [100.0, -50.0]]))
    lon, lat = fx.utm_to_lonlat(en[:, 0], en[:, 1])
    e, n = lonlat_to_utm(lon, lat, zone)
    np.testing.assert_allclose(np.column_stack([e, n]), en, atol=1e-3)


@pytest.mark.parametrize("envelope", [0, 1, 2, 4])
def test_geometry_blobs_decode(envelope: int) -> None:
    geom = shapely.Polygon([(0, 0), (1, 0), (1, 2)])
    assert decode_geometry(fx.gpkg_blob(geom, envelope)).equals(geom)
    assert decode_geometry(encode_geometry(geom, 4326)).equals(geom)
    assert decode_geometry(None) is None
    with pytest.raises(GeoPackageError):
        decode_geometry(b"XX" + fx.gpkg_blob(geom)[2:])
    with pytest.raises(GeoPackageError):
        decode_geometry(fx.gpkg_blob(geom)[:12])
    empty = bytearray(fx.gpkg_blob(geom))
    empty[3] |= 0b1_0000
    assert decode_geometry(bytes(empty)) is None


# ------------------------------------------------------------------------------------ map
def test_map_lane_graph_as_the_devkit_builds_it(fixture: fx.NuPlanFixture) -> None:
    src = NuPlanMapSource.load(fixture.gpkg, map_name=fixture.map_name)
    assert src.zone.epsg == 32611
    m = src.build()
    lanes = {k: v for k, v in m.lanes.items() if not v.is_connector}
    assert set(lanes) == {"1", "2", "3", "4"} and set(m.lanes) - set(lanes) == {"11", "12"}
    # Lanes: outgoing = connectors leaving them (exit_lane_fid), incoming = entering ones.
    assert m.lanes["1"].outgoing == ("11",) and m.lanes["3"].incoming == ("11",)
    assert m.lanes["2"].outgoing == ("12",) and m.lanes["4"].incoming == ("12",)
    # Connectors: [exit lane] -> [entry lane], their lane-group connector, the light.
    c = m.lanes["11"]
    assert (c.incoming, c.outgoing, c.roadblock_id) == (("1",), ("3",), "31")
    assert c.has_traffic_light and c.stop_line_ids == ("41",) and not m.lanes["12"].has_traffic_light
    assert m.areas[Layer.STOP_LINE]["41"].kind == "TRAFFIC_LIGHT"
    # Roadblocks ordered by lane_index, with roadblock-connector edges.
    assert m.roadblocks["21"].lane_ids == ("1", "2") and m.lanes["2"].index == 1
    assert m.roadblocks["21"].outgoing == ("31",) and m.roadblocks["22"].incoming == ("31",)
    rbc = m.roadblocks["31"]
    assert rbc.is_connector and rbc.lane_ids == ("11", "12") and rbc.intersection_id == "51"
    assert (rbc.incoming, rbc.outgoing) == (("21",), ("22",))
    assert m.lanes["1"].speed_limit_mps == 15.0 and m.lanes["3"].speed_limit_mps is None
    assert set(m.areas[Layer.ROAD_SEGMENT]) == {"71", "72"} and "61" in m.areas[Layer.CROSSWALK]
    # Projection: local points land in the right UTM polygons; boundaries follow the lane.
    mid = fx.local_to_utm(np.array([[25.0, -1.75], [55.0, 1.75]]))
    assert m.objects_at_point(Layer.LANE, *mid[0]) == ["2"]
    assert m.objects_at_point(Layer.LANE_CONNECTOR, *mid[1]) == ["11"]
    lane = m.lanes["1"]
    assert np.hypot(*(lane.left_boundary.xy[0] - lane.baseline.xy[0])) < 2.0
    assert lane.polygon.area == pytest.approx(50 * fx.LANE_WIDTH_M, rel=1e-4)
    # Cropping keeps whole roadblocks and drops edges leaving the crop.
    far = fx.local_to_utm(np.array([[100.0, 0.0]]))[0]
    crop = src.build((far[0] - 5, far[1] - 5, far[0] + 5, far[1] + 5))
    assert set(crop.roadblocks) == {"22"} and crop.lanes["3"].incoming == ()


def test_bad_map_files(tmp_path: Path) -> None:
    (tmp_path / "junk.gpkg").write_bytes(b"not sqlite at all" * 10)
    with pytest.raises(ScenarioImportError, match=r"junk\.gpkg"):
        NuPlanMapSource.load(tmp_path / "junk.gpkg")
    con = sqlite3.connect(tmp_path / "empty.gpkg")
    con.execute("CREATE TABLE gpkg_geometry_columns (table_name, column_name, srs_id)")
    con.commit()
    con.close()
    with pytest.raises(ScenarioImportError, match="missing layers"):
        NuPlanMapSource.load(tmp_path / "empty.gpkg")
    with pytest.raises(ScenarioImportError, match="not found"):
        NuPlanMapSource.load(tmp_path / "missing.gpkg")


def test_find_map_file(fixture: fx.NuPlanFixture) -> None:
    assert find_map_file(fixture.maps_root, fixture.map_name) == fixture.gpkg
    assert find_map_file(fixture.gpkg, "anything") == fixture.gpkg
    with pytest.raises(ScenarioImportError, match="sg-one-north"):
        find_map_file(fixture.maps_root, "sg-one-north")


# ------------------------------------------------------------------------------- database
def test_candidates_follow_the_reference_filters(fixture: fx.NuPlanFixture) -> None:
    with NuPlanLog(fixture.db) as log:
        assert log.map_version == fixture.map_name
        # Frame 400 (scene 2) only: scene 3 has no goal, scenes 0, 1, 4, 5 are not valid.
        (cand,) = log.candidates()
        assert cand.token == fixture.tagged_token and cand.timestamp_us == fixture.anchor_us
        assert cand.scenario_type == "stationary_in_traffic"  # MAX of the frame's two tags
        loose = log.candidates(config=NuPlanConfig(remove_invalid_goals=False))
        assert [c.scenario_type for c in loose] == ["stationary_in_traffic", "changing_lane"]
        assert log.candidates(types=["changing_lane"]) == []
        only = log.candidates(types=["following_lane_with_lead"])
        assert [c.scenario_type for c in only] == ["following_lane_with_lead"]
        assert log.candidates(tokens=[fx.token(7, 450).hex()]) == []
        assert len(log.candidates(tokens=[fixture.tagged_token])) == 1


def test_scenario_window_ego_and_mission(scenario: Scenario, fixture: fx.NuPlanFixture) -> None:
    s = scenario
    assert s.token == fixture.tagged_token and s.scenario_type == "stationary_in_traffic"
    assert (s.num_history, s.num_iterations) == (20, 151)
    t0 = s.time_us[s.num_history]
    assert t0 == fixture.anchor_us - 3_000_000
    assert s.time_us[-1] == fixture.anchor_us + 12_000_000
    np.testing.assert_array_equal(np.diff(s.time_us), 100_000)  # lidar_pc times, not ego_pose's
    # Rear-axle pose (yaw from the quaternion), body-frame velocity, devkit zeros.
    t_rel = (s.time_us - fx.LOG_START_US) / 1e6
    expected = fx.local_to_utm(np.array([fx.ego_local(t) for t in t_rel]))
    np.testing.assert_allclose(s.ego_states[:, :2], expected, atol=1e-6)
    np.testing.assert_allclose(s.ego_states[:, EgoIndex.HEADING], fx.ROTATION_RAD, atol=1e-12)
    np.testing.assert_allclose(s.ego_states[:, EgoIndex.VELOCITY_X], fx.EGO_SPEED_MPS)
    np.testing.assert_allclose(s.ego_states[:, EgoIndex.ACCELERATION_X], 0.05)
    assert not s.ego_states[:, EgoIndex.STEERING_ANGLE:].any()
    assert s.route_roadblock_ids == ("21", "31", "22")
    goal = fx.local_to_utm(np.array(fx.ego_local(401 * fx.FRAME_US / 1e6)))[0]
    np.testing.assert_allclose(s.mission_goal, [*goal, fx.ROTATION_RAD], atol=1e-6)


def test_scenario_objects_and_lights(scenario: Scenario) -> None:
    tr = scenario.tracks
    assert tr.num_tracks == 3 and tr.valid.all()
    assert tr.types.tolist() == [ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.TRAFFIC_CONE]
    lead = tr.states[:, 0]
    ego_centre = scenario.vehicle.rear_axle_to_center(scenario.ego_states[:, :3])
    gap = np.hypot(*(lead[:, :2] - scenario.ego_states[:, :2]).T)
    np.testing.assert_allclose(gap, 15.0, atol=1e-6)
    assert ego_centre.shape == (171, 3)
    np.testing.assert_allclose(lead[:, 5:7] @ [math.cos(fx.ROTATION_RAD),
                                               math.sin(fx.ROTATION_RAD)], fx.EGO_SPEED_MPS)
    tl = scenario.traffic_lights
    assert tl.connector_ids == ("11", "12")  # connector 999 is not in the map
    assert (tl.status[:, 0] == TrafficLightStatus.GREEN).all()
    assert (tl.status[:, 1] == TrafficLightStatus.RED).all()


def test_logged_ego_replay_is_compliant(scenario: Scenario) -> None:
    from llm_assist.metrics.evaluate import evaluate_history
    from tests.importers.replay import log_replay_history

    ev = evaluate_history(log_replay_history(scenario), scenario)
    assert ev.metric_score("drivable_area_compliance") == 1.0
    assert ev.metric_score("driving_direction_compliance") == 1.0


def test_derived_dynamics_option(fixture: fx.NuPlanFixture) -> None:
    cfg = NuPlanConfig(logged_dynamics="derived", history_samples=5)
    (s,) = list(import_nuplan([fixture.db], fixture.maps_root, config=cfg))
    assert isinstance(s, Scenario) and s.num_history == 5
    assert np.allclose(s.ego_states[:, EgoIndex.ANGULAR_VELOCITY], 0.0, atol=1e-6)


def test_val14_token_list(tmp_path: Path, fixture: fx.NuPlanFixture) -> None:
    yaml = tmp_path / "val14_split.yaml"
    yaml.write_text(
        "_target_: nuplan.planning.scenario_builder.scenario_filter.ScenarioFilter\n"
        "_convert_: 'all'\n"
        "scenario_types: null\n"
        "scenario_tokens:\n"
        f"  - '{fixture.tagged_token}'\n"
        "  - 'ffffffffffffffff'\n"
        f"  - \"{fixture.tagged_token}\"\n"
        "log_names: ${splitter.log_splits.val}\n"
        "map_names: null  # 0123456789abcdef is not a token here\n")
    tokens = read_token_list(yaml)
    assert tokens == [fixture.tagged_token, "ffffffffffffffff"]
    out = list(import_nuplan([fixture.db], fixture.maps_root, tokens=tokens))
    assert [s.token for s in out if isinstance(s, Scenario)] == [fixture.tagged_token]
    plain = tmp_path / "tokens.txt"
    plain.write_text("ffffffffffffffff\n")
    assert list(import_nuplan([fixture.db], fixture.maps_root, tokens=read_token_list(plain))) == []
    (tmp_path / "none.yaml").write_text("scenario_tokens: []\n")
    with pytest.raises(ScenarioImportError, match="no scenario tokens"):
        read_token_list(tmp_path / "none.yaml")


def test_bad_logs_are_reported_not_raised(tmp_path: Path, fixture: fx.NuPlanFixture) -> None:
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"\x00" * 300)
    con = sqlite3.connect(tmp_path / "partial.db")
    con.execute("CREATE TABLE log (token BLOB)")
    con.commit()
    con.close()
    out = list(import_nuplan([junk, tmp_path / "partial.db", fixture.db], fixture.maps_root))
    errors = [o for o in out if isinstance(o, ScenarioImportError)]
    assert len(errors) == 2 and len(out) == 3
    assert any("missing tables" in str(e) and "partial.db" in str(e) for e in errors)
    assert any("junk.db" in str(e) for e in errors)
