"""Map association of ego poses: nuPlan's route extraction (``route_extractor.py``).

Everything here works on lane / lane-connector ids. Point-in-polygon tests for a whole pose
sequence are answered by one vectorised STRtree query (:class:`PointLookup`); the sequential
rules of nuPlan (candidate sets carried from one sample to the next, the clean-up of ambiguous
lane-connector entries, the corner candidate seeding quirk) then run on small id tuples.

Semantics (those of nuPlan's map API):

* ``current_route_objects(p)``: the lane whose polygon strictly contains ``p`` (the first one,
  where nuPlan would raise on several), else every lane connector containing ``p``;
* ``with_candidates(p, C)``: members of ``C`` containing ``p``; if none and ``|C| = 1``, the
  outgoing edges of that member containing ``p``.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.indices import BoxCorner
from llm_assist.core.path import Path
from llm_assist.world.map import Lane, Layer, Map

FloatArray = npt.NDArray[np.float64]
RouteEntry = tuple[str, ...]
"""Ids of the lanes / lane connectors associated with one pose (possibly empty)."""
CornersEntry = tuple[RouteEntry, RouteEntry, RouteEntry, RouteEntry]
"""Route entries of the four footprint corners, in ``BoxCorner`` order (FL, RL, RR, FR)."""

PROXIMAL_CONNECTOR_DISTANCE_M = 5.0
"""get_route keeps the previous lane connectors within this distance of a stray pose."""


# ------------------------------------------------------------------------------ map queries
@dataclass(frozen=True, eq=False)
class MapQueries:
    """Cached, vectorised lookups on one map used by the metrics."""

    map: Map

    @cached_property
    def _lane_polygons(self) -> dict[str, shapely.Polygon]:
        return {k: v.polygon for k, v in self.map.lanes.items()}

    def lane(self, lane_id: str) -> Lane:
        """A lane or connector record."""
        return self.map.lanes[lane_id]

    def is_connector(self, lane_id: str) -> bool:
        """True for lane connectors."""
        return self.map.lanes[lane_id].is_connector

    def distance(self, lane_id: str, point: npt.ArrayLike) -> float:
        """Distance from a point to a lane's / connector's polygon (0 inside)."""
        p = np.asarray(point, dtype=np.float64)
        return float(shapely.distance(self._lane_polygons[lane_id], shapely.Point(p[0], p[1])))

    def lookup(self, points: npt.ArrayLike) -> PointLookup:
        """Lanes and connectors strictly containing each point ``(M, 2)``."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        lanes = self.map.objects_at_points(Layer.LANE, pts)
        conns = self.map.objects_at_points(Layer.LANE_CONNECTOR, pts)
        return PointLookup(pts, [tuple(x) for x in lanes], [tuple(x) for x in conns])

    def in_layer(self, layer: Layer, points: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Strict containment of each point in any polygon of a layer."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.map.layer_objects(layer):
            return np.zeros(len(pts), dtype=bool)
        return self.map.points_in_layer(layer, pts)


_QUERIES: weakref.WeakKeyDictionary[Map, MapQueries] = weakref.WeakKeyDictionary()


def map_queries(m: Map) -> MapQueries:
    """The (cached) query helper of a map."""
    q = _QUERIES.get(m)
    if q is None:
        q = MapQueries(m)
        _QUERIES[m] = q
    return q


@dataclass(frozen=True, eq=False)
class PointLookup:
    """Containment of a batch of points in lanes and lane connectors.

    Attributes:
        points: ``(M, 2)`` query points.
        lanes: Per point, the lanes containing it (map order).
        connectors: Per point, the lane connectors containing it (map order).
    """

    points: FloatArray
    lanes: list[RouteEntry]
    connectors: list[RouteEntry]
    _sets: list[frozenset[str]] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        self._sets.extend(frozenset(a + b) for a, b in zip(self.lanes, self.connectors, strict=True))

    def contains(self, index: int, lane_id: str) -> bool:
        """Does the polygon of ``lane_id`` strictly contain point ``index``."""
        return lane_id in self._sets[index]

    def current_route_objects(self, index: int) -> RouteEntry:
        """The lane containing the point, else all connectors containing it."""
        lanes = self.lanes[index]
        return lanes[:1] if lanes else self.connectors[index]

    def with_candidates(self, index: int, candidates: Sequence[str], queries: MapQueries
                        ) -> RouteEntry:
        """Candidates containing the point; else, for a single candidate, its outgoing edges
        containing the point."""
        inside = tuple(c for c in candidates if self.contains(index, c))
        if not inside and len(candidates) == 1:
            inside = tuple(e for e in queries.lane(candidates[0]).outgoing
                           if self.contains(index, e))
        return inside


# ------------------------------------------------------------------------------- get_route
def get_route(queries: MapQueries, points: npt.ArrayLike) -> list[RouteEntry]:
    """nuPlan's ``get_route``: the lanes / connectors of each pose, carried forward.

    Args:
        queries: Map lookups.
        points: ``(N, 2)`` poses (ego centres).

    Returns:
        One entry per pose, after :func:`remove_extra_lane_connectors`.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        raise ValueError("get_route needs at least one pose")
    look = queries.lookup(pts)
    in_intersection: npt.NDArray[np.bool_] | None = None
    route: list[RouteEntry] = []
    current: RouteEntry = ()
    for k in range(len(pts)):
        if current:
            current = look.with_candidates(k, current, queries)
        if not current:
            current = look.current_route_objects(k)
            prev = route[-1] if route else ()
            if k > 1 and prev and queries.is_connector(prev[0]):
                if current:
                    stray = queries.is_connector(current[0])
                else:
                    if in_intersection is None:  # computed lazily: rarely needed
                        in_intersection = queries.in_layer(Layer.INTERSECTION, pts)
                    stray = bool(in_intersection[k])
                if stray:
                    near = tuple(o for o in prev if queries.distance(o, pts[k])
                                 < PROXIMAL_CONNECTOR_DISTANCE_M)
                    if near:
                        current = near
        route.append(current)
    return remove_extra_lane_connectors(route, queries)


def remove_extra_lane_connectors(route: list[RouteEntry], queries: MapQueries
                                 ) -> list[RouteEntry]:
    """Resolve ambiguous multi-connector entries backwards from the end of the route.

    For k from the second-to-last entry down, with E the original entry k and F the (already
    rewritten) entry k+1, and only if ``|E| > 1``: (a) if ``|E| > |F|`` and every id of F is in
    E, entry k becomes F (F may be empty); (b) if F starts with a lane, the members of E that are
    incoming edges of that lane replace entry k if there are any.
    """
    out = list(route)
    for k in range(len(out) - 2, -1, -1):
        original = route[k]
        if len(original) <= 1:
            continue
        following = out[k + 1]
        if len(original) > len(following) and all(o in original for o in following):
            out[k] = following
        if following and not queries.is_connector(following[0]):
            incoming = queries.lane(following[0]).incoming
            keep = tuple(o for o in original if o in incoming)
            if keep:
                out[k] = keep
    return out


def get_route_simplified(route: Sequence[RouteEntry]) -> list[RouteEntry]:
    """Drop leading empty entries, then keep an entry only if non-empty and sharing no id with
    the last kept one."""
    simplified: list[RouteEntry] = []
    for entry in route:
        if not entry:
            continue
        if not simplified or not set(simplified[-1]) & set(entry):
            simplified.append(entry)
    return simplified


# ---------------------------------------------------------------------------- corners route
def extract_corners_route(queries: MapQueries, corners: npt.ArrayLike, *, seed_index: int = 1
                          ) -> list[CornersEntry]:
    """nuPlan's ``extract_corners_route`` for footprint corners ``(N, 4, 2)``.

    Each corner is first matched against the union of every corner's objects at the previous
    sample, falling back to a fresh map search. At sample ``seed_index`` (nuPlan: 1, a quirk) a
    fresh search also feeds the candidate set of the remaining corners of that sample.
    """
    c = np.asarray(corners, dtype=np.float64)
    n = len(c)
    look = queries.lookup(c.reshape(-1, 2))
    out: list[CornersEntry] = []
    candidates: list[str] = []
    for k in range(n):
        entries: list[RouteEntry] = []
        next_candidates: list[str] = []
        for corner in BoxCorner:
            index = k * len(BoxCorner) + corner
            objs: RouteEntry = ()
            if candidates:
                objs = look.with_candidates(index, candidates, queries)
            if not objs:
                objs = look.current_route_objects(index)
                if k == seed_index:
                    candidates += [o for o in objs if o not in candidates]
            next_candidates += [o for o in objs if o not in next_candidates]
            entries.append(objs)
        out.append((entries[0], entries[1], entries[2], entries[3]))
        candidates = next_candidates
    return out


def _edges(queries: MapQueries, ids: RouteEntry, outgoing: bool) -> set[str]:
    out: set[str] = set()
    for i in ids:
        lane = queries.lane(i)
        out.update(lane.outgoing if outgoing else lane.incoming)
    return out


def common_or_connected_route_objects(queries: MapQueries, entry: CornersEntry
                                      ) -> frozenset[str] | None:
    """The lanes / connectors shared by (or connecting) the four corners.

    Returns:
        An empty set when no corner is on a lane (off-lane); None when some but not all are, or
        when the corners are in lanes that are neither common nor connected (straddling);
        otherwise the common ids, or the connecting ids.
    """
    fl, rl, rr, fr = entry
    empty = [not e for e in entry]
    if all(empty):
        return frozenset()
    if any(empty):
        return None
    sets = [set(e) for e in entry]
    common = set.intersection(*sets)
    if common:
        return frozenset(common)
    rr_or_out = set(rr) | _edges(queries, rr, outgoing=True)
    rl_or_out = set(rl) | _edges(queries, rl, outgoing=True)
    if not ((set(rl) & rr_or_out) | (set(rr) & rl_or_out)):
        return None
    fl_or_in = set(fl) | _edges(queries, fl, outgoing=False)
    fr_or_in = set(fr) | _edges(queries, fr, outgoing=False)
    connected = (fl_or_in & rr_or_out) & (fr_or_in & rl_or_out)
    return frozenset(connected) if connected else None


def common_or_connected_per_sample(queries: MapQueries, corners_route: Sequence[CornersEntry]
                                   ) -> list[frozenset[str] | None]:
    """:func:`common_or_connected_route_objects` for every sample (recomputed on change only)."""
    out: list[frozenset[str] | None] = []
    prev: CornersEntry | None = None
    value: frozenset[str] | None = None
    for entry in corners_route:
        if entry != prev:
            value = common_or_connected_route_objects(queries, entry)
        out.append(value)
        prev = entry
    return out


# ----------------------------------------------------------------------------- lane changes
@dataclass(frozen=True, slots=True)
class LaneChange:
    """One lane change: starts when the corners leave a common lane, ends when they share one.

    Attributes:
        start_time_us: First sample with the corners in different lanes.
        duration_us: Until the sample that closed it (or the last sample).
        initial: The common lanes before the change.
        final: The common lanes after it (None if it never completed or left the lanes).
        success: Ended in a lane other than the initial one (or its successors).
    """

    start_time_us: int
    duration_us: int
    initial: frozenset[str]
    final: frozenset[str] | None
    success: bool


def find_lane_changes(queries: MapQueries, time_us: npt.ArrayLike,
                      common: Sequence[frozenset[str] | None]) -> list[LaneChange]:
    """nuPlan's ``find_lane_changes`` on the per-sample common-or-connected sets."""
    t = [int(x) for x in np.asarray(time_us)]
    changes: list[LaneChange] = []
    open_start: tuple[int, frozenset[str]] | None = None
    for k in range(1, len(common)):
        current = common[k]
        if open_start is None:
            previous = common[k - 1]
            if current is None and previous:
                open_start = (t[k], previous)
        elif current is not None:
            start, initial = open_start
            if not current:
                changes.append(LaneChange(start, t[k] - start, initial, None, False))
            else:
                allowed = set(initial) | _edges(queries, tuple(initial), outgoing=True)
                changes.append(LaneChange(start, t[k] - start, initial, current,
                                          not (allowed & current)))
            open_start = None
    if open_start is not None:
        start, initial = open_start
        changes.append(LaneChange(start, t[-1] - start, initial, None, False))
    return changes


# ------------------------------------------------------------------ progress along the route
@dataclass(frozen=True, eq=False)
class RoadblockPair:
    """One roadblock of the expert route with the baseline of the lane the expert used."""

    roadblock_id: str
    polygon: shapely.Polygon
    baseline: Path

    @cached_property
    def first_point(self) -> FloatArray:
        """First baseline vertex."""
        return self.baseline.xy[0]

    @cached_property
    def last_point(self) -> FloatArray:
        """Last baseline vertex."""
        return self.baseline.xy[-1]

    def project(self, point: FloatArray) -> float:
        """Arc length of the nearest baseline point."""
        return float(self.baseline.project(point))


def roadblock_pairs(queries: MapQueries, simplified_route: Sequence[RouteEntry]
                    ) -> list[RoadblockPair]:
    """nuPlan's ``get_route_baseline_roadblock_linkedlist`` as a list (next = index + 1)."""
    pairs: list[RoadblockPair] = []
    prev_id: str | None = None
    for entry in simplified_route:
        if not entry:
            continue
        first = queries.lane(entry[0])
        if first.roadblock_id != prev_id:
            prev_id = first.roadblock_id
            rb = queries.map.roadblock(first.roadblock_id)
            shapely.prepare(rb.polygon)
            pairs.append(RoadblockPair(rb.id, rb.polygon, first.baseline))
    return pairs


def progress_along_route(pairs: Sequence[RoadblockPair], points: npt.ArrayLike) -> list[float]:
    """nuPlan's ``PerFrameProgressAlongRouteComputer``: per-pose progress along the route.

    Progress is the change of the projection on the current roadblock's baseline while the pose
    stays in that roadblock; on leaving it, the route is searched forward for the roadblock the
    pose is in, adding the rest of the current baseline, the skipped baselines and the progress
    into the new one. A pose in none of the later roadblocks adds 0 and keeps the current one.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not pairs:
        raise ValueError("progress_along_route needs a non-empty route")
    contained = _roadblock_containment(pairs, pts)
    cur = 0
    prev = pairs[cur].project(pts[0])
    progress = [0.0]
    for k in range(1, len(pts)):
        q = pts[k]
        if contained[cur, k]:
            s = pairs[cur].project(q)
            progress.append(s - prev)
            prev = s
            continue
        step = 0.0
        skipped_total = 0.0
        nxt = cur + 1
        skipped: int | None = None
        while nxt < len(pairs):
            if contained[nxt, k]:
                in_prev = pairs[cur].baseline.linestring.length - prev
                last_of_prev = pairs[cur].last_point
                s = pairs[nxt].project(q)
                step = in_prev + (s - pairs[nxt].project(last_of_prev)) + skipped_total
                cur, prev = nxt, s
                break
            if nxt + 1 >= len(pairs):
                break
            before = pairs[skipped].last_point if skipped is not None else pairs[cur].last_point
            skipped = nxt
            start_on_skipped = pairs[skipped].project(before)
            nxt = nxt + 1
            end_on_skipped = pairs[skipped].project(pairs[nxt].first_point)
            skipped_total += end_on_skipped - start_on_skipped
        progress.append(float(step))
    return progress


def _roadblock_containment(pairs: Sequence[RoadblockPair], pts: FloatArray
                           ) -> npt.NDArray[np.bool_]:
    """``(len(pairs), M)``: strict containment of each point in each pair's roadblock."""
    geoms = np.array([p.polygon for p in pairs], dtype=object)
    if len(pts) == 0:
        return np.zeros((len(pairs), 0), dtype=bool)
    inside = shapely.contains_xy(geoms[:, None], pts[None, :, 0], pts[None, :, 1])
    return np.asarray(inside, dtype=bool)
