"""Maps made in code: multi-lane roads (straight, curved, with lane drops), 4-way intersections.

Semantics follow nuPlan's map API (``world.map``): lanes belong to roadblocks, lanes meeting
along the road are always joined by lane connectors (never lane to lane), connectors belong to
roadblock connectors and carry a stop line when a traffic light controls them, and the
drivable area is the union of road segments, intersections, generic drivable areas and car
parks. A connector's polygon is its baseline widened by +-1.75 m, as in nuPlan's scaled-width
connector polygons.

Everything is built through ``MapBuilder``; the factories return the ``Map`` together with an
info record naming the lanes a scenario generator needs (the ego lane, oncoming lanes, arms of
an intersection, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.path import Path
from llm_assist.scenarios.builtin import shapes
from llm_assist.world.map import Area, Lane, Layer, Map, Roadblock

FloatArray = npt.NDArray[np.float64]

CONNECTOR_HALF_WIDTH_M = 1.75
"""Half width of a lane connector's polygon around its baseline (nuPlan's scaled width)."""

MPH = 0.44704


@dataclass
class _LaneSpec:
    id: str
    roadblock_id: str
    baseline: FloatArray
    left: FloatArray
    right: FloatArray
    speed_limit_mps: float | None
    index: int
    is_connector: bool = False
    from_lane: str = ""
    to_lane: str = ""
    stop_line_ids: tuple[str, ...] = ()
    turn_type: str = "UNKNOWN"


@dataclass
class _RoadblockSpec:
    id: str
    lane_ids: list[str]
    is_connector: bool = False
    intersection_id: str | None = None
    incoming: list[str] = field(default_factory=list)
    outgoing: list[str] = field(default_factory=list)


class MapBuilder:
    """Collects lanes, connectors and areas, then derives edges and polygons in ``build``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.lanes: dict[str, _LaneSpec] = {}
        self.roadblocks: dict[str, _RoadblockSpec] = {}
        self.areas: list[Area] = []
        self._area_ids: set[tuple[Layer, str]] = set()

    # ----------------------------------------------------------------------------------- lanes
    def add_roadblock(
        self,
        rb_id: str,
        baselines: Sequence[FloatArray],
        half_widths: Sequence[tuple[FloatArray | float, FloatArray | float]],
        speed_limit_mps: float | None,
    ) -> tuple[str, ...]:
        """Add a roadblock of parallel lanes, ordered left to right in the driving direction.

        Args:
            rb_id: Roadblock id; lane ids are ``f"{rb_id}_{i}"``.
            baselines: One centre line ``(K_i, 2)`` per lane, in the driving direction.
            half_widths: Per lane (left, right) half widths [m], scalars or per vertex.
            speed_limit_mps: Speed limit of every lane.

        Returns:
            The lane ids, left to right.
        """
        if rb_id in self.roadblocks:
            raise ValueError(f"duplicate roadblock {rb_id!r}")
        ids = []
        for i, (base, (hl, hr)) in enumerate(zip(baselines, half_widths, strict=True)):
            lane_id = f"{rb_id}_{i}"
            self.lanes[lane_id] = _LaneSpec(
                lane_id, rb_id, base, shapes.offset(base, hl), shapes.offset(base, -np.asarray(hr)),
                speed_limit_mps, i,
            )
            ids.append(lane_id)
        self.roadblocks[rb_id] = _RoadblockSpec(rb_id, ids)
        return tuple(ids)

    def add_connector(
        self,
        from_lane: str,
        to_lane: str,
        *,
        turn_type: str = "STRAIGHT",
        baseline: FloatArray | None = None,
        stop_line_ids: tuple[str, ...] = (),
        intersection_id: str | None = None,
        speed_limit_mps: float | None = -1.0,
    ) -> str:
        """Join the end of ``from_lane`` to the start of ``to_lane`` with a lane connector.

        The connector belongs to the roadblock connector between the two lanes' roadblocks
        (created on first use). Its default baseline is a Bézier between the two lane poses; its
        default speed limit (``-1``) is the lower of the two lanes' limits.
        """
        a, b = self.lanes[from_lane], self.lanes[to_lane]
        if baseline is None:
            p0, p1 = a.baseline[-1], b.baseline[0]
            h0 = _end_heading(a.baseline)
            h1 = _start_heading(b.baseline)
            if abs(np.sin(h1 - h0)) < 1e-6 and _lateral(p0, h0, p1) < 1e-6:
                baseline = shapes.line(p0, p1, 1.0)
            else:
                baseline = shapes.bezier_connector(p0, h0, p1, h1, 0.5)
        rbc_id = f"{a.roadblock_id}__{b.roadblock_id}"
        rbc = self.roadblocks.get(rbc_id)
        if rbc is None:
            rbc = self.roadblocks[rbc_id] = _RoadblockSpec(
                rbc_id, [], is_connector=True, intersection_id=intersection_id
            )
            self.roadblocks[a.roadblock_id].outgoing.append(rbc_id)
            self.roadblocks[b.roadblock_id].incoming.append(rbc_id)
            rbc.incoming.append(a.roadblock_id)
            rbc.outgoing.append(b.roadblock_id)
        conn_id = f"{rbc_id}_{len(rbc.lane_ids)}"
        if speed_limit_mps == -1.0:
            limits = [v for v in (a.speed_limit_mps, b.speed_limit_mps) if v is not None]
            speed_limit_mps = min(limits) if limits else None
        self.lanes[conn_id] = _LaneSpec(
            conn_id, rbc_id, baseline,
            shapes.offset(baseline, CONNECTOR_HALF_WIDTH_M),
            shapes.offset(baseline, -CONNECTOR_HALF_WIDTH_M),
            speed_limit_mps, len(rbc.lane_ids), is_connector=True, from_lane=from_lane,
            to_lane=to_lane, stop_line_ids=stop_line_ids, turn_type=turn_type,
        )
        rbc.lane_ids.append(conn_id)
        return conn_id

    # ----------------------------------------------------------------------------------- areas
    def add_area(self, layer: Layer, area_id: str, polygon: shapely.Polygon, kind: str = "") -> str:
        """Add a polygon to an area layer (made valid; the largest part of a multipolygon)."""
        if (layer, area_id) in self._area_ids:
            raise ValueError(f"duplicate {layer} {area_id!r}")
        self._area_ids.add((layer, area_id))
        poly = shapely.transform(_single_polygon(polygon), lambda c: np.round(c, _DECIMALS))
        self.areas.append(Area(area_id, layer, _single_polygon(poly), kind))
        return area_id

    def cut_areas(self, layer: Layer, polygon: shapely.Polygon) -> None:
        """Remove ``polygon`` from every area of a layer (parts left over keep the id with a
        ``_k`` suffix)."""
        kept: list[Area] = []
        for a in self.areas:
            if a.layer != layer or not a.polygon.intersects(polygon):
                kept.append(a)
                continue
            rest = a.polygon.difference(polygon)
            parts = [g for g in shapely.get_parts(rest) if isinstance(g, shapely.Polygon)
                     and g.area > 0.5]
            for k, g in enumerate(parts):
                kept.append(Area(a.id if len(parts) == 1 else f"{a.id}_{k}", layer,
                                 _single_polygon(g), a.kind))
        self.areas = kept

    # ----------------------------------------------------------------------------------- query
    def baseline(self, lane_id: str) -> FloatArray:
        """The baseline of a lane or connector added so far."""
        return self.lanes[lane_id].baseline

    def successors(self, lane_id: str) -> list[str]:
        """Connectors leaving a lane, or the lane a connector enters."""
        spec = self.lanes[lane_id]
        if spec.is_connector:
            return [spec.to_lane]
        return [k for k, v in self.lanes.items() if v.is_connector and v.from_lane == lane_id]

    # ----------------------------------------------------------------------------------- build
    def build(self) -> Map:
        """Freeze into a ``Map`` (edges from the connectors, roadblock polygons from lanes)."""
        incoming: dict[str, list[str]] = {k: [] for k in self.lanes}
        outgoing: dict[str, list[str]] = {k: [] for k in self.lanes}
        for k, v in self.lanes.items():
            if v.is_connector:
                outgoing[v.from_lane].append(k)
                incoming[v.to_lane].append(k)
                incoming[k].append(v.from_lane)
                outgoing[k].append(v.to_lane)
        lane_polys: dict[str, shapely.Polygon] = {}
        lanes = []
        for v in self.lanes.values():
            v.baseline, v.left, v.right = (
                _dedupe(np.round(a, _DECIMALS)) for a in (v.baseline, v.left, v.right)
            )
        for k, v in self.lanes.items():
            lane_polys[k] = _single_polygon(shapely.Polygon(shapes.ring(v.left, v.right)))
            lanes.append(
                Lane(
                    id=k, roadblock_id=v.roadblock_id, polygon=lane_polys[k],
                    baseline=Path(v.baseline), left_boundary=Path(v.left),
                    right_boundary=Path(v.right), speed_limit_mps=v.speed_limit_mps,
                    incoming=tuple(incoming[k]), outgoing=tuple(outgoing[k]), index=v.index,
                    is_connector=v.is_connector, stop_line_ids=v.stop_line_ids,
                    turn_type=v.turn_type,
                )
            )
        roadblocks = []
        for k, rb in self.roadblocks.items():
            if rb.is_connector:
                poly = _single_polygon(
                    shapely.union_all([lane_polys[i] for i in rb.lane_ids]).buffer(0.05)
                )
            else:
                left = self.lanes[rb.lane_ids[0]].left
                right = self.lanes[rb.lane_ids[-1]].right
                poly = _single_polygon(shapely.Polygon(shapes.ring(left, right)))
            roadblocks.append(
                Roadblock(
                    id=k, polygon=poly, lane_ids=tuple(rb.lane_ids), incoming=tuple(rb.incoming),
                    outgoing=tuple(rb.outgoing), is_connector=rb.is_connector,
                    intersection_id=rb.intersection_id,
                )
            )
        return Map.build(self.name, lanes, roadblocks, self.areas)


_DECIMALS = 4  # map coordinates are stored to 0.1 mm (short, exact JSON numbers)


def _dedupe(xy: FloatArray) -> FloatArray:
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])
    return xy[keep]


SIMPLIFY_M = 1e-3
"""Polygons drop vertices that are within 1 mm of the line through their neighbours (straight
edges keep only their corners; curves keep their shape); baselines and boundaries keep every
vertex."""


def _single_polygon(geom: shapely.Geometry) -> shapely.Polygon:
    geom = shapely.simplify(geom, SIMPLIFY_M, preserve_topology=False)
    if not shapely.is_valid(geom):
        geom = shapely.make_valid(geom)
    if isinstance(geom, shapely.Polygon):
        return shapely.Polygon(geom.exterior) if geom.interiors else geom
    parts = [g for g in getattr(geom, "geoms", []) if isinstance(g, shapely.Polygon)]
    if not parts:
        raise ValueError("degenerate polygon")
    best = max(parts, key=lambda p: p.area)
    return shapely.Polygon(best.exterior)


def _start_heading(xy: FloatArray) -> float:
    d = xy[1] - xy[0]
    return float(np.arctan2(d[1], d[0]))


def _end_heading(xy: FloatArray) -> float:
    d = xy[-1] - xy[-2]
    return float(np.arctan2(d[1], d[0]))


def _lateral(p0: FloatArray, h0: float, p1: FloatArray) -> float:
    d = p1 - p0
    return float(abs(-np.sin(h0) * d[0] + np.cos(h0) * d[1]))


# ========================================================================================= roads
@dataclass(frozen=True)
class RoadInfo:
    """Handles to a road built by ``add_road``.

    Attributes:
        ref: Road centre line ``(K, 2)`` (the divider), in the forward direction.
        fwd: Per segment, the forward lane ids left to right (segments in driving order).
        bwd: Per segment, the oncoming lane ids left to right (in *their* driving order).
        lane_width_m: Lane width.
        cuts_m: Arc lengths along ``ref`` of the segment boundaries (gap centres).
        right_edge: Right road edge ``(K, 2)`` of the forward direction (for kerbside objects).
        left_edge: Left road edge ``(K, 2)`` (the oncoming side's kerb).
    """

    ref: FloatArray
    fwd: tuple[tuple[str, ...], ...]
    bwd: tuple[tuple[str, ...], ...]
    lane_width_m: float
    cuts_m: tuple[float, ...]
    right_edge: FloatArray
    left_edge: FloatArray

    @property
    def length_m(self) -> float:
        """Length of the centre line."""
        return float(shapes.arc_length(self.ref)[-1])


def add_road(
    b: MapBuilder,
    name: str,
    ref: FloatArray,
    *,
    fwd_lanes: Sequence[int],
    bwd_lanes: int,
    lane_width_m: float,
    speed_limit_mps: float | Sequence[float],
    cuts_m: Sequence[float] = (),
    gap_m: float = 3.0,
    drop_gap_m: float = 12.0,
    taper_m: float = 30.0,
    drop_end_width_m: float = 1.2,
    merge_connector: bool = True,
    shoulder_m: float = 0.6,
    drop_shoulder_m: float = 0.6,
    sidewalk_m: float = 2.5,
    start_open: bool = False,
    end_open: bool = False,
) -> RoadInfo:
    """Add a two-way road along ``ref`` (forward lanes right of it, oncoming lanes left).

    The road is split at ``cuts_m`` into consecutive roadblocks joined by short straight lane
    connectors. Where the forward lane count drops, the rightmost lane narrows over ``taper_m``
    to ``drop_end_width_m`` and (with ``merge_connector``) a merge connector joins it to the
    lane that continues; the gap is then ``drop_gap_m`` long. A road surface polygon covers
    all lanes plus a shoulder, and walkways line both kerbs.

    Args:
        b: The builder.
        name: Prefix of every id.
        ref: Centre line ``(K, 2)``, about 1 m (straight) or 0.5 m (curved) vertex spacing.
        fwd_lanes: Forward lane count per segment (``len(cuts_m) + 1`` entries).
        bwd_lanes: Oncoming lane count (every segment; 0 for a one-way road).
        lane_width_m: Lane width.
        speed_limit_mps: One limit, or one per segment.
        cuts_m: Segment boundaries along ``ref``.
        gap_m: Length of the connectors at a boundary without a lane drop.
        drop_gap_m: Length of the connectors at a lane drop.
        taper_m: Length over which a dropped lane narrows.
        drop_end_width_m: Width of a dropped lane at its end.
        merge_connector: Whether a dropped lane gets a connector into the continuing lane.
        shoulder_m: Paved shoulder beyond the outer lanes (part of the road surface).
        drop_shoulder_m: Shoulder beside a dropped lane at its end (it tapers from
            ``shoulder_m``); 0 makes the road edge follow the narrowing lane.
        sidewalk_m: Walkway width beside each kerb (0: none).
        start_open: Leave the start of the surface flush with the lanes (a junction joins it).
        end_open: Likewise for the end.
    """
    del start_open, end_open  # surfaces always end with the lanes; kept for call-site clarity
    nseg = len(cuts_m) + 1
    if len(fwd_lanes) != nseg:
        raise ValueError("fwd_lanes needs one count per segment")
    limits = (
        [float(speed_limit_mps)] * nseg
        if isinstance(speed_limit_mps, int | float)
        else [float(v) for v in speed_limit_mps]
    )
    s_ref = shapes.arc_length(ref)
    total = s_ref[-1]
    w = lane_width_m
    bounds = [0.0, *cuts_m, total]
    gaps = [
        drop_gap_m if fwd_lanes[k] > fwd_lanes[k + 1] else gap_m for k in range(nseg - 1)
    ]

    def piece(s0: float, s1: float) -> tuple[FloatArray, FloatArray]:
        mask = (s_ref > s0 + 1e-6) & (s_ref < s1 - 1e-6)
        q = np.concatenate([[s0], s_ref[mask], [s1]])
        xy = np.column_stack([np.interp(q, s_ref, ref[:, 0]), np.interp(q, s_ref, ref[:, 1])])
        return xy, q

    fwd: list[tuple[str, ...]] = []
    bwd: list[tuple[str, ...]] = []
    right_edge_s: list[FloatArray] = []
    right_edge_d: list[FloatArray] = []
    shoulder_d: list[FloatArray] = []
    for k in range(nseg):
        s0 = bounds[k] + (gaps[k - 1] / 2 if k > 0 else 0.0)
        s1 = bounds[k + 1] - (gaps[k] / 2 if k < nseg - 1 else 0.0)
        xy, q = piece(s0, s1)
        n = fwd_lanes[k]
        dropping = k < nseg - 1 and fwd_lanes[k + 1] < n
        bases, widths = [], []
        for i in range(n):
            centre = -(i + 0.5) * w
            hl = np.full(len(q), w / 2)
            hr = np.full(len(q), w / 2)
            if dropping and i >= fwd_lanes[k + 1]:
                # The dropped lane narrows: its right edge moves in, its centre follows.
                u = shapes.smoothstep((q - (s1 - taper_m)) / taper_m)
                width = w + (drop_end_width_m - w) * u
                lane_left = -i * w
                centre_arr = lane_left - width / 2
                hl = hr = width / 2
                bases.append(shapes.offset(xy, centre_arr))
            else:
                bases.append(shapes.offset(xy, centre))
            widths.append((hl, hr))
        fwd.append(b.add_roadblock(f"{name}_f{k}", bases, widths, limits[k]))
        edge = np.full(len(q), -(fwd_lanes[k]) * w)
        shoulder = np.full(len(q), shoulder_m)
        if dropping:
            u = shapes.smoothstep((q - (s1 - taper_m)) / taper_m)
            keep = fwd_lanes[k + 1]
            edge = -(keep * w + (n - keep) * (w + (drop_end_width_m - w) * u))
            shoulder = shoulder_m + (drop_shoulder_m - shoulder_m) * u
        elif k > 0 and fwd_lanes[k - 1] > n:
            u = shapes.smoothstep((q - s0) / 5.0)
            shoulder = drop_shoulder_m + (shoulder_m - drop_shoulder_m) * u
        right_edge_s.append(q)
        right_edge_d.append(edge)
        shoulder_d.append(shoulder)
        if bwd_lanes:
            rxy = xy[::-1]
            bb = [shapes.offset(rxy, -(i + 0.5) * w) for i in range(bwd_lanes)]
            bwd.append(
                b.add_roadblock(f"{name}_b{nseg - 1 - k}", bb, [(w / 2, w / 2)] * bwd_lanes,
                                limits[k])
            )
    bwd = bwd[::-1]  # oncoming segments in their own driving order
    # Connectors across each boundary.
    for k in range(nseg - 1):
        n0, n1 = fwd_lanes[k], fwd_lanes[k + 1]
        for i in range(min(n0, n1)):
            b.add_connector(fwd[k][i], fwd[k + 1][i])
        if n1 > n0:  # added lanes branch off the rightmost lane
            for i in range(n0, n1):
                b.add_connector(fwd[k][n0 - 1], fwd[k + 1][i])
        if n0 > n1 and merge_connector:
            for i in range(n1, n0):
                b.add_connector(fwd[k][i], fwd[k + 1][n1 - 1])
        if bwd_lanes:
            kb = nseg - 2 - k  # oncoming index of the segment before this boundary
            for i in range(bwd_lanes):
                b.add_connector(bwd[kb][i], bwd[kb + 1][i])
    # Road surface: lanes plus shoulders; the right edge follows tapers and gaps.
    edge_s = np.concatenate(right_edge_s)
    edge_d = np.concatenate(right_edge_d)
    sh = np.concatenate(shoulder_d)
    order = np.argsort(edge_s, kind="stable")
    d_right = (np.interp(s_ref, edge_s[order], edge_d[order])
               - np.interp(s_ref, edge_s[order], sh[order]))
    right_edge = shapes.offset(ref, d_right)
    left_edge = shapes.offset(ref, bwd_lanes * w + shoulder_m)
    b.add_area(Layer.ROAD_SEGMENT, f"{name}_road", shapely.Polygon(shapes.ring(left_edge, right_edge)))
    if sidewalk_m > 0:
        b.add_area(
            Layer.WALKWAY, f"{name}_walk_r",
            shapely.Polygon(shapes.ring(right_edge, shapes.offset(ref, d_right - sidewalk_m))),
        )
        b.add_area(
            Layer.WALKWAY, f"{name}_walk_l",
            shapely.Polygon(
                shapes.ring(shapes.offset(ref, bwd_lanes * w + shoulder_m + sidewalk_m), left_edge)
            ),
        )
    return RoadInfo(ref, tuple(fwd), tuple(bwd), w, tuple(float(c) for c in cuts_m), right_edge,
                    left_edge)


def straight_ref(length_m: float, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> FloatArray:
    """A straight centre line with 1 m vertex spacing."""
    x0, y0, h = start
    return shapes.line((x0, y0), (x0 + length_m * np.cos(h), y0 + length_m * np.sin(h)), 1.0)


def add_crosswalk(
    b: MapBuilder, cw_id: str, road: RoadInfo, s_m: float, width_m: float = 4.0,
    stop_line: bool = True,
) -> tuple[str, FloatArray, tuple[str, ...]]:
    """A crosswalk across the whole road at ``s_m`` along its centre line.

    Adds a PED_CROSSING stop line on the forward and oncoming lanes just before it.

    Returns:
        The crosswalk id, the pedestrians' walking line ``(K, 2)`` from the right kerb to the
        left kerb (1.5 m onto the walkways at both ends), and the stop line ids.
    """
    s_ref = shapes.arc_length(road.ref)
    p = np.array([np.interp(s_m, s_ref, road.ref[:, 0]), np.interp(s_m, s_ref, road.ref[:, 1])])
    k = int(np.clip(np.searchsorted(s_ref, s_m), 1, len(s_ref) - 1))
    t = road.ref[k] - road.ref[k - 1]
    t = t / np.hypot(*t)
    n = np.array([-t[1], t[0]])
    right = float(np.min(np.hypot(*(road.right_edge - p).T)))
    left = float(np.min(np.hypot(*(road.left_edge - p).T)))
    lo, hi = -right - 1.0, left + 1.0
    corners = [p + lo * n - t * width_m / 2, p + lo * n + t * width_m / 2,
               p + hi * n + t * width_m / 2, p + hi * n - t * width_m / 2]
    b.add_area(Layer.CROSSWALK, cw_id, shapely.Polygon(corners))
    walk = shapes.line(p + (lo - 1.5) * n, p + (hi + 1.5) * n, 0.5)
    stop_ids: list[str] = []
    if stop_line:
        # Forward traffic (right of the centre line) approaches from -t, oncoming from +t.
        for side, sgn, far in (("f", -1.0, right), ("b", 1.0, left)):
            if far < 1.0:
                continue
            c = p + sgn * t * (width_m / 2 + 1.0)
            poly = shapely.Polygon([c - t * 0.5, c + t * 0.5,
                                    c + t * 0.5 + sgn * far * n, c - t * 0.5 + sgn * far * n])
            stop_ids.append(b.add_area(Layer.STOP_LINE, f"{cw_id}_stop_{side}", poly,
                                       "PED_CROSSING"))
    return cw_id, walk, tuple(stop_ids)


# ================================================================================= intersection
ARMS = ("E", "N", "W", "S")
_ARM_ANGLE = {"E": 0.0, "N": np.pi / 2, "W": np.pi, "S": -np.pi / 2}


@dataclass(frozen=True)
class ArmInfo:
    """One arm of a 4-way intersection (arm direction = from the centre outward).

    Attributes:
        name: ``E``, ``N``, ``W`` or ``S``.
        angle_rad: Direction from the centre outward.
        incoming: Lanes driving toward the centre, left to right.
        outgoing: Lanes driving away from the centre, left to right.
        incoming_rb: Roadblock id of the incoming lanes.
        outgoing_rb: Roadblock id of the outgoing lanes.
        stop_line_id: Stop line across the incoming lanes at their end.
        crosswalk_id: Crosswalk across this arm (inside the intersection box), or "".
        crosswalk_walk: Pedestrian walking line across it ``(K, 2)`` (counter-clockwise side to
            clockwise side), empty if no crosswalk.
        road: The arm's road (forward = outgoing).
    """

    name: str
    angle_rad: float
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]
    incoming_rb: str
    outgoing_rb: str
    stop_line_id: str
    crosswalk_id: str
    crosswalk_walk: FloatArray
    road: RoadInfo


@dataclass(frozen=True)
class IntersectionInfo:
    """Handles to a 4-way intersection built by ``add_intersection``.

    Attributes:
        id: Intersection area id.
        arms: Arms by name.
        connectors: ``(arm_in, arm_out) -> connector ids`` (turn type from the arm pair).
        signalised: Whether traffic lights control the connectors.
        half_size_m: Half side of the intersection box.
        major_arms: Arms of the major road (no stop sign) when unsignalised.
    """

    id: str
    arms: dict[str, ArmInfo]
    connectors: dict[tuple[str, str], tuple[str, ...]]
    signalised: bool
    half_size_m: float
    major_arms: tuple[str, ...]

    def turn(self, arm_in: str, arm_out: str) -> str:
        """Turn type of a movement."""
        return turn_type(arm_in, arm_out)


def turn_type(arm_in: str, arm_out: str) -> str:
    """STRAIGHT, LEFT or RIGHT for traffic entering from ``arm_in`` and leaving by ``arm_out``."""
    i, o = ARMS.index(arm_in), ARMS.index(arm_out)
    d = (o - i) % 4
    return {2: "STRAIGHT", 1: "RIGHT", 3: "LEFT", 0: "UTURN"}[d]


def add_intersection(
    b: MapBuilder,
    name: str,
    *,
    lanes_in: int,
    lanes_out: int,
    lane_width_m: float,
    arm_length_m: dict[str, float],
    speed_limit_mps: float,
    signalised: bool,
    crosswalks: bool = True,
    major_arms: tuple[str, ...] = ("N", "S"),
    centre: tuple[float, float] = (0.0, 0.0),
) -> IntersectionInfo:
    """A 4-way intersection at ``centre`` with straight, left and right connectors.

    Lane 0 (leftmost) of each approach turns left and goes straight, the rightmost lane goes
    straight and turns right (one lane does all three). Each approach ends at a stop line
    (TRAFFIC_LIGHT when signalised, else STOP_SIGN on the minor arms); crosswalks lie inside the
    intersection box just past the stop lines.
    """
    w = lane_width_m
    half_road = max(lanes_in, lanes_out) * w + 0.6
    cw_width = 4.0 if crosswalks else 0.0
    r_box = half_road + 1.0 + cw_width + 1.0
    cx, cy = centre
    box = shapely.box(cx - r_box, cy - r_box, cx + r_box, cy + r_box)
    kerb_r = r_box - half_road
    corners = shapely.points([(cx + sx * r_box, cy + sy * r_box)
                              for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    discs = shapely.buffer(corners, kerb_r, quad_segs=8)
    ix_id = b.add_area(Layer.INTERSECTION, f"{name}_ix", box.difference(shapely.union_all(discs)))
    for k, disc in enumerate(discs):
        b.add_area(Layer.WALKWAY, f"{name}_corner_{k}", disc.intersection(box))
    arms: dict[str, ArmInfo] = {}
    for arm in ARMS:
        ang = _ARM_ANGLE[arm]
        d = np.array([np.cos(ang), np.sin(ang)])
        start = np.array(centre) + r_box * d
        ref = straight_ref(arm_length_m[arm], (float(start[0]), float(start[1]), ang))
        road = add_road(
            b, f"{name}{arm}", ref, fwd_lanes=[lanes_out], bwd_lanes=lanes_in,
            lane_width_m=w, speed_limit_mps=speed_limit_mps, start_open=True,
        )
        incoming, outgoing = road.bwd[-1], road.fwd[0]
        n = np.array([-d[1], d[0]])
        stop_kind = "TRAFFIC_LIGHT" if signalised else ("YIELD" if arm in major_arms else "STOP_SIGN")
        sl = shapely.Polygon([
            start + d * 0.0, start + d * 1.0,
            start + d * 1.0 + n * lanes_in * w, start + n * lanes_in * w,
        ])
        stop_id = b.add_area(Layer.STOP_LINE, f"{name}{arm}_stop", sl, stop_kind)
        cw_id, walk = "", np.zeros((0, 2))
        if crosswalks:
            inner = r_box - 1.0 - cw_width
            a0, a1 = -half_road - 1.0, half_road + 1.0
            c0 = np.array(centre) + d * inner
            poly = shapely.Polygon([c0 + n * a0, c0 + d * cw_width + n * a0,
                                    c0 + d * cw_width + n * a1, c0 + n * a1])
            cw_id = b.add_area(Layer.CROSSWALK, f"{name}{arm}_cw", poly)
            mid = c0 + d * cw_width / 2
            walk = shapes.line(mid + n * (a1 + 1.5), mid + n * (a0 - 1.5), 0.5)
        arms[arm] = ArmInfo(arm, ang, incoming, outgoing, f"{name}{arm}_b0", f"{name}{arm}_f0",
                            stop_id, cw_id, walk, road)
    connectors: dict[tuple[str, str], tuple[str, ...]] = {}
    for ai in ARMS:
        inc = arms[ai].incoming
        stop = (arms[ai].stop_line_id,) if signalised else ()
        for ao in ARMS:
            if ao == ai:
                continue
            kind = turn_type(ai, ao)
            out = arms[ao].outgoing
            if kind == "STRAIGHT":
                pairs = [(inc[i], out[min(i, len(out) - 1)]) for i in range(len(inc))]
            elif kind == "LEFT":
                pairs = [(inc[0], out[0])]
            else:
                pairs = [(inc[-1], out[-1])]
            ids = tuple(
                b.add_connector(f, t, turn_type=kind, stop_line_ids=stop, intersection_id=ix_id)
                for f, t in pairs
            )
            connectors[(ai, ao)] = ids
    return IntersectionInfo(ix_id, arms, connectors, signalised, r_box, major_arms)


# ================================================================================== lane paths
def lane_sequence_path(m: Map, lane_ids: Sequence[str]) -> Path:
    """The concatenated baselines of consecutive lanes / connectors."""
    return Path(np.vstack([m.lanes[i].baseline.xy for i in lane_ids]))


def blend_paths(p: Path, q: Path, s0_m: float, s1_m: float, step_m: float = 0.25) -> Path:
    """A path that follows ``p``, moves smoothly onto ``q`` between arc lengths ``s0_m`` and
    ``s1_m`` of ``p`` (quintic smoothstep of the lateral blend), then follows ``q`` to its end."""
    s = np.arange(0.0, p.length, step_m)
    xy = p.interpolate(s)[:, :2]
    qs = q.project(xy)
    qp = q.interpolate(qs)[:, :2]
    w = shapes.smoothstep((s - s0_m) / max(s1_m - s0_m, 1e-3))
    blended = (1 - w)[:, None] * xy + w[:, None] * qp
    keep = s <= s1_m
    q1 = float(qs[keep][-1]) if keep.any() else 0.0
    tail = q.interpolate(np.arange(q1 + step_m, q.length, step_m))[:, :2]
    return Path(np.vstack([blended[keep], tail]))


def follow(b: MapBuilder | Map, start_lane: str, choose: Sequence[str] = (), max_len: int = 40) -> list[str]:
    """Walk the lane graph from ``start_lane``: at each branch take the first successor that
    is in ``choose`` (by lane or roadblock id), else the straightest one; stop at a dead end."""
    seq = [start_lane]
    for _ in range(max_len):
        succ = _successors(b, seq[-1])
        if not succ:
            break
        pick = [s for s in succ if s in choose or _rb(b, s) in choose]
        if pick:
            seq.append(pick[0])
            continue
        straight = [s for s in succ if _turn(b, s) in ("STRAIGHT", "UNKNOWN")]
        seq.append(straight[0] if straight else succ[0])
    return seq


def _successors(b: MapBuilder | Map, lane_id: str) -> list[str]:
    if isinstance(b, MapBuilder):
        return b.successors(lane_id)
    return list(b.lanes[lane_id].outgoing)


def _rb(b: MapBuilder | Map, lane_id: str) -> str:
    return b.lanes[lane_id].roadblock_id


def _turn(b: MapBuilder | Map, lane_id: str) -> str:
    return b.lanes[lane_id].turn_type
