"""Step 3 of the lane-graph builder (see ``lanegraph``): group lanes into roadblocks (greedy union
of laterally adjacent, same-direction lanes) and connectors into roadblock connectors, and make
the map's lane, connector, roadblock and intersection records."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt
import shapely
from shapely import STRtree

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.path import Path
from llm_assist.scenarios.importers.lanegeometry import (
    EPS,
    Strip,
    polygon_parts,
    single_polygon,
    turn_type,
)
from llm_assist.scenarios.importers.lanepieces import Connector, Piece
from llm_assist.scenarios.importers.lanesource import LaneGraphConfig
from llm_assist.world.map import Area, Lane, Layer, Roadblock

FloatArray = npt.NDArray[np.float64]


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


def lane_records(pieces: Mapping[str, Piece], connectors: Sequence[Connector]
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


def group_lanes(lanes: Mapping[str, Lane], kinds: Mapping[str, str],
                 connectors: Sequence[Connector], cfg: LaneGraphConfig) -> dict[str, list[str]]:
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


def group_connectors(connectors: Sequence[Connector], rb_of_lane: Mapping[str, str]
                      ) -> dict[str, tuple[tuple[str, ...], tuple[str, ...], list[Connector]]]:
    """Roadblock-connector id -> (incoming roadblocks, outgoing roadblocks, connectors)."""
    out: dict[str, tuple[tuple[str, ...], tuple[str, ...], list[Connector]]] = {}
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


def connector_records(
    connectors: Sequence[Connector], rbc_of_conn: Mapping[str, str],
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


def is_junction(c: Connector) -> bool:
    return any(p.origin in ("conflict", "source") for p in c.path)


def intersection_areas(connectors: Sequence[Connector]) -> list[Area]:
    """Connected unions of the conflict (and source-declared) connector pieces."""
    polys = [p.strip.polygon for c in connectors for p in c.path
             if p.origin in ("conflict", "source")]
    if not polys:
        return []
    parts = sorted(polygon_parts(shapely.union_all(polys)), key=lambda g: -g.area)
    return [Area(f"ix-{k}", Layer.INTERSECTION, part) for k, part in enumerate(parts)]


def roadblock_records(
    lanes: Mapping[str, Lane], rb_members: Mapping[str, list[str]],
    rbc_groups: Mapping[str, tuple[tuple[str, ...], tuple[str, ...], list[Connector]]],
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
        if ix_tree is not None and any(is_junction(c) for c in members_c):
            hits = ix_tree.query(poly, predicate="intersects")
            if len(hits):
                overlap = [intersections[int(h)].polygon.intersection(poly).area for h in hits]
                ix_id = intersections[int(hits[int(np.argmax(overlap))])].id
        out.append(Roadblock(rbc_id, poly, tuple(c.id for c in members_c), ins, outs,
                             is_connector=True, intersection_id=ix_id))
    return out
