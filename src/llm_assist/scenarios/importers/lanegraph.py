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
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt
import shapely
from scipy.spatial import cKDTree
from shapely import STRtree

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.path import Path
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
    turn_type,
)
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock

FloatArray = npt.NDArray[np.float64]
LaneKind = Literal["vehicle", "bike"]


@dataclass(frozen=True, slots=True)
class LaneGraphConfig:
    """Thresholds of the lane-graph builder (all lengths in metres).

    Attributes:
        default_lane_width_m: Lane width where the source gives none (nuScenes connectors,
            Waymo lanes without boundaries). Typical urban lanes are 3.5-4 m wide.
        min_half_width_m: Smallest accepted half width from the source; smaller is replaced by
            half the default.
        max_half_width_m: Largest accepted half width (Waymo's "width" is the distance to the
            nearest boundary feature, sometimes a far road edge); larger is replaced likewise.
        conflict_core_radius_m: Half width of the centre-line cores whose overlap marks a conflict.
        conflict_min_area_m2: Core overlaps smaller than this are ignored.
        conflict_margin_m: Conflict stretches are padded by this on both sides.
        min_lane_length_m: Lane pieces shorter than this become connectors, and conflict
            stretches closer than this are merged.
        joint_connector_length_m: Length of the joint connectors carved off a lane's end.
        connect_tolerance_m: Endpoint distance for inferred connectivity.
        connect_heading_tolerance_rad: Heading agreement for inferred connectivity.
        neighbor_min_offset_m: Smallest lateral offset of two grouped lanes' centre lines.
        neighbor_max_offset_m: Largest lateral offset of two grouped lanes' centre lines.
        neighbor_heading_tolerance_rad: Heading agreement of grouped lanes.
        neighbor_min_overlap: Fraction of the shorter lane that must lie alongside the other.
        max_connector_paths: Cap on merged connector paths (beyond it, connector chains are kept
            unmerged rather than enumerated).
    """

    default_lane_width_m: float = 3.75
    min_half_width_m: float = 0.9
    max_half_width_m: float = 2.6
    conflict_core_radius_m: float = 1.0
    conflict_min_area_m2: float = 0.5
    conflict_margin_m: float = 1.0
    min_lane_length_m: float = 3.0
    joint_connector_length_m: float = 1.0
    connect_tolerance_m: float = 0.5
    connect_heading_tolerance_rad: float = 0.6
    neighbor_min_offset_m: float = 1.5
    neighbor_max_offset_m: float = 6.0
    neighbor_heading_tolerance_rad: float = 0.5
    neighbor_min_overlap: float = 0.5
    max_connector_paths: int = 20_000

    def __post_init__(self) -> None:
        for name in (
            "default_lane_width_m", "min_half_width_m", "max_half_width_m", "conflict_core_radius_m",
            "min_lane_length_m", "joint_connector_length_m", "connect_tolerance_m",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"LaneGraphConfig.{name} must be finite and > 0, got {value}")
        if self.min_half_width_m > self.max_half_width_m:
            raise ValueError("LaneGraphConfig: min_half_width_m > max_half_width_m")
        if not 0 < self.neighbor_min_overlap <= 1:
            raise ValueError("LaneGraphConfig.neighbor_min_overlap must be in (0, 1]")


DEFAULT_LANE_GRAPH = LaneGraphConfig()


@dataclass(frozen=True, slots=True, eq=False)
class SourceLane:
    """One lane as a source dataset gives it.

    Attributes:
        id: Source id (unique).
        centerline: ``(N, 2)`` centre line in the driving direction [m].
        successors: Ids of source lanes this one leads into (empty: unknown or none).
        predecessors: Ids of source lanes leading into this one.
        polygon: Lane surface from the source, if it has one.
        left_boundary: ``(M, 2)`` left edge from the source (CommonRoad), if any.
        right_boundary: ``(M, 2)`` right edge from the source, if any.
        half_width_m: ``(N, 2)`` left and right half widths per centre-line vertex, if known.
        speed_limit_mps: Speed limit, None where unknown (the importer fills defaults).
        is_connector: What the source says the lane is (nuScenes lane connectors, CommonRoad
            intersection lanelets); None lets the builder decide from geometry.
        traffic_light_s_m: Arc length of the stop point of a traffic light controlling the lane.
        kind: ``"vehicle"`` or ``"bike"`` (bike lanes never conflict with or group with vehicle
            lanes).
    """

    id: str
    centerline: FloatArray
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    polygon: shapely.Polygon | None = None
    left_boundary: FloatArray | None = None
    right_boundary: FloatArray | None = None
    half_width_m: FloatArray | None = None
    speed_limit_mps: float | None = None
    is_connector: bool | None = None
    traffic_light_s_m: float | None = None
    kind: LaneKind = "vehicle"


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


# -------------------------------------------------------------------------------------- pieces
@dataclass(eq=False)
class _Piece:
    id: str
    source: str
    s0: float
    s1: float
    strip: Strip
    is_connector: bool
    origin: str  # source | conflict | short | joint | plain
    speed_limit_mps: float | None
    kind: str
    succ: list[str] = field(default_factory=list)
    pred: list[str] = field(default_factory=list)


def _conflict_intervals(
    lanes: Sequence[SourceLane], xys: Sequence[FloatArray], cfg: LaneGraphConfig
) -> list[list[tuple[float, float]]]:
    """Per lane, the arc-length stretches where its core overlaps an unrelated lane's core."""
    n = len(lanes)
    out: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    if n < 2:
        return out
    lines = np.array([shapely.LineString(x) for x in xys], dtype=object)
    cores = shapely.buffer(lines, cfg.conflict_core_radius_m, cap_style="flat")
    index = {lane.id: i for i, lane in enumerate(lanes)}
    related: set[tuple[int, int]] = set()
    succ: list[set[int]] = [set() for _ in range(n)]
    for i, lane in enumerate(lanes):
        for other in lane.successors:
            j = index.get(other)
            if j is not None and j != i:
                succ[i].add(j)
        for other in lane.predecessors:
            j = index.get(other)
            if j is not None and j != i:
                succ[j].add(i)
    for i in range(n):
        for j in succ[i]:
            related.add((min(i, j), max(i, j)))
            # Two hops along the road: a short middle lane can let cores touch on curves.
            # (Siblings, two successors of one lane, are not related: they diverge.)
            short = arc_length(xys[j])[-1] < 2 * cfg.min_lane_length_m
            if lanes[j].is_connector is None and short:
                for k in succ[j]:
                    if k != i:
                        related.add((min(i, k), max(i, k)))
    tree = STRtree(cores)
    a, b = tree.query(cores, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return out
    need = np.array([lanes[i].is_connector is None for i in range(n)])
    kinds = np.array([lane.kind for lane in lanes])
    keep = (need[a] | need[b]) & (kinds[a] == kinds[b])
    keep &= np.array([(int(x), int(y)) not in related for x, y in zip(a, b, strict=True)], bool)
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return out
    inter = shapely.intersection(cores[a], cores[b])
    big = shapely.area(inter) > cfg.conflict_min_area_m2
    a, b, inter = a[big], b[big], inter[big]
    if len(a) == 0:
        return out
    coords, which = shapely.get_coordinates(inter, return_index=True)
    pts = shapely.points(coords)
    for side in (a, b):
        s = shapely.line_locate_point(lines[side[which]], pts)
        lo = np.full(len(side), np.inf)
        hi = np.full(len(side), -np.inf)
        np.minimum.at(lo, which, s)
        np.maximum.at(hi, which, s)
        for lane_i, s_lo, s_hi in zip(side, lo, hi, strict=True):
            if need[lane_i] and np.isfinite(s_lo):
                out[int(lane_i)].append((float(s_lo), float(s_hi)))
    return out


def _clean_intervals(
    intervals: list[tuple[float, float]], length: float, cfg: LaneGraphConfig
) -> list[tuple[float, float]]:
    """Pad, merge close stretches and snap stretches near the ends to the ends."""
    m = cfg.conflict_margin_m
    iv = sorted((max(0.0, a - m), min(length, b + m)) for a, b in intervals)
    merged: list[list[float]] = []
    for a, b in iv:
        if merged and a - merged[-1][1] < cfg.min_lane_length_m:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    if merged and merged[0][0] < cfg.min_lane_length_m:
        merged[0][0] = 0.0
    if merged and merged[-1][1] > length - cfg.min_lane_length_m:
        merged[-1][1] = length
    return [(a, b) for a, b in merged if b - a > EPS]


def _split_source(
    lane: SourceLane, strip: Strip, conflicts: list[tuple[float, float]], cfg: LaneGraphConfig
) -> list[_Piece]:
    length = strip.length
    if lane.is_connector is not None:
        base = [(0.0, length)] if lane.is_connector else []
        origin = "source"
    else:
        base = list(conflicts)
        origin = "conflict"
    if lane.traffic_light_s_m is not None:
        s_stop = float(np.clip(lane.traffic_light_s_m, 0.0, length))
        base.append((s_stop, min(length, s_stop + cfg.conflict_margin_m)))
    if lane.is_connector:
        intervals = [(0.0, length)]
    else:
        intervals = _clean_intervals(base, length, cfg) if base else []
    cuts: list[tuple[float, float, bool]] = []
    cursor = 0.0
    for a, b in intervals:
        if a > cursor + EPS:
            cuts.append((cursor, a, False))
        cuts.append((a, b, True))
        cursor = b
    if cursor < length - EPS:
        cuts.append((cursor, length, False))
    pieces = []
    for k, (a, b, is_conn) in enumerate(cuts):
        pid = lane.id if len(cuts) == 1 else f"{lane.id}#{k}"
        sub = strip if len(cuts) == 1 else strip.slice(a, b)
        kind_origin = origin if is_conn else "plain"
        if not is_conn and b - a < cfg.min_lane_length_m:
            is_conn, kind_origin = True, "short"
        pieces.append(_Piece(pid, lane.id, a, b, sub, is_conn, kind_origin, lane.speed_limit_mps,
                             lane.kind))
    for p, q in itertools.pairwise(pieces):
        p.succ.append(q.id)
        q.pred.append(p.id)
    return pieces


def _carve_joints(pieces: dict[str, _Piece], cfg: LaneGraphConfig) -> None:
    """Insert a joint connector at the end of every lane piece that leads into a lane piece."""
    for pid in list(pieces):
        p = pieces[pid]
        if p.is_connector or not any(not pieces[q].is_connector for q in p.succ):
            continue
        cut = min(cfg.joint_connector_length_m, 0.3 * p.strip.length)
        s_cut = p.strip.length - cut
        tail = _Piece(f"{p.id}~", p.source, p.s0 + s_cut, p.s1, p.strip.slice(s_cut, p.strip.length),
                      True, "joint", p.speed_limit_mps, p.kind, succ=list(p.succ), pred=[p.id])
        for q in p.succ:
            pieces[q].pred = [tail.id if x == p.id else x for x in pieces[q].pred]
        p.strip = p.strip.slice(0.0, s_cut)
        p.s1 = p.s0 + s_cut
        p.succ = [tail.id]
        pieces[tail.id] = tail


@dataclass(eq=False)
class _Connector:
    id: str
    path: list[_Piece]
    incoming: list[str]
    outgoing: list[str]


def _merge_connector_paths(pieces: dict[str, _Piece], cfg: LaneGraphConfig) -> list[_Connector]:
    """One connector per path of connector pieces from a lane (or a dead end) to a lane."""
    conns = {k: p for k, p in pieces.items() if p.is_connector}

    def lane_preds(c: _Piece) -> list[str]:
        return [x for x in c.pred if not pieces[x].is_connector]

    def lane_succs(c: _Piece) -> list[str]:
        return [x for x in c.succ if not pieces[x].is_connector]

    def conn_succs(c: _Piece) -> list[str]:
        return [x for x in c.succ if pieces[x].is_connector]

    paths: list[list[_Piece]] = []
    overflow = False
    starts = [c for c in conns.values() if lane_preds(c) or not c.pred]
    for start in starts:
        stack: list[list[_Piece]] = [[start]]
        while stack:
            path = stack.pop()
            node = path[-1]
            nxt = [q for q in conn_succs(node) if pieces[q] not in path]
            if lane_succs(node) or not nxt:
                paths.append(path)
            for q in reversed(nxt):
                stack.append([*path, pieces[q]])
            if len(paths) > cfg.max_connector_paths:
                overflow = True
                break
        if overflow:
            break
    covered = {p.id for path in paths for p in path}
    if overflow:
        paths, covered = [], set()
    for c in conns.values():  # isolated rings, or everything when the enumeration overflowed
        if c.id not in covered:
            paths.append([c])
    out = []
    seen: set[str] = set()
    for path in paths:
        cid = "+".join(p.id for p in path)
        if cid in seen:
            continue
        seen.add(cid)
        incoming = lane_preds(path[0]) if not overflow else list(path[0].pred)
        outgoing = lane_succs(path[-1]) if not overflow else list(path[-1].succ)
        out.append(_Connector(cid, path, incoming, outgoing))
    return out


# ------------------------------------------------------------------------------------ grouping
class _Groups:
    """Union-find over lane ids with a "never group successive lanes" guard."""

    def __init__(self, ids: Sequence[str], follows: Mapping[str, set[str]]) -> None:
        self.parent = {i: i for i in ids}
        self.members = {i: {i} for i in ids}
        self.reach = {i: set(follows.get(i, set())) for i in ids}

    def find(self, i: str) -> str:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, a: str, b: str) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        if self.reach[ra] & self.members[rb] or self.reach[rb] & self.members[ra]:
            return False
        self.parent[rb] = ra
        self.members[ra] |= self.members.pop(rb)
        self.reach[ra] |= self.reach.pop(rb)
        return True


def _adjacent_pairs(
    lanes: Sequence[Lane], kinds: Mapping[str, str], cfg: LaneGraphConfig
) -> list[tuple[float, str, str]]:
    """Laterally adjacent same-direction lane pairs with an overlap score (best first)."""
    if len(lanes) < 2:
        return []
    polys = np.array([lane.polygon for lane in lanes], dtype=object)
    tree = STRtree(polys)
    a, b = tree.query(polys, predicate="dwithin", distance=1.0)
    keep = a < b
    pairs = []
    fr = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    for i, j in zip(a[keep], b[keep], strict=True):
        la, lb = lanes[int(i)], lanes[int(j)]
        if kinds[la.id] != kinds[lb.id]:
            continue
        short, long_ = (la, lb) if la.baseline.length <= lb.baseline.length else (lb, la)
        samples = short.baseline.interpolate(fr * short.baseline.length)
        sl = long_.baseline.frenet(samples[:, :2])
        along = (sl[:, 0] > EPS) & (sl[:, 0] < long_.baseline.length - EPS)
        if along.mean() < cfg.neighbor_min_overlap:
            continue
        lat = sl[along, 1]
        if not (np.all(lat > 0) or np.all(lat < 0)):
            continue
        off = np.abs(lat)
        if off.min() < cfg.neighbor_min_offset_m or off.max() > cfg.neighbor_max_offset_m:
            continue
        ref_h = long_.baseline.interpolate(sl[along, 0])[:, 2]
        if np.max(np.abs(wrap_angle(samples[along, 2] - ref_h))) > cfg.neighbor_heading_tolerance_rad:
            continue
        pairs.append((float(along.mean()) - 0.01 * float(off.mean()), la.id, lb.id))
    pairs.sort(key=lambda t: (-t[0], t[1], t[2]))
    return pairs


def _edge_path(edge: FloatArray, centre: FloatArray) -> Path:
    """A boundary path; an edge collapsed to a point (inside of a tight turn) keeps 2 vertices."""
    path = Path(edge)
    if len(path) >= 2:
        return path
    d = centre[-1] - centre[0]
    d = d / max(float(np.hypot(*d)), 1e-9) * 1e-3
    return Path(np.vstack([edge[0], edge[0] + d]))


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


def _pieces(lanes: Sequence[SourceLane], strips: Sequence[Strip], cfg: LaneGraphConfig
            ) -> dict[str, _Piece]:
    """Split every source lane, link the pieces along and across lanes, carve joints."""
    conflicts = _conflict_intervals(lanes, [lane.centerline for lane in lanes], cfg)
    pieces: dict[str, _Piece] = {}
    first: dict[str, _Piece] = {}
    last: dict[str, _Piece] = {}
    for lane, strip, conf in zip(lanes, strips, conflicts, strict=True):
        split = _split_source(lane, strip, conf, cfg)
        pieces.update((p.id, p) for p in split)
        first[lane.id], last[lane.id] = split[0], split[-1]
    for lane in lanes:
        for nxt in lane.successors:
            a, b = last[lane.id], first[nxt]
            if b.id not in a.succ:
                a.succ.append(b.id)
                b.pred.append(a.id)
    _carve_joints(pieces, cfg)
    return pieces


def _lane_records(pieces: Mapping[str, _Piece], connectors: Sequence[_Connector]
                  ) -> dict[str, Lane]:
    """Lane records (without their roadblock yet), with connector edges."""
    leaving: dict[str, list[str]] = defaultdict(list)
    entering: dict[str, list[str]] = defaultdict(list)
    for c in connectors:
        for x in c.incoming:
            leaving[x].append(c.id)
        for x in c.outgoing:
            entering[x].append(c.id)
    out = {}
    for p in pieces.values():
        if not p.is_connector:
            out[p.id] = Lane(p.id, "", p.strip.polygon, *_paths(p.strip), p.speed_limit_mps,
                             tuple(entering[p.id]), tuple(leaving[p.id]))
    return out


def _paths(strip: Strip) -> tuple[Path, Path, Path]:
    return Path(strip.xy), _edge_path(strip.left, strip.xy), _edge_path(strip.right, strip.xy)


def _group_lanes(lanes: Mapping[str, Lane], kinds: Mapping[str, str],
                 connectors: Sequence[_Connector], cfg: LaneGraphConfig) -> dict[str, list[str]]:
    """Roadblock id -> member lane ids ordered left to right."""
    follows: dict[str, set[str]] = defaultdict(set)
    for c in connectors:
        for x in c.incoming:
            for y in c.outgoing:
                follows[x].add(y)
                follows[y].add(x)
    groups = _Groups(list(lanes), follows)
    for _, a_id, b_id in _adjacent_pairs(list(lanes.values()), kinds, cfg):
        groups.union(a_id, b_id)
    out: dict[str, list[str]] = {}
    for root, members in groups.members.items():
        ref = max(members, key=lambda m: (lanes[m].baseline.length, m))
        ref_base = lanes[ref].baseline
        lat = {m: float(ref_base.frenet(lanes[m].baseline.interpolate(
            0.5 * lanes[m].baseline.length)[:2])[1]) for m in members}
        out[f"rb-{ref}"] = sorted(members, key=lambda m: (-lat[m], m))
        del root
    return out


def _group_connectors(connectors: Sequence[_Connector], rb_of_lane: Mapping[str, str]
                      ) -> dict[str, tuple[tuple[str, ...], tuple[str, ...], list[_Connector]]]:
    """Roadblock-connector id -> (incoming roadblocks, outgoing roadblocks, connectors)."""
    out: dict[str, tuple[tuple[str, ...], tuple[str, ...], list[_Connector]]] = {}
    by_key: dict[tuple[tuple[str, ...], tuple[str, ...]], str] = {}
    for c in connectors:
        ins = tuple(sorted({rb_of_lane[x] for x in c.incoming if x in rb_of_lane}))
        outs = tuple(sorted({rb_of_lane[x] for x in c.outgoing if x in rb_of_lane}))
        key = (ins, outs) if (ins or outs) else (("",), (c.id,))
        if key not in by_key:
            by_key[key] = f"rbc-{c.id}"
            out[by_key[key]] = (ins, outs, [])
        out[by_key[key]][2].append(c)
    return out


def _connector_records(
    connectors: Sequence[_Connector], rbc_of_conn: Mapping[str, str],
    stop_of_source: Mapping[str, tuple[float, str]],
) -> tuple[list[Lane], dict[str, str]]:
    """Connector records and, per traffic-light connector, its controlling source lane."""
    records: list[Lane] = []
    tl_sources: dict[str, str] = {}
    for c in connectors:
        strip = c.path[0].strip if len(c.path) == 1 else Strip.concatenate([p.strip for p in c.path])
        stops: list[str] = []
        for p in c.path:
            if p.source in stop_of_source:
                s_stop, sid = stop_of_source[p.source]
                if p.s0 - 0.05 <= s_stop < p.s1 - 0.05:
                    stops.append(sid)
                    tl_sources.setdefault(c.id, p.source)
        limits = [p.speed_limit_mps for p in c.path if p.speed_limit_mps is not None]
        base, left, right = _paths(strip)
        records.append(Lane(
            c.id, rbc_of_conn[c.id], strip.polygon, base, left, right,
            min(limits) if limits else None, tuple(c.incoming), tuple(c.outgoing),
            is_connector=True, stop_line_ids=tuple(dict.fromkeys(stops)),
            turn_type=turn_type(base),
        ))
    return records, tl_sources


def _is_junction(c: _Connector) -> bool:
    return any(p.origin in ("conflict", "source") for p in c.path)


def _intersection_areas(connectors: Sequence[_Connector]) -> list[Area]:
    """Connected unions of the conflict (and source-declared) connector pieces."""
    polys = [p.strip.polygon for c in connectors for p in c.path
             if p.origin in ("conflict", "source")]
    if not polys:
        return []
    parts = sorted(polygon_parts(shapely.union_all(polys)), key=lambda g: -g.area)
    return [Area(f"ix-{k}", Layer.INTERSECTION, part) for k, part in enumerate(parts)]


def _roadblock_records(
    lanes: Mapping[str, Lane], rb_members: Mapping[str, list[str]],
    rbc_groups: Mapping[str, tuple[tuple[str, ...], tuple[str, ...], list[_Connector]]],
    conn_polys: Mapping[str, shapely.Polygon], intersections: Sequence[Area],
) -> list[Roadblock]:
    rb_out: dict[str, set[str]] = defaultdict(set)
    rb_in: dict[str, set[str]] = defaultdict(set)
    for rbc_id, (ins, outs, _) in rbc_groups.items():
        for r in ins:
            rb_out[r].add(rbc_id)
        for r in outs:
            rb_in[r].add(rbc_id)
    out = [
        Roadblock(rb_id, single_polygon([lanes[m].polygon for m in members]), tuple(members),
                  tuple(sorted(rb_in[rb_id])), tuple(sorted(rb_out[rb_id])))
        for rb_id, members in rb_members.items()
    ]
    ix_tree = STRtree(np.array([a.polygon for a in intersections], dtype=object)) \
        if intersections else None
    for rbc_id, (ins, outs, members_c) in rbc_groups.items():
        poly = single_polygon([conn_polys[c.id] for c in members_c])
        ix_id = None
        if ix_tree is not None and any(_is_junction(c) for c in members_c):
            hits = ix_tree.query(poly, predicate="intersects")
            if len(hits):
                overlap = [intersections[int(h)].polygon.intersection(poly).area for h in hits]
                ix_id = intersections[int(hits[int(np.argmax(overlap))])].id
        out.append(Roadblock(rbc_id, poly, tuple(c.id for c in members_c), ins, outs,
                             is_connector=True, intersection_id=ix_id))
    return out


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
    pieces = _pieces(lanes, strips, config)
    connectors = _merge_connector_paths(pieces, config)

    extra = list(areas)
    stop_of_source: dict[str, tuple[float, str]] = {}
    for lane, strip in zip(lanes, strips, strict=True):
        if lane.traffic_light_s_m is not None:
            s_stop = float(np.clip(lane.traffic_light_s_m, 0.0, strip.length))
            sid = f"tl-stop-{lane.id}"
            extra.append(_stop_line(strip, s_stop, sid))
            stop_of_source[lane.id] = (s_stop, sid)

    protos = _lane_records(pieces, connectors)
    rb_members = _group_lanes(protos, {k: pieces[k].kind for k in protos}, connectors, config)
    rb_of_lane = {m: rb for rb, members in rb_members.items() for m in members}
    final = [replace(protos[m], roadblock_id=rb, index=i)
             for rb, members in rb_members.items() for i, m in enumerate(members)]
    rbc_groups = _group_connectors(connectors, rb_of_lane)
    rbc_of_conn = {c.id: rbc for rbc, (_, _, cs) in rbc_groups.items() for c in cs}
    conn_lanes, tl_sources = _connector_records(connectors, rbc_of_conn, stop_of_source)
    conn_polys = {c.id: c.polygon for c in conn_lanes}
    intersections = _intersection_areas(connectors)
    roadblocks = _roadblock_records(protos, rb_members, rbc_groups, conn_polys, intersections)

    # Road segments: everything drivable outside the intersections.
    road = [lane.polygon for lane in final]
    road += [conn_polys[c.id] for c in connectors if not _is_junction(c)]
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
