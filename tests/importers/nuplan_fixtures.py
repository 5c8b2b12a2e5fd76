"""A tiny nuPlan log database and GeoPackage map, written in the documented schema.

The map is a two-lane road (lanes drive along +x in a local frame) with a signalised lane-group
connector in the middle, rotated by ``ROTATION_RAD`` and placed in Las Vegas' UTM zone 11N, then
stored in EPSG:4326 lon/lat (converted with the inverse Krueger series written here, independent
of the importer's forward projection). The log holds 40 s of 20 Hz MergedPointCloud frames in six
scenes, an ego driving the right lane at 2.5 m/s, a lead vehicle, a pedestrian, a cone, traffic
light rows and scenario tags.
"""

from __future__ import annotations

import math
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

ZONE_CENTRAL_MERIDIAN_DEG = -117.0
ORIGIN_EN = (664_400.0, 3_999_000.0)
ROTATION_RAD = math.radians(30.0)
LANE_WIDTH_M = 3.5
EGO_SPEED_MPS = 2.5
FRAME_US = 50_000
LOG_START_US = 1_620_000_000_000_000
NUM_FRAMES = 800  # 40 s at 20 Hz
NUM_SCENES = 6

LANES = {1: (21, 0, 1.75, 0.0, 50.0), 2: (21, 1, -1.75, 0.0, 50.0),
         3: (22, 0, 1.75, 60.0, 110.0), 4: (22, 1, -1.75, 60.0, 110.0)}
"""lane fid -> (lane group, lane_index, lateral y, x start, x end)."""
CONNECTORS = {11: (1, 3, 1.75), 12: (2, 4, -1.75)}
"""connector fid -> (exit lane, entry lane, lateral y); both in lane-group connector 31."""
SIGNALISED_CONNECTOR = 11
STOP_POLYGON = 41


def token(kind: int, i: int) -> bytes:
    """A deterministic 8-byte token."""
    return struct.pack(">HIH", kind, i, 0xBEEF)


def local_to_utm(xy: np.ndarray) -> np.ndarray:
    """Local road frame -> UTM (rotate, then shift to the origin)."""
    c, s = math.cos(ROTATION_RAD), math.sin(ROTATION_RAD)
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([ORIGIN_EN[0] + c * pts[:, 0] - s * pts[:, 1],
                            ORIGIN_EN[1] + s * pts[:, 0] + c * pts[:, 1]])


def utm_to_lonlat(east: np.ndarray, north: np.ndarray,
                  central_meridian_deg: float = ZONE_CENTRAL_MERIDIAN_DEG
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Inverse transverse Mercator (Krueger's series, WGS84, northern hemisphere)."""
    a, f, k0 = 6_378_137.0, 1 / 298.257223563, 0.9996
    n = f / (2 - f)
    big_a = a / (1 + n) * (1 + n**2 / 4 + n**4 / 64)
    beta = (n / 2 - 2 * n**2 / 3 + 37 * n**3 / 96, n**2 / 48 + n**3 / 15, 17 * n**3 / 480)
    delta = (2 * n - 2 * n**2 / 3 - 2 * n**3, 7 * n**2 / 3 - 8 * n**3 / 5, 56 * n**3 / 15)
    xi = np.asarray(north, dtype=np.float64) / (k0 * big_a)
    eta = (np.asarray(east, dtype=np.float64) - 500_000.0) / (k0 * big_a)
    xi_p, eta_p = xi.copy(), eta.copy()
    for j, b in enumerate(beta, start=1):
        xi_p -= b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        eta_p -= b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    chi = np.arcsin(np.sin(xi_p) / np.cosh(eta_p))
    phi = chi.copy()
    for j, d in enumerate(delta, start=1):
        phi += d * np.sin(2 * j * chi)
    lam = np.arctan2(np.sinh(eta_p), np.cos(xi_p))
    return central_meridian_deg + np.rad2deg(lam), np.rad2deg(phi)


def _to_lonlat(geom: shapely.Geometry) -> shapely.Geometry:
    def tf(coords: np.ndarray) -> np.ndarray:
        en = local_to_utm(coords)
        lon, lat = utm_to_lonlat(en[:, 0], en[:, 1])
        return np.column_stack([lon, lat])

    return shapely.transform(geom, tf)


def gpkg_blob(geom: shapely.Geometry, envelope: int = 0) -> bytes:
    """GeoPackage binary: 'GP', version 0, flags (little endian + envelope code), srs 4326."""
    flags = 0b1 | (envelope << 1)
    head = b"GP" + bytes([0, flags]) + struct.pack("<i", 4326)
    minx, miny, maxx, maxy = geom.bounds
    env = {0: (), 1: (minx, maxx, miny, maxy), 2: (minx, maxx, miny, maxy, 0.0, 0.0),
           4: (minx, maxx, miny, maxy, 0.0, 0.0, 0.0, 0.0)}[envelope]
    return head + struct.pack(f"<{len(env)}d", *env) + shapely.to_wkb(geom, byte_order=1)


def _rect(x0: float, x1: float, y0: float, y1: float) -> shapely.Polygon:
    return shapely.box(x0, y0, x1, y1)


@dataclass(frozen=True)
class NuPlanFixture:
    """Paths and facts of the generated files."""

    db: Path
    gpkg: Path
    maps_root: Path
    map_name: str
    tagged_token: str
    anchor_us: int


def write_gpkg(path: Path) -> None:
    """The map GeoPackage (EPSG:4326 layers, ``meta.projectedCoordSystem = EPSG:32611``)."""
    con = sqlite3.connect(path)
    con.executescript("""
        CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY,
            organization TEXT, organization_coordsys_id INTEGER, definition TEXT, description TEXT);
        CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT, identifier TEXT,
            description TEXT, last_change TEXT, min_x REAL, min_y REAL, max_x REAL, max_y REAL,
            srs_id INTEGER);
        CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT,
            geometry_type_name TEXT, srs_id INTEGER, z INTEGER, m INTEGER);
        CREATE TABLE meta (key TEXT, value TEXT);
    """)
    con.execute("INSERT INTO gpkg_spatial_ref_sys VALUES ('WGS 84', 4326, 'EPSG', 4326, "
                "'GEOGCS[\"WGS 84\"]', '')")
    con.executemany("INSERT INTO meta VALUES (?, ?)", [
        ("projectedCoordSystem", "EPSG:32611"), ("geographicCoordSystem", "epsg:4326")])

    def layer(name: str, gtype: str, cols: str, rows: list[tuple], envelope: int = 0) -> None:
        con.execute(f"CREATE TABLE {name} (fid INTEGER PRIMARY KEY, geom BLOB{cols})")
        con.execute("INSERT INTO gpkg_contents (table_name, data_type, srs_id) VALUES (?, ?, ?)",
                    (name, "features", 4326))
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', ?, 4326, 0, 0)",
                    (name, gtype))
        for fid, geom, *attrs in rows:
            blob = gpkg_blob(_to_lonlat(geom), envelope)
            con.execute(f"INSERT INTO {name} VALUES ({','.join('?' * (2 + len(attrs)))})",
                        (fid, blob, *attrs))

    half = LANE_WIDTH_M / 2
    lane_rows, base_rows, boundary_rows = [], [], []
    bfid = 100
    for fid, (group, index, y, x0, x1) in LANES.items():
        left, right = bfid, bfid + 1
        bfid += 2
        # Boundaries stored against the driving direction, to test orientation handling.
        boundary_rows.append((left, shapely.LineString([(x1, y + half), (x0, y + half)])))
        boundary_rows.append((right, shapely.LineString([(x0, y - half), (x1, y - half)])))
        lane_rows.append((fid, _rect(x0, x1, y - half, y + half), fid, group, index,
                          15.0 if group == 21 else None, left, right))
        base_rows.append((200 + fid, shapely.LineString([(x0, y), (x0 + 25, y), (x1, y)]),
                          float(fid), None))
    conn_rows, conn_poly_rows = [], []
    for fid, (exit_lane, entry_lane, y) in CONNECTORS.items():
        line = shapely.LineString([(50.0, y), (55.0, y), (60.0, y)])
        conn_rows.append((fid, line, exit_lane, entry_lane, 31, 51, 10.0,
                          str(STOP_POLYGON) if fid == SIGNALISED_CONNECTOR else ""))
        conn_poly_rows.append((300 + fid, _rect(50.0, 60.0, y - half, y + half), fid))
        base_rows.append((200 + fid, line, None, float(fid)))
    layer("lanes_polygons", "POLYGON", ", lane_fid INTEGER, lane_group_fid INTEGER, lane_index "
          "INTEGER, speed_limit_mps REAL, left_boundary_fid INTEGER, right_boundary_fid INTEGER",
          lane_rows, envelope=1)
    layer("lane_connectors", "LINESTRING", ", exit_lane_fid INTEGER, entry_lane_fid INTEGER, "
          "lane_group_connector_fid INTEGER, intersection_fid INTEGER, speed_limit_mps REAL, "
          "traffic_light_stop_line_fids TEXT", conn_rows)
    layer("gen_lane_connectors_scaled_width_polygons", "POLYGON", ", lane_connector_fid INTEGER",
          conn_poly_rows, envelope=2)
    layer("baseline_paths", "LINESTRING", ", lane_fid REAL, lane_connector_fid REAL", base_rows,
          envelope=4)
    layer("boundaries", "LINESTRING", ", boundary_type_fid INTEGER",
          [(f, g, 0) for f, g in boundary_rows])
    layer("lane_groups_polygons", "POLYGON", "", [(21, _rect(0, 50, -3.5, 3.5)),
                                                  (22, _rect(60, 110, -3.5, 3.5))])
    layer("lane_group_connectors", "POLYGON", ", from_lane_group_fid INTEGER, to_lane_group_fid "
          "INTEGER, intersection_fid INTEGER", [(31, _rect(50, 60, -3.5, 3.5), 21, 22, 51)])
    layer("intersections", "POLYGON", ", intersection_type_fid INTEGER",
          [(51, _rect(50, 60, -3.5, 3.5), 1)])
    layer("stop_polygons", "POLYGON", ", stop_polygon_type_fid INTEGER",
          [(STOP_POLYGON, _rect(50.0, 51.0, 0.0, 3.5), 2)])
    layer("crosswalks", "POLYGON", "", [(61, _rect(61, 64, -3.5, 3.5))])
    layer("road_segments", "POLYGON", "", [(71, _rect(0, 50, -3.5, 3.5)),
                                           (72, _rect(60, 110, -3.5, 3.5))])
    layer("carpark_areas", "POLYGON", "", [])
    layer("generic_drivable_areas", "POLYGON", "", [])
    layer("walkways", "POLYGON", "", [])
    con.commit()
    con.close()


def ego_local(t_s: float) -> tuple[float, float]:
    """The ego's rear axle in the local frame at log time ``t_s``: right lane, +x at 2.5 m/s."""
    return 5.0 + EGO_SPEED_MPS * t_s, -1.75


def write_db(path: Path, map_name: str = "us-nv-las-vegas-strip") -> tuple[str, int]:
    """The log database; returns (tagged token hex, anchor timestamp)."""
    con = sqlite3.connect(path)
    con.executescript("""
        CREATE TABLE log (token BLOB PRIMARY KEY, vehicle_name TEXT, date TEXT, timestamp INTEGER,
            logfile TEXT, location TEXT, map_version TEXT);
        CREATE TABLE lidar (token BLOB PRIMARY KEY, log_token BLOB, channel TEXT, model TEXT,
            translation BLOB, rotation BLOB);
        CREATE TABLE ego_pose (token BLOB PRIMARY KEY, log_token BLOB, timestamp INTEGER, x REAL,
            y REAL, z REAL, qw REAL, qx REAL, qy REAL, qz REAL, vx REAL, vy REAL, vz REAL,
            acceleration_x REAL, acceleration_y REAL, acceleration_z REAL, angular_rate_x REAL,
            angular_rate_y REAL, angular_rate_z REAL, epsg INTEGER);
        CREATE TABLE scene (token BLOB PRIMARY KEY, log_token BLOB, name TEXT,
            goal_ego_pose_token BLOB, roadblock_ids TEXT);
        CREATE TABLE lidar_pc (token BLOB PRIMARY KEY, next_token BLOB, prev_token BLOB,
            ego_pose_token BLOB, lidar_token BLOB, scene_token BLOB, filename TEXT,
            timestamp INTEGER);
        CREATE TABLE category (token BLOB PRIMARY KEY, name TEXT, description TEXT);
        CREATE TABLE track (token BLOB PRIMARY KEY, category_token BLOB, width REAL, length REAL,
            height REAL);
        CREATE TABLE lidar_box (token BLOB PRIMARY KEY, lidar_pc_token BLOB, track_token BLOB,
            next_token BLOB, prev_token BLOB, x REAL, y REAL, z REAL, width REAL, length REAL,
            height REAL, vx REAL, vy REAL, vz REAL, yaw REAL, confidence REAL);
        CREATE TABLE scenario_tag (token BLOB PRIMARY KEY, lidar_pc_token BLOB, type TEXT,
            agent_track_token BLOB);
        CREATE TABLE traffic_light_status (token BLOB PRIMARY KEY, lidar_pc_token BLOB,
            lane_connector_id INTEGER, status TEXT);
    """)
    log = token(1, 0)
    con.execute("INSERT INTO log VALUES (?, 'veh-35', '2021.05.12', ?, ?, 'las_vegas', ?)",
                (log, LOG_START_US, "2021.05.12.22.00.38_veh-35_01008_01518", map_name))
    merged, other = token(2, 0), token(2, 1)
    con.execute("INSERT INTO lidar VALUES (?, ?, 'MergedPointCloud', 'm', NULL, NULL)",
                (merged, log))
    con.execute("INSERT INTO lidar VALUES (?, ?, 'LidarTop', 'm', NULL, NULL)", (other, log))
    cats = {name: token(3, i) for i, name in enumerate(
        ["vehicle", "pedestrian", "bicycle", "traffic_cone", "barrier", "czone_sign",
         "generic_object"])}
    con.executemany("INSERT INTO category VALUES (?, ?, '')", [(t, n) for n, t in cats.items()])
    tracks = {"lead": (token(4, 0), "vehicle", 2.0, 4.5), "ped": (token(4, 1), "pedestrian",
                                                                    0.6, 0.6),
              "cone": (token(4, 2), "traffic_cone", 0.4, 0.4)}
    con.executemany("INSERT INTO track VALUES (?, ?, ?, ?, 1.5)",
                    [(t, cats[c], w, ln) for t, c, w, ln in tracks.values()])

    frames_per_scene = NUM_FRAMES // NUM_SCENES + 1
    heading = ROTATION_RAD
    qw, qz = math.cos(heading / 2), math.sin(heading / 2)
    scene_frames: dict[int, list[int]] = {}
    for k in range(NUM_FRAMES):
        scene_frames.setdefault(k // frames_per_scene, []).append(k)
    goal_of_scene = {}
    for k in range(NUM_FRAMES):
        t_us = LOG_START_US + k * FRAME_US
        x, y = local_to_utm(np.array(ego_local(k * FRAME_US / 1e6)))[0]
        # Ego poses carry their own timestamps (slightly off the lidar_pc ones, as in nuPlan).
        con.execute("INSERT INTO ego_pose VALUES (?, ?, ?, ?, ?, 0, ?, 0, 0, ?, ?, ?, 0, 0.05, 0, "
                    "0, 0, 0, 0, 32611)", (token(5, k), log, t_us + 1234, x, y, qw, qz,
                                            EGO_SPEED_MPS, 0.0))
    for s, ks in scene_frames.items():
        goal_of_scene[s] = token(5, ks[-1]) if s != 3 else token(5, 99_999)  # scene 3: no goal
        con.execute("INSERT INTO scene VALUES (?, ?, ?, ?, ?)",
                    (token(6, s), log, f"scene-{s:03d}", goal_of_scene[s], "21 31 22"))
    for k in range(NUM_FRAMES):
        scene = k // frames_per_scene
        t_us = LOG_START_US + k * FRAME_US
        con.execute("INSERT INTO lidar_pc VALUES (?, NULL, NULL, ?, ?, ?, '', ?)",
                    (token(7, k), token(5, k), merged, token(6, scene), t_us))
        # A frame of another lidar at the same time: must be ignored.
        con.execute("INSERT INTO lidar_pc VALUES (?, NULL, NULL, ?, ?, ?, '', ?)",
                    (token(8, k), token(5, k), other, token(6, scene), t_us + 10))
        ex, ey = ego_local(k * FRAME_US / 1e6)
        boxes = [("lead", (ex + 15.0, ey), EGO_SPEED_MPS), ("ped", (80.0, 6.0), 0.0),
                 ("cone", (30.0, 4.5), 0.0)]
        for j, (name, pos, speed) in enumerate(boxes):
            tok, _, w, ln = tracks[name]
            bx, by = local_to_utm(np.array(pos))[0]
            con.execute("INSERT INTO lidar_box VALUES (?, ?, ?, NULL, NULL, ?, ?, 0, ?, ?, 1.5, ?, "
                        "?, 0, ?, 0.9)",
                        (token(9, k * 10 + j), token(7, k), tok, bx, by, w, ln,
                         speed * math.cos(heading), speed * math.sin(heading), heading))
        for j, (conn, status) in enumerate(((11, "green"), (12, "red"), (999, "red"))):
            con.execute("INSERT INTO traffic_light_status VALUES (?, ?, ?, ?)",
                        (token(10, k * 10 + j), token(7, k), conn, status))
    # Tags: frame 400 (scene 2, valid) twice -> MAX(type); frame 500 in scene 3 (no goal);
    # frame 100 in scene 0 (invalid scene); frame 450 untagged-type filter test.
    tags = [(400, "following_lane_with_lead"), (400, "stationary_in_traffic"),
            (450, "changing_lane"), (560, "starting_left_turn"), (100, "stopping_with_lead")]
    for i, (k, ty) in enumerate(tags):
        con.execute("INSERT INTO scenario_tag VALUES (?, ?, ?, NULL)", (token(11, i), token(7, k), ty))
    con.commit()
    con.close()
    return token(7, 400).hex(), LOG_START_US + 400 * FRAME_US


def write_fixture(folder: Path) -> NuPlanFixture:
    """Write ``maps/<map>/9.15.1915/map.gpkg`` and ``log.db`` under ``folder``."""
    map_name = "us-nv-las-vegas-strip"
    gpkg = folder / "maps" / map_name / "9.15.1915" / "map.gpkg"
    gpkg.parent.mkdir(parents=True)
    write_gpkg(gpkg)
    db = folder / "2021.05.12.22.00.38_veh-35_01008_01518.db"
    tagged, anchor = write_db(db, map_name)
    return NuPlanFixture(db, gpkg, folder / "maps", map_name, tagged, anchor)
