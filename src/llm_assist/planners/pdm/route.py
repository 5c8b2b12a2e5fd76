"""Route handling of PDM-Closed (reference ``utils/route_utils.py``, ``abstract_pdm_planner.py``): route correction, starting lane, Dijkstra centerline.

* :func:`correct_route` repairs the mission route at the first iteration: prepend or bridge when
  the ego starts off-route, fill gaps between unconnected roadblocks, cut loops.
* :func:`starting_lane` picks the on-route lane under the ego every step.
* :func:`lane_dijkstra` and :func:`discrete_centerline` build the centerline: the concatenated
  raw baselines of the shortest lane sequence towards the 30th route roadblock ahead.

Graph searches follow the reference step by step (level-synchronous BFS without a visited set,
Dijkstra with start distance 1 and a max-depth fallback), because their tie-breaking decides the
centerline.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import polyline_headings, wrap_angle
from llm_assist.core.indices import SE2Index
from llm_assist.core.vehicle import VehicleParameters
from llm_assist.planners.pdm.config import RouteConfig
from llm_assist.planners.pdm.drivable import DrivableAreaMap
from llm_assist.world.map import Lane, Layer, Map

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "Route",
    "RouteError",
    "bfs_roadblocks",
    "correct_route",
    "current_roadblock_candidates",
    "discrete_centerline",
    "lane_dijkstra",
    "lane_discrete_path",
    "remove_route_loops",
    "starting_lane",
]


class RouteError(ValueError):
    """The route cannot be used (unknown ids, no lanes)."""


@dataclass(frozen=True, slots=True)
class Route:
    """An ordered, duplicate-free route and its lanes.

    Attributes:
        roadblock_ids: Roadblock / roadblock-connector ids in driving order.
        lane_ids: Interior lanes (connectors) of those roadblocks, in roadblock order.
        lane_id_set: The same lane ids as a set (membership tests).
    """

    roadblock_ids: tuple[str, ...]
    lane_ids: tuple[str, ...]
    lane_id_set: frozenset[str]

    @staticmethod
    def load(scene_map: Map, roadblock_ids: Sequence[str]) -> Route:
        """Deduplicate (first occurrence wins) and resolve the ids against the map.

        Raises:
            RouteError: if an id is not a roadblock or roadblock connector of the map.
        """
        ids = tuple(dict.fromkeys(roadblock_ids))
        lanes: dict[str, None] = {}
        for rb_id in ids:
            rb = scene_map.roadblocks.get(rb_id)
            if rb is None:
                raise RouteError(f"route roadblock {rb_id!r} is not in map {scene_map.name!r}")
            for lane_id in rb.lane_ids:
                lanes[lane_id] = None
        return Route(ids, tuple(lanes), frozenset(lanes))


@lru_cache(maxsize=16384)
def lane_discrete_path(lane: Lane) -> FloatArray:
    """A lane's discrete baseline ``(K, 3)``: raw vertices, each heading to the next vertex.

    Cached per lane record (read-only result).
    """
    xy = lane.baseline.xy
    out = np.column_stack([xy, polyline_headings(xy)])
    out.setflags(write=False)
    return out


def _nearest_vertex(poses: FloatArray, x: float, y: float) -> tuple[int, float]:
    d = np.sqrt((poses[:, 0] - x) ** 2 + (poses[:, 1] - y) ** 2)
    i = int(np.argmin(d))
    return i, float(d[i])


# ----------------------------------------------------------------------------------- correction
def current_roadblock_candidates(
    scene_map: Map, route: Route, rear_axle: FloatArray, cfg: RouteConfig
) -> tuple[str, list[str]]:
    """The roadblock the ego is in, and the candidate list (reference ``utils/route_utils.py: get_current_roadblock_candidates``).

    Args:
        scene_map: The map.
        route: The uncorrected route.
        rear_axle: Ego rear-axle pose ``(3,)``.
        cfg: Thresholds.

    Returns:
        ``(best_id, candidate_ids)``.

    Raises:
        RouteError: if the map has no roadblocks at all.
    """
    x, y, h = (float(v) for v in rear_axle[:3])
    r = cfg.candidate_patch_half_size_m
    layers = (Layer.ROADBLOCK, Layer.ROADBLOCK_CONNECTOR)
    cands = [rb for layer in layers for rb in scene_map.objects_in_patch(layer, x, y, r)]
    if not cands:
        for layer in layers:
            if scene_map.layer_objects(layer):
                cands.append(scene_map.nearest(layer, x, y)[0])
    if not cands:
        raise RouteError(f"map {scene_map.name!r} has no roadblocks")
    on_route: list[tuple[str, float]] = []
    off_route: list[tuple[str, float]] = []
    rb_displacement: list[float] = []
    for rb_id in cands:
        best_disp = np.inf
        for lane_id in scene_map.roadblocks[rb_id].lane_ids:
            poses = lane_discrete_path(scene_map.lanes[lane_id])
            i, disp = _nearest_vertex(poses, x, y)
            heading_err = abs(float(wrap_angle(poses[i, SE2Index.HEADING] - h)))
            best_disp = min(best_disp, disp)
            if heading_err < cfg.heading_error_thresh_rad and disp < cfg.displacement_thresh_m:
                (on_route if rb_id in route.roadblock_ids else off_route).append((rb_id, disp))
        rb_displacement.append(best_disp)
    for group in (on_route, off_route):
        if group:
            best = group[int(np.argmin([d for _, d in group]))][0]
            return best, [rb for rb, _ in group]
    return cands[int(np.argmin(rb_displacement))], cands


def bfs_roadblocks(
    scene_map: Map,
    start_id: str,
    target_ids: Sequence[str],
    max_depth: int,
    *,
    forward: bool = True,
) -> tuple[list[str], bool]:
    """Level-synchronous BFS on the roadblock graph (reference ``utils/graph_search/bfs_roadblock.py``, reference tie-breaking).

    Returns:
        The path in driving order (start -> goal for a forward search, goal -> start for a
        backward one, which is also driving order) and whether a target was reached. Without a
        hit the path leads to the last enqueued roadblock.
    """
    targets = set(target_ids)
    start = scene_map.roadblocks.get(start_id)
    if start is None:
        return [], False
    queue: deque[str | None] = deque([start_id, None])
    parent: dict[tuple[str, int], str | None] = {(start_id, 1): None}
    end_id, end_depth, depth, found = start_id, 1, 1, False
    while queue:
        current = queue.popleft()
        if depth > max_depth:
            break
        if current is None:
            depth += 1
            queue.append(None)
            if queue[0] is None:
                break
            continue
        if current in targets and depth <= max_depth:
            end_id, end_depth, found = current, depth, True
            break
        rb = scene_map.roadblocks[current]
        for nxt in rb.outgoing if forward else rb.incoming:
            queue.append(nxt)
            parent[(nxt, depth + 1)] = current
            end_id, end_depth = nxt, depth + 1
    path = [end_id]
    node, d = end_id, end_depth
    while (prev := parent.get((node, d))) is not None:
        path.append(prev)
        node, d = prev, d - 1
    if forward:
        path.reverse()
    return path, found


def remove_route_loops(scene_map: Map, roadblock_ids: Sequence[str], min_area_m2: float
                       ) -> list[str]:
    """Cut the route at the first connector overlapping an earlier one by more than
    ``min_area_m2`` (reference ``utils/route_utils.py``, fix 3)."""
    seen: list[shapely.Polygon] = []
    for idx, rb_id in enumerate(roadblock_ids):
        rb = scene_map.roadblocks[rb_id]
        if not rb.is_connector:
            continue
        if seen:
            tree = shapely.STRtree(seen)
            for j in tree.query(rb.polygon):
                if seen[int(j)].intersection(rb.polygon).area > min_area_m2:
                    return list(roadblock_ids[:idx])
        seen.append(rb.polygon)
    return list(roadblock_ids)


def correct_route(
    scene_map: Map, route: Route, rear_axle: FloatArray, cfg: RouteConfig
) -> tuple[str, ...]:
    """The corrected route roadblock ids (reference ``utils/route_utils.py``).

    Args:
        scene_map: The map.
        route: The route as given (deduplicated).
        rear_axle: Ego rear-axle pose ``(3,)``.
        cfg: Search depths and thresholds.
    """
    start, candidates = current_roadblock_candidates(scene_map, route, rear_axle, cfg)
    ids = list(route.roadblock_ids)
    # Fix 1: the ego starts off-route.
    if start not in ids and ids:
        path, found = bfs_roadblocks(scene_map, ids[0], candidates, cfg.search_depth_backward,
                                     forward=False)
        if found:
            ids[:0] = path[:-1]
        else:
            path, found = bfs_roadblocks(scene_map, start, ids[:3], cfg.search_depth_forward,
                                         forward=True)
            if found:
                k = ids.index(path[-1])
                ids = path + ids[k + 1:]
    # Fix 2: bridge consecutive roadblocks that are not connected.
    inserts: list[tuple[int, list[str]]] = []
    for i in range(len(ids) - 1):
        if ids[i] in scene_map.roadblocks[ids[i + 1]].incoming:
            continue
        path, found = bfs_roadblocks(scene_map, ids[i], [ids[i + 1]], cfg.search_depth_forward)
        if found and len(path) >= 3:
            inserts.append((i, path[1:-1]))
    offset = 1
    for i, mid in inserts:
        ids[i + offset:i + offset] = mid
        offset += len(mid)
    # Fix 3: loops.
    ids = remove_route_loops(scene_map, ids, cfg.loop_overlap_area_m2)
    return tuple(dict.fromkeys(ids))


# ----------------------------------------------------------------------------------- lanes
def starting_lane(
    scene_map: Map,
    route: Route,
    drivable: DrivableAreaMap,
    ego_state: FloatArray,
    vehicle: VehicleParameters,
) -> Lane | None:
    """The on-route lane the ego starts from (reference ``abstract_pdm_planner.py: _get_starting_lane``).

    Among on-route drivable polygons that touch the rear axle, the lane whose nearest baseline
    vertex points closest to the ego heading; otherwise the first route lane containing the ego
    centre, else the route lane nearest to the ego footprint. None if the route has no lanes.
    """
    x, y, h = (float(v) for v in ego_state[:3])
    best: Lane | None = None
    best_err = np.inf
    for lane_id in drivable.ids_intersecting_point(x, y):
        if lane_id not in route.lane_id_set:
            continue
        lane = scene_map.lanes[lane_id]
        poses = lane_discrete_path(lane)
        i, _ = _nearest_vertex(poses, x, y)
        err = abs(float(wrap_angle(poses[i, SE2Index.HEADING] - h)))
        if err < best_err:
            best, best_err = lane, err
    if best is not None:
        return best
    cx = x + vehicle.rear_axle_to_center_m * np.cos(h)
    cy = y + vehicle.rear_axle_to_center_m * np.sin(h)
    footprint = _footprint(cx, cy, h, vehicle)
    closest = np.inf
    for lane_id in route.lane_ids:
        lane = scene_map.lanes[lane_id]
        if shapely.contains_xy(lane.polygon, cx, cy):
            return lane
        dist = float(lane.polygon.distance(footprint))
        if dist < closest:
            best, closest = lane, dist
    return best


def _footprint(cx: float, cy: float, h: float, vehicle: VehicleParameters) -> shapely.Polygon:
    c, s = np.cos(h), np.sin(h)
    hl, hw = vehicle.half_length_m, vehicle.half_width_m
    lon, lat = np.array([c, s]) * hl, np.array([-s, c]) * hw
    ctr = np.array([cx, cy])
    return shapely.Polygon([ctr + lon + lat, ctr - lon + lat, ctr - lon - lat, ctr + lon - lat])


def lane_dijkstra(
    scene_map: Map, start: Lane, route_lane_ids: frozenset[str], target_roadblock_id: str
) -> tuple[list[Lane], bool]:
    """Shortest lane sequence from ``start`` into the target roadblock (reference ``abstract_pdm_planner.py: _get_discrete_centerline``).

    Edge cost is the successor's baseline length, the start has distance 1 and depth 1; only
    successors on the route are expanded. Without a hit, the path leads to the expanded lane of
    maximum depth with the smallest distance.
    """
    frontier: list[str] = [start.id]
    dist: list[float] = [1.0]
    depth: list[int] = [1]
    parent: dict[str, str | None] = {start.id: None}
    expanded: dict[str, tuple[float, int]] = {}
    end_id, found = start.id, False
    while frontier:
        # The first minimum keeps the reference's tie-breaking (insertion order).
        k = min(range(len(dist)), key=dist.__getitem__)
        cur_id, cur_dist, cur_depth = frontier.pop(k), dist.pop(k), depth.pop(k)
        lane = scene_map.lanes[cur_id]
        if lane.roadblock_id == target_roadblock_id:
            end_id, found = cur_id, True
            break
        expanded[cur_id] = (cur_dist, cur_depth)
        for nxt_id in lane.outgoing:
            if nxt_id not in route_lane_ids:
                continue
            alt = cur_dist + scene_map.lanes[nxt_id].baseline.length
            if nxt_id not in expanded and nxt_id not in frontier:
                parent[nxt_id] = cur_id
                frontier.append(nxt_id)
                dist.append(alt)
                depth.append(cur_depth + 1)
            elif nxt_id in frontier:
                j = frontier.index(nxt_id)
                if alt < dist[j]:
                    parent[nxt_id] = cur_id
                    dist[j] = alt
                    depth[j] = cur_depth + 1
    if not found and expanded:
        max_depth = max(d for _, d in expanded.values())
        at_max = [(d, i) for i, (d, dp) in expanded.items() if dp == max_depth]
        end_id = min(at_max, key=lambda t: t[0])[1]
    path: list[Lane] = []
    node: str | None = end_id
    while node is not None:
        path.append(scene_map.lanes[node])
        node = parent[node]
    path.reverse()
    return path, found


def discrete_centerline(
    scene_map: Map, route: Route, start: Lane, search_depth: int
) -> tuple[FloatArray, list[Lane]]:
    """The raw centerline poses ``(K, 3)`` and its lanes (reference ``abstract_pdm_planner.py: _get_discrete_centerline``).

    The target is the last roadblock of the window of ``search_depth`` route roadblocks that
    starts at the starting lane's roadblock (index 0 if that roadblock is not on the route).
    """
    ids = route.roadblock_ids
    start_idx = ids.index(start.roadblock_id) if start.roadblock_id in ids else 0
    window = ids[start_idx:start_idx + search_depth]
    lanes, _ = lane_dijkstra(scene_map, start, route.lane_id_set, window[-1])
    poses = np.concatenate([lane_discrete_path(lane) for lane in lanes], axis=0)
    return poses, lanes

