"""nuPlan map GeoPackages (``map.gpkg``) read with sqlite3 + shapely, without nuplan-devkit.

Layers are decoded from GeoPackage blobs, projected from lon/lat to the city's UTM zone (the
``meta`` table's ``projectedCoordSystem``) when stored geographic, and assembled into our map
exactly as the devkit builds its lane graph (``nuplan_data.md`` section 4.3):

* lane L: ``lanes_polygons`` row; baseline = ``baseline_paths`` row with ``lane_fid = L``;
  incoming = connectors with ``entry_lane_fid = L``, outgoing = connectors with
  ``exit_lane_fid = L``; roadblock = ``lane_group_fid``; order in the roadblock by ``lane_index``;
* lane connector C: polygon from ``gen_lane_connectors_scaled_width_polygons``; incoming =
  [``exit_lane_fid``], outgoing = [``entry_lane_fid``]; roadblock = ``lane_group_connector_fid``;
  signalised iff ``traffic_light_stop_line_fids`` lists stop polygons (the stop lines kept are the
  listed ones crossing the baseline, else the one nearest its first point);
* roadblock (lane group) R: incoming / outgoing = lane-group connectors with ``to`` / ``from``
  = R; roadblock connector: [``from_lane_group_fid``] -> [``to_lane_group_fid``];
* areas: intersections, stop polygons, crosswalks, walkways, car parks, generic drivable areas,
  road segments.

Ids are the ``fid`` values as strings. Should a lane and a lane connector (or a lane group and a
lane-group connector) share an fid, the connector's id gets an ``lc-`` (``rbc-``) prefix;
``connector_id`` / ``roadblock_id`` translate log references either way.
"""

from __future__ import annotations

import sqlite3
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import shapely

from llm_assist.core.path import Path
from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.geopackage import (
    GeoPackageError,
    UtmZone,
    decode_geometry,
    feature_tables,
    project_geometries,
    srs_is_geographic,
)
from llm_assist.scenarios.importers.lanegeometry import polygon_parts, single_polygon, turn_type
from llm_assist.world.map import STOP_LINE_TYPES, Area, Lane, Layer, Map, Roadblock

# Map name (= log.map_version) -> UTM EPSG code, for GeoPackages without a usable meta table.
NUPLAN_MAP_EPSG: dict[str, int] = {
    "us-nv-las-vegas-strip": 32611,
    "us-ma-boston": 32619,
    "us-pa-pittsburgh-hazelwood": 32617,
    "sg-one-north": 32648,
}

_COLUMNS: dict[str, tuple[str, ...]] = {
    "lanes_polygons": ("lane_group_fid", "lane_index", "speed_limit_mps", "left_boundary_fid",
                       "right_boundary_fid"),
    "lane_connectors": ("exit_lane_fid", "entry_lane_fid", "lane_group_connector_fid",
                        "intersection_fid", "speed_limit_mps", "traffic_light_stop_line_fids"),
    "gen_lane_connectors_scaled_width_polygons": ("lane_connector_fid", "left_boundary_fid",
                                                  "right_boundary_fid"),
    "baseline_paths": ("lane_fid", "lane_connector_fid"),
    "boundaries": (),
    "lane_groups_polygons": (),
    "lane_group_connectors": ("from_lane_group_fid", "to_lane_group_fid", "intersection_fid"),
    "intersections": (),
    "stop_polygons": ("stop_polygon_type_fid",),
    "crosswalks": (),
    "walkways": (),
    "carpark_areas": (),
    "generic_drivable_areas": (),
    "road_segments": (),
}
_REQUIRED = ("lanes_polygons", "lane_connectors", "baseline_paths", "lane_groups_polygons",
             "lane_group_connectors")
_AREA_LAYERS = {
    "intersections": Layer.INTERSECTION,
    "stop_polygons": Layer.STOP_LINE,
    "crosswalks": Layer.CROSSWALK,
    "walkways": Layer.WALKWAY,
    "carpark_areas": Layer.CARPARK_AREA,
    "generic_drivable_areas": Layer.GENERIC_DRIVABLE_AREA,
    "road_segments": Layer.ROAD_SEGMENT,
}
DEFAULT_CONNECTOR_WIDTH_M = 3.75
"""Width of a connector polygon rebuilt from its baseline when the map has none."""


def _int(v: Any) -> int | None:
    """fids come as INTEGER, REAL (pandas) or TEXT; NULL / NaN / '' -> None."""
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if np.isfinite(f) else None


def _float(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _fid_list(v: Any) -> list[int]:
    if v is None:
        return []
    out = []
    for part in str(v).replace(";", ",").split(","):
        i = _int(part.strip()) if part.strip() else None
        if i is not None:
            out.append(i)
    return out


@dataclass(frozen=True, eq=False)
class NuPlanMapSource:
    """All layers of one nuPlan GeoPackage, decoded and projected, ready to build (cropped) maps.

    Attributes:
        path: The ``.gpkg`` file.
        name: Map name (from the folder layout or the file name).
        zone: UTM zone the coordinates are in.
        layers: Table -> fid -> attribute dict (with ``"geom"``).
    """

    path: FsPath
    name: str
    zone: UtmZone
    layers: dict[str, dict[int, dict[str, Any]]]

    @staticmethod
    def load(path: str | FsPath, *, map_name: str | None = None) -> NuPlanMapSource:
        """Read a nuPlan ``map.gpkg``.

        Raises:
            ScenarioImportError: not a readable nuPlan GeoPackage.
        """
        p = FsPath(path)
        if not p.is_file():
            raise ScenarioImportError(str(p), "map file not found")
        name = map_name or (p.parent.parent.name if p.name == "map.gpkg" else p.stem)
        try:
            con = sqlite3.connect(f"file:{p}?mode=ro", uri=True)
        except sqlite3.Error as exc:
            raise ScenarioImportError(str(p), f"cannot open as SQLite ({exc})") from None
        try:
            return NuPlanMapSource._read(con, p, name)
        except (sqlite3.DatabaseError, GeoPackageError) as exc:
            raise ScenarioImportError(str(p), f"not a nuPlan GeoPackage map ({exc})") from None
        finally:
            con.close()

    @staticmethod
    def _read(con: sqlite3.Connection, p: FsPath, name: str) -> NuPlanMapSource:
        tables = feature_tables(con)
        missing = [t for t in _REQUIRED if t not in tables]
        if missing:
            raise GeoPackageError(f"missing layers {', '.join(missing)}")
        zone = _map_zone(con, name)
        layers: dict[str, dict[int, dict[str, Any]]] = {}
        for table, wanted in _COLUMNS.items():
            if table not in tables:
                layers[table] = {}
                continue
            geom_col, srs_id = tables[table]
            have = {row[1] for row in con.execute(f'PRAGMA table_info("{table}")')}
            cols = [c for c in wanted if c in have]
            select = ", ".join(['"fid"', f'"{geom_col}"', *(f'"{c}"' for c in cols)])
            rows = con.execute(f'SELECT {select} FROM "{table}"').fetchall()
            geoms = [decode_geometry(r[1]) for r in rows]
            if srs_is_geographic(con, srs_id):
                geoms = project_geometries(geoms, zone)
            layer: dict[int, dict[str, Any]] = {}
            for row, geom in zip(rows, geoms, strict=True):
                fid = _int(row[0])
                if fid is None or geom is None or geom.is_empty:
                    continue
                rec = {c: row[2 + k] for k, c in enumerate(cols)}
                rec["geom"] = geom
                layer[fid] = rec
            layers[table] = layer
        return NuPlanMapSource(p, name, zone, layers)

    # ----------------------------------------------------------------------------------- ids
    @property
    def _connector_prefix(self) -> str:
        clash = self.layers["lanes_polygons"].keys() & self.layers["lane_connectors"].keys()
        return "lc-" if clash else ""

    @property
    def _rbc_prefix(self) -> str:
        clash = self.layers["lane_groups_polygons"].keys() & self.layers["lane_group_connectors"].keys()
        return "rbc-" if clash else ""

    def connector_id(self, fid: int | str) -> str:
        """Our id of the lane connector with this fid (traffic-light rows reference these)."""
        return f"{self._connector_prefix}{_int(fid)}"

    def roadblock_id(self, fid: int | str) -> str | None:
        """Our id of a route roadblock fid: a lane group first, else a lane-group connector."""
        i = _int(fid)
        if i is None:
            return None
        if i in self.layers["lane_groups_polygons"]:
            return str(i)
        if i in self.layers["lane_group_connectors"]:
            return f"{self._rbc_prefix}{i}"
        return None

    # --------------------------------------------------------------------------------- build
    def build(self, bounds: tuple[float, float, float, float] | None = None) -> Map:
        """Our map of the whole GeoPackage, or of the roadblocks intersecting ``bounds``
        ``(minx, miny, maxx, maxy)`` (whole roadblocks are kept, edges leaving the crop dropped).

        Raises:
            ScenarioImportError: the layers do not form a valid map.
        """
        try:
            return self._build(bounds)
        except (ValueError, KeyError) as exc:
            raise ScenarioImportError(str(self.path), f"inconsistent map ({exc})") from None

    def _select(self, table: str, box: shapely.Polygon | None) -> list[int]:
        layer = self.layers[table]
        fids = list(layer)
        if box is None or not fids:
            return fids
        geoms = np.array([layer[f]["geom"] for f in fids], dtype=object)
        hit = shapely.intersects(geoms, box)
        return [f for f, h in zip(fids, hit, strict=True) if h]

    def _build(self, bounds: tuple[float, float, float, float] | None) -> Map:
        box = None if bounds is None else shapely.box(*bounds)
        lanes_t = self.layers["lanes_polygons"]
        conns_t = self.layers["lane_connectors"]
        groups_t = self.layers["lane_groups_polygons"]
        gconns_t = self.layers["lane_group_connectors"]
        baselines_lane: dict[int, shapely.LineString] = {}
        baselines_conn: dict[int, shapely.LineString] = {}
        for rec in self.layers["baseline_paths"].values():
            line = _as_line(rec["geom"])
            if line is None:
                continue
            lf, cf = _int(rec.get("lane_fid")), _int(rec.get("lane_connector_fid"))
            if lf is not None:
                baselines_lane[lf] = line
            elif cf is not None:
                baselines_conn[cf] = line
        conn_polys = {
            _int(r.get("lane_connector_fid")): r for r in
            self.layers["gen_lane_connectors_scaled_width_polygons"].values()
        }

        keep_groups = set(self._select("lane_groups_polygons", box))
        keep_gconns = set(self._select("lane_group_connectors", box))
        lane_fids = [f for f, r in lanes_t.items()
                     if _int(r.get("lane_group_fid")) in keep_groups and f in baselines_lane]
        conn_fids = [f for f, r in conns_t.items()
                     if _int(r.get("lane_group_connector_fid")) in keep_gconns
                     and (f in baselines_conn or isinstance(r["geom"], shapely.LineString))]
        lane_set = set(lane_fids)
        cpre, rpre = self._connector_prefix, self._rbc_prefix

        stop_polys = self.layers["stop_polygons"]
        by_entry: dict[int, list[int]] = defaultdict(list)
        by_exit: dict[int, list[int]] = defaultdict(list)
        for c in conn_fids:
            rec = conns_t[c]
            ex, en = _int(rec.get("exit_lane_fid")), _int(rec.get("entry_lane_fid"))
            if ex is not None:
                by_exit[ex].append(c)
            if en is not None:
                by_entry[en].append(c)

        records: list[Lane] = []
        group_lanes: dict[int, list[tuple[float, int]]] = defaultdict(list)
        for f in lane_fids:
            rec = lanes_t[f]
            base = Path(np.asarray(baselines_lane[f].coords)[:, :2])
            g = _int(rec.get("lane_group_fid"))
            assert g is not None
            idx = _float(rec.get("lane_index"))
            group_lanes[g].append((idx if idx is not None else 0.0, f))
            records.append(Lane(
                str(f), str(g), single_polygon([rec["geom"]]), base,
                *self._edges(rec, base),
                _float(rec.get("speed_limit_mps")),
                tuple(f"{cpre}{c}" for c in by_entry.get(f, [])),
                tuple(f"{cpre}{c}" for c in by_exit.get(f, [])),
            ))
        group_conns: dict[int, list[int]] = defaultdict(list)
        used_stops: set[int] = set()
        for c in conn_fids:
            rec = conns_t[c]
            line = baselines_conn.get(c) or _as_line(rec["geom"])
            assert line is not None
            base = Path(np.asarray(line.coords)[:, :2])
            poly_rec = conn_polys.get(c)
            if poly_rec is not None:
                poly = single_polygon([poly_rec["geom"]])
                left, right = self._edges(poly_rec, base)
            else:
                poly = shapely.buffer(base.linestring, DEFAULT_CONNECTOR_WIDTH_M / 2,
                                      cap_style="flat")
                left = base.offset(DEFAULT_CONNECTOR_WIDTH_M / 2)
                right = base.offset(-DEFAULT_CONNECTOR_WIDTH_M / 2)
            stops = _stop_lines(_fid_list(rec.get("traffic_light_stop_line_fids")), stop_polys,
                                base)
            used_stops.update(stops)
            ex, en = _int(rec.get("exit_lane_fid")), _int(rec.get("entry_lane_fid"))
            g = _int(rec.get("lane_group_connector_fid"))
            assert g is not None
            group_conns[g].append(c)
            records.append(Lane(
                f"{cpre}{c}", f"{rpre}{g}", poly, base, left, right,
                _float(rec.get("speed_limit_mps")),
                (str(ex),) if ex in lane_set else (), (str(en),) if en in lane_set else (),
                is_connector=True, stop_line_ids=tuple(str(s) for s in stops),
                turn_type=turn_type(base),
            ))

        rank = {str(f): k for members in group_lanes.values()
                for k, (_, f) in enumerate(sorted(members))}
        records = [replace(r, index=rank[r.id]) if not r.is_connector else r for r in records]
        roadblocks: list[Roadblock] = []
        gin: dict[int, list[int]] = defaultdict(list)
        gout: dict[int, list[int]] = defaultdict(list)
        for gc in keep_gconns:
            rec = gconns_t[gc]
            fr, to = _int(rec.get("from_lane_group_fid")), _int(rec.get("to_lane_group_fid"))
            if fr is not None:
                gout[fr].append(gc)
            if to is not None:
                gin[to].append(gc)
        for g in sorted(keep_groups):
            members = [str(f) for _, f in sorted(group_lanes.get(g, []))]
            roadblocks.append(Roadblock(
                str(g), single_polygon([groups_t[g]["geom"]]), tuple(members),
                tuple(f"{rpre}{x}" for x in sorted(gin.get(g, []))),
                tuple(f"{rpre}{x}" for x in sorted(gout.get(g, []))),
            ))
        intersections = self.layers["intersections"]
        for gc in sorted(keep_gconns):
            rec = gconns_t[gc]
            fr, to = _int(rec.get("from_lane_group_fid")), _int(rec.get("to_lane_group_fid"))
            ix = _int(rec.get("intersection_fid"))
            roadblocks.append(Roadblock(
                f"{rpre}{gc}", single_polygon([rec["geom"]]),
                tuple(f"{cpre}{c}" for c in sorted(group_conns.get(gc, []))),
                (str(fr),) if fr in keep_groups else (), (str(to),) if to in keep_groups else (),
                is_connector=True, intersection_id=str(ix) if ix in intersections else None,
            ))
        used_ix = {ix for gc in keep_gconns
                   if (ix := _int(gconns_t[gc].get("intersection_fid"))) is not None}
        return Map.build(self.name, records, roadblocks, self._areas(box, used_stops, used_ix))

    def _areas(self, box: shapely.Polygon | None, used_stops: set[int], used_ix: set[int]
               ) -> Iterable[Area]:
        for table, layer in _AREA_LAYERS.items():
            keep = set(self._select(table, box))
            if table == "stop_polygons":
                keep |= used_stops
            if table == "intersections":  # referenced by kept roadblock connectors
                keep |= used_ix & self.layers["intersections"].keys()
            for fid in sorted(keep):
                rec = self.layers[table][fid]
                parts = polygon_parts(shapely.make_valid(rec["geom"]))
                if not parts:
                    continue
                kind = ""
                if table == "stop_polygons":
                    t = _int(rec.get("stop_polygon_type_fid"))
                    kind = STOP_LINE_TYPES[t] if t is not None and 0 <= t < len(
                        STOP_LINE_TYPES) else "UNKNOWN"
                yield Area(str(fid), layer, single_polygon(parts), kind)

    def _edges(self, rec: dict[str, Any], base: Path) -> tuple[Path, Path]:
        """Left / right boundaries oriented along the baseline (offsets where missing)."""
        out = []
        for key, sign in (("left_boundary_fid", 1.0), ("right_boundary_fid", -1.0)):
            b = self.layers["boundaries"].get(_int(rec.get(key)) or -1)
            line = _as_line(b["geom"]) if b is not None else None
            if line is None:
                out.append(base.offset(sign * DEFAULT_CONNECTOR_WIDTH_M / 2))
                continue
            xy = np.asarray(line.coords)[:, :2]
            if np.hypot(*(xy[0] - base.xy[0])) > np.hypot(*(xy[-1] - base.xy[0])):
                xy = xy[::-1]
            out.append(Path(xy))
        return out[0], out[1]


def _as_line(geom: shapely.Geometry | None) -> shapely.LineString | None:
    if isinstance(geom, shapely.LineString) and geom.length > 0:
        return geom
    if isinstance(geom, shapely.MultiLineString) and not geom.is_empty:
        merged = shapely.line_merge(geom)
        if isinstance(merged, shapely.LineString):
            return merged
        return max(geom.geoms, key=lambda g: g.length)
    return None


def _stop_lines(fids: list[int], stop_polys: dict[int, dict[str, Any]], base: Path) -> list[int]:
    """The devkit's choice: listed stop polygons crossing the baseline, else the one nearest the
    baseline's first point."""
    present = [f for f in fids if f in stop_polys]
    if not present:
        return []
    line = base.linestring
    crossing = [f for f in present if stop_polys[f]["geom"].intersects(line)]
    if crossing:
        return crossing
    first = shapely.Point(base.xy[0])
    return [min(present, key=lambda f: stop_polys[f]["geom"].distance(first))]


def _map_zone(con: sqlite3.Connection, name: str) -> UtmZone:
    try:
        rows = dict(con.execute("SELECT key, value FROM meta").fetchall())
    except sqlite3.DatabaseError:
        rows = {}
    code = rows.get("projectedCoordSystem")
    if code:
        return UtmZone.from_epsg(str(code))
    if name in NUPLAN_MAP_EPSG:
        return UtmZone.from_epsg(NUPLAN_MAP_EPSG[name])
    raise GeoPackageError("no meta.projectedCoordSystem and an unknown map name")
