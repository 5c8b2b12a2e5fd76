"""Maps made in code: multi-lane roads (straight, curved, with lane drops), crosswalks and 4-way
intersections, built through ``map_builder.MapBuilder``.

The drivable area is the union of road segments, intersections, generic drivable areas and car
parks. The factories add to a builder and return an info record naming the lanes a scenario
generator needs (the ego lane, oncoming lanes, arms of an intersection, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.scenarios.builtin import shapes
from llm_assist.scenarios.builtin.map_builder import MapBuilder
from llm_assist.world.map import Layer

FloatArray = npt.NDArray[np.float64]

MPH = 0.44704
"""Metres per second in one mile per hour (speed limits are nuPlan-like mph values)."""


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
