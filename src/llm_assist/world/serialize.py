"""Map <-> JSON-safe dict conversion, with field-level validation errors.

Polygons are ``{"exterior": [[x, y], ...], "holes": [[[x, y], ...], ...]}`` (or a bare exterior
ring); polylines are ``[[x, y], ...]``. Floats are written with Python's shortest round-trip repr,
so a save/load cycle is exact.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import shapely

from llm_assist.core.path import Path
from llm_assist.world.bounds import MAX_ABS_COORDINATE_M, SPEED_LIMIT_RANGE_MPS
from llm_assist.world.map import (
    AREA_LAYERS,
    STOP_LINE_TYPES,
    TURN_TYPES,
    Area,
    Lane,
    Layer,
    Map,
    Roadblock,
)


class FieldError(ValueError):
    """A malformed field: ``field`` is a dotted path such as ``map.lanes[3].baseline``."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


# ------------------------------------------------------------------------------------- readers
def req(d: Mapping[str, Any], key: str, where: str) -> Any:
    """A required member of a JSON object."""
    if not isinstance(d, Mapping):
        raise FieldError(where, f"expected an object, got {type(d).__name__}")
    if key not in d:
        raise FieldError(f"{where}.{key}" if where else key, "missing required field")
    return d[key]


def as_str(v: Any, where: str) -> str:
    """A string field."""
    if not isinstance(v, str):
        raise FieldError(where, f"expected a string, got {type(v).__name__}")
    return v


def as_float(v: Any, where: str, *, allow_none: bool = False) -> float | None:
    """A finite number field (optionally null)."""
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise FieldError(where, f"expected a number, got {type(v).__name__}")
    if not math.isfinite(v):
        raise FieldError(where, f"non-finite value {v}")
    return float(v)


def as_str_list(v: Any, where: str) -> tuple[str, ...]:
    """A list of strings."""
    if not isinstance(v, list):
        raise FieldError(where, f"expected a list, got {type(v).__name__}")
    return tuple(as_str(x, f"{where}[{i}]") for i, x in enumerate(v))


def as_points(v: Any, where: str, *, min_points: int = 1) -> np.ndarray:
    """A ``(N, 2)`` finite point list."""
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise FieldError(where, "expected a list of [x, y] points") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise FieldError(where, f"expected a list of [x, y] points, got shape {arr.shape}")
    if len(arr) < min_points:
        raise FieldError(where, f"needs at least {min_points} points, got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        raise FieldError(where, "non-finite coordinate")
    if np.any(np.abs(arr) > MAX_ABS_COORDINATE_M):
        k = int(np.argmax(np.abs(arr).max(axis=1)))
        raise FieldError(f"{where}[{k}]", f"coordinate {arr[k].tolist()} outside "
                                          f"±{MAX_ABS_COORDINATE_M:g} m")
    return arr


def as_polygon(v: Any, where: str) -> shapely.Polygon:
    """A polygon from a ring or ``{"exterior", "holes"}``."""
    if isinstance(v, Mapping):
        ext = as_points(req(v, "exterior", where), f"{where}.exterior", min_points=3)
        holes = [
            as_points(h, f"{where}.holes[{i}]", min_points=3)
            for i, h in enumerate(v.get("holes", []) or [])
        ]
    else:
        ext, holes = as_points(v, where, min_points=3), []
    poly = shapely.Polygon(ext, holes)
    if poly.area <= 0:
        raise FieldError(where, "polygon has zero area")
    return poly


# ------------------------------------------------------------------------------------- writers
def points_out(arr: np.ndarray) -> list[list[float]]:
    """``(N, 2)`` array to nested float lists."""
    return [[float(x), float(y)] for x, y in np.asarray(arr, dtype=np.float64)]


def polygon_out(poly: shapely.Polygon) -> Any:
    """A polygon to a bare ring (no holes) or ``{"exterior", "holes"}``; no closing point."""
    ext = points_out(np.asarray(poly.exterior.coords)[:-1])
    if not poly.interiors:
        return ext
    return {
        "exterior": ext,
        "holes": [points_out(np.asarray(r.coords)[:-1]) for r in poly.interiors],
    }


def _float_or_none(v: float | None) -> float | None:
    return None if v is None else float(v)


def lane_to_dict(lane: Lane) -> dict[str, Any]:
    """One lane / lane connector as a JSON-safe dict."""
    d: dict[str, Any] = {
        "id": lane.id,
        "roadblock_id": lane.roadblock_id,
        "polygon": polygon_out(lane.polygon),
        "baseline": points_out(lane.baseline.xy),
        "left_boundary": points_out(lane.left_boundary.xy),
        "right_boundary": points_out(lane.right_boundary.xy),
        "speed_limit_mps": _float_or_none(lane.speed_limit_mps),
        "incoming": list(lane.incoming),
        "outgoing": list(lane.outgoing),
        "index": lane.index,
    }
    if lane.is_connector:
        d["stop_line_ids"] = list(lane.stop_line_ids)
        d["turn_type"] = lane.turn_type
    return d


def map_to_dict(m: Map) -> dict[str, Any]:
    """A map as a JSON-safe dict (layout documented in ``docs/formats.md``)."""
    lanes = [lane_to_dict(v) for v in m.lanes.values() if not v.is_connector]
    conns = [lane_to_dict(v) for v in m.lanes.values() if v.is_connector]
    rbs, rbcs = [], []
    for rb in m.roadblocks.values():
        d: dict[str, Any] = {
            "id": rb.id,
            "polygon": polygon_out(rb.polygon),
            "lane_ids" if not rb.is_connector else "lane_connector_ids": list(rb.lane_ids),
            "incoming": list(rb.incoming),
            "outgoing": list(rb.outgoing),
        }
        if rb.is_connector:
            if rb.intersection_id is not None:
                d["intersection_id"] = rb.intersection_id
            rbcs.append(d)
        else:
            rbs.append(d)
    out: dict[str, Any] = {
        "name": m.name,
        "lanes": lanes,
        "lane_connectors": conns,
        "roadblocks": rbs,
        "roadblock_connectors": rbcs,
    }
    for layer in AREA_LAYERS:
        items = []
        for a in m.areas.get(layer, {}).values():
            item: dict[str, Any] = {"id": a.id, "polygon": polygon_out(a.polygon)}
            if layer == Layer.STOP_LINE:
                item["type"] = a.kind
            items.append(item)
        out[_AREA_KEYS[layer]] = items
    return out


_AREA_KEYS = {
    Layer.INTERSECTION: "intersections",
    Layer.CROSSWALK: "crosswalks",
    Layer.STOP_LINE: "stop_lines",
    Layer.WALKWAY: "walkways",
    Layer.CARPARK_AREA: "carpark_areas",
    Layer.GENERIC_DRIVABLE_AREA: "generic_drivable_areas",
    Layer.ROAD_SEGMENT: "road_segments",
}


def _speed_limit(v: Any, where: str) -> float | None:
    limit = as_float(v, where, allow_none=True)
    lo, hi = SPEED_LIMIT_RANGE_MPS
    if limit is not None and not lo <= limit <= hi:
        raise FieldError(where, f"speed limit {limit:g} m/s outside [{lo:g}, {hi:g}]")
    return limit


def _lane_from_dict(d: Any, where: str, *, connector: bool) -> Lane:
    baseline = as_points(req(d, "baseline", where), f"{where}.baseline", min_points=2)
    if np.sum(np.hypot(*np.diff(baseline, axis=0).T)) <= 0:
        raise FieldError(f"{where}.baseline", "baseline has zero length")
    turn = "UNKNOWN"
    stop_lines: tuple[str, ...] = ()
    if connector:
        stop_lines = as_str_list(d.get("stop_line_ids", []), f"{where}.stop_line_ids")
        turn = as_str(d.get("turn_type", "UNKNOWN"), f"{where}.turn_type").upper()
        if turn not in TURN_TYPES:
            raise FieldError(f"{where}.turn_type", f"must be one of {TURN_TYPES}")
    index = d.get("index", 0)
    if isinstance(index, bool) or not isinstance(index, int):
        raise FieldError(f"{where}.index", "expected an integer")
    return Lane(
        id=as_str(req(d, "id", where), f"{where}.id"),
        roadblock_id=as_str(req(d, "roadblock_id", where), f"{where}.roadblock_id"),
        polygon=as_polygon(req(d, "polygon", where), f"{where}.polygon"),
        baseline=Path(baseline),
        left_boundary=Path(
            as_points(req(d, "left_boundary", where), f"{where}.left_boundary", min_points=2)
        ),
        right_boundary=Path(
            as_points(req(d, "right_boundary", where), f"{where}.right_boundary", min_points=2)
        ),
        speed_limit_mps=_speed_limit(d.get("speed_limit_mps"), f"{where}.speed_limit_mps"),
        incoming=as_str_list(d.get("incoming", []), f"{where}.incoming"),
        outgoing=as_str_list(d.get("outgoing", []), f"{where}.outgoing"),
        index=index,
        is_connector=connector,
        stop_line_ids=stop_lines,
        turn_type=turn,
    )


def map_from_dict(d: Any, where: str = "map") -> Map:
    """Parse and validate a map dict; raises ``FieldError`` naming the bad field."""
    if not isinstance(d, Mapping):
        raise FieldError(where, "expected an object")
    lanes = [
        _lane_from_dict(x, f"{where}.lanes[{i}]", connector=False)
        for i, x in enumerate(d.get("lanes", []))
    ] + [
        _lane_from_dict(x, f"{where}.lane_connectors[{i}]", connector=True)
        for i, x in enumerate(d.get("lane_connectors", []))
    ]
    rbs = []
    for key, conn in (("roadblocks", False), ("roadblock_connectors", True)):
        for i, x in enumerate(d.get(key, [])):
            w = f"{where}.{key}[{i}]"
            member = "lane_connector_ids" if conn else "lane_ids"
            ix = x.get("intersection_id") if isinstance(x, Mapping) else None
            rbs.append(
                Roadblock(
                    id=as_str(req(x, "id", w), f"{w}.id"),
                    polygon=as_polygon(req(x, "polygon", w), f"{w}.polygon"),
                    lane_ids=as_str_list(req(x, member, w), f"{w}.{member}"),
                    incoming=as_str_list(x.get("incoming", []), f"{w}.incoming"),
                    outgoing=as_str_list(x.get("outgoing", []), f"{w}.outgoing"),
                    is_connector=conn,
                    intersection_id=None if ix is None else as_str(ix, f"{w}.intersection_id"),
                )
            )
    areas = []
    for layer, key in _AREA_KEYS.items():
        for i, x in enumerate(d.get(key, [])):
            w = f"{where}.{key}[{i}]"
            kind = ""
            if layer == Layer.STOP_LINE:
                kind = as_str(x.get("type", "UNKNOWN"), f"{w}.type").upper()
                if kind not in STOP_LINE_TYPES:
                    raise FieldError(f"{w}.type", f"must be one of {STOP_LINE_TYPES}")
            areas.append(
                Area(
                    as_str(req(x, "id", w), f"{w}.id"),
                    layer,
                    as_polygon(req(x, "polygon", w), f"{w}.polygon"),
                    kind,
                )
            )
    name = as_str(d.get("name", "map"), f"{where}.name")
    try:
        return Map.build(name, lanes, rbs, areas)
    except ValueError as exc:
        raise FieldError(where, str(exc)) from None
