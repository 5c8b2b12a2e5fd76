"""Build a nuPlan-style lane graph from source lanes (centre lines plus whatever the source has).

nuPlan's map semantics, which the planners and metrics rely on:

* **lanes** never overlap each other, and a lane's neighbours along the road are **lane
  connectors** (lane -> connector -> lane); connectors may overlap each other (intersections);
* lanes are grouped into **roadblocks** (adjacent same-direction lanes), connectors into
  **roadblock connectors** keyed by the (from roadblock, to roadblock) pair they join.

Sources differ: Waymo lanes run straight through intersections and are split wherever their
neighbours change; nuScenes and CommonRoad already separate lanes from connectors. The builder
therefore works in three steps:

1. **Pieces.** A source lane that says what it is (``SourceLane.is_connector``) is kept whole.
   Otherwise it is cut where its centre-line "core" (a flat-capped buffer of
   ``LaneGraphConfig.conflict_core_radius_m``) overlaps the core of an unrelated lane (a crossing,
   a diverging or a merging lane): those stretches become connector pieces, the rest lane pieces.
   A traffic-light-controlled lane becomes a connector from its stop point on. Lane pieces shorter
   than ``min_lane_length_m`` become connectors.
2. **Alternation.** Where a lane piece leads straight into another lane piece, the last
   ``joint_connector_length_m`` of the first is carved off into a short joint connector (this is
   the documented choice: "insert short connectors", geometry is unchanged). Chains of connector
   pieces are then merged into one connector per path from a lane to a lane (as nuPlan's
   connectors go from an exit lane to an entry lane), so connectors never lead into connectors.
3. **Grouping.** Lanes become roadblocks by greedy union of laterally adjacent, same-direction,
   longitudinally overlapping lanes (never two lanes that follow each other); connectors become
   roadblock connectors per (incoming roadblocks, outgoing roadblocks). Intersections are the
   connected unions of the conflict connectors' polygons, road segments the union of everything
   else.

The inputs live in ``lanesource``, steps 1 and 2 in ``lanepieces``, step 3 in ``lanegroups``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree

from llm_assist.core.geometry import wrap_angle
from llm_assist.scenarios.importers.lanegeometry import (
    EPS,
    Strip,
    align_edge,
    arc_length,
    clean_centerline,
    left_normals,
    limit_half_widths,
    polygon_parts,
    single_polygon,
    sliced_edges,
    strip_polygon,
)
from llm_assist.scenarios.importers.lanegroups import (
    connector_records,
    group_connectors,
    group_lanes,
    intersection_areas,
    is_junction,
    lane_records,
    roadblock_records,
)
from llm_assist.scenarios.importers.lanepieces import merge_connector_paths, split_pieces
from llm_assist.scenarios.importers.lanesource import (
    DEFAULT_LANE_GRAPH,
    LaneGraphConfig,
    SourceLane,
)
from llm_assist.world.map import Area, Layer, Map

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LaneGraph:
    """The built map and how it relates to the source lanes.

    Attributes:
        map: The semantic map (lanes, connectors, roadblocks, areas).
        traffic_light_sources: Connector id -> id of the source lane whose light controls it.
        pieces_of_source: Source lane id -> ids of the lanes / connectors that contain part of it.
        dropped: Source lane ids that were unusable (degenerate centre lines).
    """

    map: Map
    traffic_light_sources: Mapping[str, str]
    pieces_of_source: Mapping[str, tuple[str, ...]]
    dropped: tuple[str, ...] = ()


# ------------------------------------------------------------------------------------ surfaces
def _sanitized_half_widths(lane: SourceLane, n: int, cfg: LaneGraphConfig) -> FloatArray:
    """``(n, 2)`` half widths from the source where plausible, else half the default width."""
    hw = np.full((n, 2), cfg.default_lane_width_m / 2.0)
    if lane.half_width_m is not None and np.shape(lane.half_width_m) == (n, 2):
        src = np.asarray(lane.half_width_m, dtype=np.float64)
        ok = np.isfinite(src) & (src >= cfg.min_half_width_m) & (src <= cfg.max_half_width_m)
        hw = np.where(ok, src, hw)
    return hw


def _widened(lane: SourceLane) -> bool:
    """The lane's surface is its centre line widened (no source polygon or boundaries)."""
    has_edges = lane.left_boundary is not None and lane.right_boundary is not None
    return not has_edges and lane.polygon is None


def _make_strip(lane: SourceLane, xy: FloatArray, half: FloatArray | None, cfg: LaneGraphConfig
                ) -> Strip:
    s = arc_length(xy)
    if lane.left_boundary is not None and lane.right_boundary is not None:
        left = align_edge(xy, np.asarray(lane.left_boundary, np.float64))
        right = align_edge(xy, np.asarray(lane.right_boundary, np.float64))
        return Strip(xy, left, right, s, strip_polygon(left, right), exact=True)
    if lane.polygon is not None:
        parts = polygon_parts(shapely.make_valid(lane.polygon))
        if parts:
            poly = single_polygon(parts)
            w = float(np.clip(poly.area / max(s[-1], EPS) / 2.0, cfg.min_half_width_m,
                              cfg.max_half_width_m))
            n = left_normals(xy)
            return Strip(xy, xy + w * n, xy - w * n, s, poly, exact=False)
    hw = half if half is not None else _sanitized_half_widths(lane, len(xy), cfg)
    n = left_normals(xy)
    left, right = xy + hw[:, :1] * n, xy - hw[:, 1:] * n
    return Strip(xy, left, right, s, strip_polygon(left, right), exact=True)


# ------------------------------------------------------------------------------- connectivity
def infer_connectivity(
    lanes: Sequence[SourceLane], config: LaneGraphConfig = DEFAULT_LANE_GRAPH
) -> list[SourceLane]:
    """Successors / predecessors from geometry: lane B follows lane A when B's first vertex lies
    within ``connect_tolerance_m`` of A's last vertex and their headings there agree within
    ``connect_heading_tolerance_rad``. Existing edges are kept; degenerate lanes get none."""
    cleaned = [clean_centerline(lane.centerline) for lane in lanes]
    ok = [i for i, c in enumerate(cleaned) if c is not None]
    if not ok:
        return list(lanes)
    xys = [cleaned[i][0] for i in ok]  # type: ignore[index]
    starts = np.array([xy[0] for xy in xys])
    start_h = np.array([_end_heading(xy, start=True) for xy in xys])
    tree = cKDTree(starts)
    succ: dict[str, set[str]] = {lane.id: set(lane.successors) for lane in lanes}
    pred: dict[str, set[str]] = {lane.id: set(lane.predecessors) for lane in lanes}
    for i, xy in zip(ok, xys, strict=True):
        h_end = _end_heading(xy, start=False)
        for j in tree.query_ball_point(xy[-1], config.connect_tolerance_m):
            other = lanes[ok[j]]
            if other.id == lanes[i].id:
                continue
            if abs(float(wrap_angle(start_h[j] - h_end))) <= config.connect_heading_tolerance_rad:
                succ[lanes[i].id].add(other.id)
                pred[other.id].add(lanes[i].id)
    return [replace(lane, successors=tuple(sorted(succ[lane.id])),
                    predecessors=tuple(sorted(pred[lane.id]))) for lane in lanes]


def _end_heading(xy: FloatArray, *, start: bool) -> float:
    d = xy[1] - xy[0] if start else xy[-1] - xy[-2]
    return float(np.arctan2(d[1], d[0]))


def _stop_line(strip: Strip, s: float, sid: str) -> Area:
    """A 0.5 m deep stop-line polygon across the lane at arc length ``s``."""
    s0, s1 = max(0.0, s - 0.25), min(strip.length, s + 0.25)
    if s1 - s0 < 0.1:
        s0, s1 = max(0.0, s1 - 0.5), s1
    left, right = sliced_edges(strip, s0, max(s1, s0 + 0.05))
    return Area(sid, Layer.STOP_LINE, strip_polygon(left, right), "TRAFFIC_LIGHT")


# --------------------------------------------------------------------------------------- build
def _prepare(lanes: Sequence[SourceLane]) -> tuple[list[SourceLane], list[str]]:
    """Clean centre lines (and the matching half widths), drop degenerate lanes, drop edges to
    unknown ids and make successor / predecessor lists symmetric."""
    kept: list[SourceLane] = []
    dropped: list[str] = []
    for lane in lanes:
        out = clean_centerline(lane.centerline)
        if out is None:
            dropped.append(lane.id)
            continue
        xy, idx = out
        hw = None
        if lane.half_width_m is not None:
            src = np.asarray(lane.half_width_m, dtype=np.float64)
            if src.ndim == 2 and src.shape == (len(np.asarray(lane.centerline)), 2):
                hw = src[idx]
        kept.append(replace(lane, centerline=xy, half_width_m=hw))
    known = {lane.id for lane in kept}
    succ: dict[str, list[str]] = {
        lane.id: [x for x in dict.fromkeys(lane.successors) if x in known and x != lane.id]
        for lane in kept
    }
    for lane in kept:
        for p in lane.predecessors:
            if p in known and p != lane.id and lane.id not in succ[p]:
                succ[p].append(lane.id)
    pred: dict[str, list[str]] = defaultdict(list)
    for a, bs in succ.items():
        for b in bs:
            pred[b].append(a)
    return [replace(lane, successors=tuple(succ[lane.id]), predecessors=tuple(pred[lane.id]))
            for lane in kept], dropped


def build_lane_graph(
    name: str,
    lanes: Sequence[SourceLane],
    *,
    areas: Iterable[Area] = (),
    config: LaneGraphConfig = DEFAULT_LANE_GRAPH,
) -> LaneGraph:
    """Build the nuPlan-style map from source lanes (see the module docstring).

    Args:
        name: Map name.
        lanes: Source lanes; edges to unknown ids are dropped.
        areas: Extra areas (crosswalks, stop lines, generic drivable areas, car parks).
        config: Builder thresholds.

    Raises:
        ValueError: no usable lane.
    """
    lanes, dropped = _prepare(lanes)
    if not lanes:
        raise ValueError("no usable lane (every centre line is degenerate)")
    halves: list[FloatArray | None] = [
        _sanitized_half_widths(lane, len(lane.centerline), config)
        if _widened(lane) and lane.is_connector is not True else None
        for lane in lanes
    ]
    halves = limit_half_widths([lane.centerline for lane in lanes], halves,
                               max_half_m=config.max_half_width_m,
                               min_half_m=config.min_half_width_m)
    strips = [_make_strip(lane, lane.centerline, hw, config)
              for lane, hw in zip(lanes, halves, strict=True)]
    pieces = split_pieces(lanes, strips, config)
    connectors = merge_connector_paths(pieces, config)

    extra = list(areas)
    stop_of_source: dict[str, tuple[float, str]] = {}
    for lane, strip in zip(lanes, strips, strict=True):
        if lane.traffic_light_s_m is not None:
            s_stop = float(np.clip(lane.traffic_light_s_m, 0.0, strip.length))
            sid = f"tl-stop-{lane.id}"
            extra.append(_stop_line(strip, s_stop, sid))
            stop_of_source[lane.id] = (s_stop, sid)

    protos = lane_records(pieces, connectors)
    rb_members = group_lanes(protos, {k: pieces[k].kind for k in protos}, connectors, config)
    rb_of_lane = {m: rb for rb, members in rb_members.items() for m in members}
    final = [replace(protos[m], roadblock_id=rb, index=i)
             for rb, members in rb_members.items() for i, m in enumerate(members)]
    rbc_groups = group_connectors(connectors, rb_of_lane)
    rbc_of_conn = {c.id: rbc for rbc, (_, _, cs) in rbc_groups.items() for c in cs}
    conn_lanes, tl_sources = connector_records(connectors, rbc_of_conn, stop_of_source)
    conn_polys = {c.id: c.polygon for c in conn_lanes}
    intersections = intersection_areas(connectors)
    roadblocks = roadblock_records(protos, rb_members, rbc_groups, conn_polys, intersections)

    # Road segments: everything drivable outside the intersections.
    road = [lane.polygon for lane in final]
    road += [conn_polys[c.id] for c in connectors if not is_junction(c)]
    road_parts = sorted(polygon_parts(shapely.union_all(road)), key=lambda g: -g.area)
    road_areas = [Area(f"road-{k}", Layer.ROAD_SEGMENT, g) for k, g in enumerate(road_parts)]

    pieces_of_source: dict[str, list[str]] = defaultdict(list)
    for record in final:
        pieces_of_source[pieces[record.id].source].append(record.id)
    for c in connectors:
        for p in c.path:
            if c.id not in pieces_of_source[p.source]:
                pieces_of_source[p.source].append(c.id)
    m = Map.build(name, [*final, *conn_lanes], roadblocks, [*extra, *intersections, *road_areas])
    return LaneGraph(m, tl_sources, {k: tuple(v) for k, v in pieces_of_source.items()},
                     tuple(dropped))
