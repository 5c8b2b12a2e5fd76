"""Steps 1 and 2 of the lane-graph builder (see ``lanegraph``): split source lanes into lane and
connector pieces (at conflicts, traffic-light stop points, short stretches), carve joint
connectors between lanes that follow each other, and merge chains of connector pieces into one
connector per path from a lane to a lane."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from shapely import STRtree

from llm_assist.scenarios.importers.lanegeometry import EPS, Strip, arc_length
from llm_assist.scenarios.importers.lanesource import LaneGraphConfig, SourceLane

FloatArray = npt.NDArray[np.float64]


@dataclass(eq=False)
class Piece:
    """The stretch ``[s0, s1]`` of one source lane that becomes a lane or part of a connector,
    with its links to the pieces before and after it."""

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
) -> list[Piece]:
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
        pieces.append(Piece(pid, lane.id, a, b, sub, is_conn, kind_origin, lane.speed_limit_mps,
                             lane.kind))
    for p, q in itertools.pairwise(pieces):
        p.succ.append(q.id)
        q.pred.append(p.id)
    return pieces


def _carve_joints(pieces: dict[str, Piece], cfg: LaneGraphConfig) -> None:
    """Insert a joint connector at the end of every lane piece that leads into a lane piece."""
    for pid in list(pieces):
        p = pieces[pid]
        if p.is_connector or not any(not pieces[q].is_connector for q in p.succ):
            continue
        cut = min(cfg.joint_connector_length_m, 0.3 * p.strip.length)
        s_cut = p.strip.length - cut
        tail = Piece(f"{p.id}~", p.source, p.s0 + s_cut, p.s1, p.strip.slice(s_cut, p.strip.length),
                      True, "joint", p.speed_limit_mps, p.kind, succ=list(p.succ), pred=[p.id])
        for q in p.succ:
            pieces[q].pred = [tail.id if x == p.id else x for x in pieces[q].pred]
        p.strip = p.strip.slice(0.0, s_cut)
        p.s1 = p.s0 + s_cut
        p.succ = [tail.id]
        pieces[tail.id] = tail


@dataclass(eq=False)
class Connector:
    """A path of connector pieces from a lane (or a dead end) to a lane; its id joins theirs."""

    id: str
    path: list[Piece]
    incoming: list[str]
    outgoing: list[str]


def merge_connector_paths(pieces: dict[str, Piece], cfg: LaneGraphConfig) -> list[Connector]:
    """One connector per path of connector pieces from a lane (or a dead end) to a lane."""
    conns = {k: p for k, p in pieces.items() if p.is_connector}

    def lane_preds(c: Piece) -> list[str]:
        return [x for x in c.pred if not pieces[x].is_connector]

    def lane_succs(c: Piece) -> list[str]:
        return [x for x in c.succ if not pieces[x].is_connector]

    def conn_succs(c: Piece) -> list[str]:
        return [x for x in c.succ if pieces[x].is_connector]

    paths: list[list[Piece]] = []
    overflow = False
    starts = [c for c in conns.values() if lane_preds(c) or not c.pred]
    for start in starts:
        stack: list[list[Piece]] = [[start]]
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
        out.append(Connector(cid, path, incoming, outgoing))
    return out


def split_pieces(lanes: Sequence[SourceLane], strips: Sequence[Strip], cfg: LaneGraphConfig
                 ) -> dict[str, Piece]:
    """Split every source lane, link the pieces along and across lanes, carve joints."""
    conflicts = _conflict_intervals(lanes, [lane.centerline for lane in lanes], cfg)
    pieces: dict[str, Piece] = {}
    first: dict[str, Piece] = {}
    last: dict[str, Piece] = {}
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
