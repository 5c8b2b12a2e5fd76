"""Traffic that moves like traffic: a vectorised longitudinal simulation along lane paths.

Every vehicle (the expert ego included, as row 0 when present) follows a fixed path -- lane
baselines through connectors, lane changes blended in laterally -- and its speed comes from the
Intelligent Driver Model (Treiber et al. 2000), evaluated for all vehicles at once each 0.1 s
step. What a vehicle reacts to:

* the nearest object in its corridor ahead (any vehicle, pedestrian or static object whose box
  centre lies within the two half widths of its path), found for all pairs at once;
* red lights (and yellow, when it can still stop comfortably) at the start of signalised
  connectors on its path;
* stop signs (stop, dwell, then go), scripted holds (stand still until a time);
* crossing and merging conflicts with other vehicles (priority by class, commitment and
  arrival time, with hysteresis) and pedestrians on its path (they always have right of way).

Pedestrians and static objects (parked cars, cones) follow precomputed trajectories
(``FixedObject``); they do not react.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners, wrap_angle
from llm_assist.core.idm import idm_interaction_term
from llm_assist.core.indices import AgentIndex, ObjectType, TrafficLightStatus
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

PATH_STEP_M = 0.25
"""Resolution of the packed paths [m]."""

LOOKAHEAD_M = 80
"""Length of the corridor searched for a leader [m]."""

WINDOW_STEP_M = 2.0
"""Spacing of the corridor samples [m] (objects are projected onto the nearest segment)."""


# ==================================================================================== inputs
@dataclass(frozen=True, slots=True)
class Driver:
    """Longitudinal behaviour of one vehicle (IDM plus speed policy).

    Attributes:
        accel_mps2: IDM maximum acceleration a.
        decel_mps2: IDM comfortable deceleration b.
        max_brake_mps2: Hard limit of braking.
        headway_s: IDM time headway T.
        min_gap_m: IDM jam distance s0.
        delta: IDM acceleration exponent.
        speed_factor: Desired speed as a fraction of the speed limit.
        lat_accel_mps2: Curve speed cap ``v <= sqrt(a_lat / |kappa|)``.
        anticipation_mps2: Deceleration used to slow ahead of a lower speed cap.
        yellow_decel_mps2: Stops at yellow when this deceleration suffices.
        jerk_mps3: Jerk limit for smooth (human-like) acceleration changes, or None.
        lateral_margin_m: Extra corridor half width when looking for obstacles.
        pedestrian_lookahead_s: Yields this long before a pedestrian reaches its path.
    """

    accel_mps2: float = 1.5
    decel_mps2: float = 2.0
    max_brake_mps2: float = 7.0
    headway_s: float = 1.4
    min_gap_m: float = 2.0
    delta: float = 4.0
    speed_factor: float = 1.0
    lat_accel_mps2: float = 2.5
    anticipation_mps2: float = 1.2
    yellow_decel_mps2: float = 3.0
    jerk_mps3: float | None = None
    lateral_margin_m: float = 0.3
    pedestrian_lookahead_s: float = 2.5


CAREFUL = Driver(
    accel_mps2=1.2, decel_mps2=1.8, max_brake_mps2=6.0, headway_s=1.8, min_gap_m=3.0,
    speed_factor=0.95, lat_accel_mps2=2.2, anticipation_mps2=1.0, yellow_decel_mps2=2.5,
    jerk_mps3=2.5, lateral_margin_m=0.45, pedestrian_lookahead_s=4.0,
)
"""The expert ego: longer headway, softer acceleration, jerk-limited, stays under the limit."""


@dataclass(frozen=True, slots=True)
class Hold:
    """A scripted stop: stay behind ``s_m`` (front bumper) from ``from_s`` until ``until_s``."""

    s_m: float
    until_s: float
    from_s: float = 0.0


@dataclass(frozen=True)
class Vehicle:
    """A vehicle (or bicycle) driven by the simulation.

    Attributes:
        token: Track token.
        path: Path of the box centre (the ego: of the rear axle, see ``center_offset_m``).
        speed_limit_mps: Speed limit at each vertex of ``path`` ``(K,)``.
        length_m: Box length.
        width_m: Box width.
        s_m: Initial arc length along ``path``.
        v_mps: Initial speed.
        driver: Longitudinal behaviour.
        obj_type: VEHICLE or BICYCLE.
        max_speed_mps: Extra cap on the desired speed (slow trucks, crawling queues).
        light_stops: ``(s_m, connector_id)``: where the path enters a signalised connector.
        stop_signs: ``(s_m, dwell_s)``: stop lines of stop signs on the path.
        holds: Scripted stops.
        spawn_s: Time the vehicle appears (it waits while its entry is occupied).
        ignore_lights: Drives through red lights (a red-light runner).
        ignore_conflicts: Never yields at crossings (and everybody yields to it).
        priority: Conflict class; the higher class has right of way (major road > minor road).
        essential: The scenario depends on it (it is never dropped to resolve a collision).
        center_offset_m: Distance from the path point to the box centre along the heading
            (the ego's rear axle to centre, 0 for everything else).
        yield_to_pedestrians: Stops for pedestrians on its path.
        lanes: Lanes and connectors the path runs through (for conflicts).
        speed_scale: ``(time_s, factor)`` knots scaling the desired speed over time (linear in
            between, held outside; none: 1).
    """

    token: str
    path: Path
    speed_limit_mps: FloatArray
    length_m: float
    width_m: float
    s_m: float
    v_mps: float
    driver: Driver = Driver()
    obj_type: ObjectType = ObjectType.VEHICLE
    max_speed_mps: float = np.inf
    light_stops: tuple[tuple[float, str], ...] = ()
    stop_signs: tuple[tuple[float, float], ...] = ()
    holds: tuple[Hold, ...] = ()
    spawn_s: float = 0.0
    ignore_lights: bool = False
    ignore_conflicts: bool = False
    priority: int = 0
    essential: bool = False
    center_offset_m: float = 0.0
    yield_to_pedestrians: bool = True
    lanes: tuple[str, ...] = ()
    speed_scale: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class FixedObject:
    """An object on a precomputed trajectory (pedestrians, parked cars, cones).

    Attributes:
        token: Track token.
        obj_type: Its type.
        states: ``(T, 7)`` indexed by ``AgentIndex``.
        valid: ``(T,)`` observed.
        essential: The scenario depends on it.
    """

    token: str
    obj_type: ObjectType
    states: FloatArray
    valid: BoolArray
    essential: bool = False


@dataclass(frozen=True)
class SimResult:
    """Outcome of a simulation over ``T`` samples.

    Attributes:
        s: ``(T, D)`` arc length of each vehicle along its path (rear axle for the ego).
        v: ``(T, D)`` speed.
        a: ``(T, D)`` acceleration applied after each sample (0 at the end).
        alive: ``(T, D)`` the vehicle is on the map.
        states: ``(T, D, 7)`` box states (``AgentIndex``).
    """

    s: FloatArray
    v: FloatArray
    a: FloatArray
    alive: BoolArray
    states: FloatArray


@dataclass
class _Packed:
    """All vehicle paths resampled at ``PATH_STEP_M`` into padded arrays."""

    xy: FloatArray  # (D, K, 2)
    heading: FloatArray  # (D, K) unwrapped
    vdes: FloatArray  # (D, K)
    length: FloatArray  # (D,)

    def pose(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        d = np.arange(len(s))
        k = np.minimum(np.maximum(s * (1.0 / PATH_STEP_M), 0.0), self.xy.shape[1] - 1.001)
        k0 = k.astype(np.int64)
        f = k - k0
        xy = self.xy[d, k0] * (1 - f)[:, None] + self.xy[d, k0 + 1] * f[:, None]
        h = self.heading[d, k0] * (1 - f) + self.heading[d, k0 + 1] * f
        return xy, h

    def at(self, arr: FloatArray, s: FloatArray) -> FloatArray:
        d = np.arange(len(s))
        k = np.minimum(np.maximum(s * (1.0 / PATH_STEP_M) + 0.5, 0.0), arr.shape[1] - 1)
        return arr[d, k.astype(np.int64)]


def _pack(vehicles: Sequence[Vehicle]) -> _Packed:
    n_k = max(int(np.ceil((v.path.length + LOOKAHEAD_M + 10) / PATH_STEP_M)) + 2 for v in vehicles)
    d = len(vehicles)
    xy = np.zeros((d, n_k, 2))
    heading = np.zeros((d, n_k))
    vdes = np.zeros((d, n_k))
    q = np.arange(n_k) * PATH_STEP_M
    for i, veh in enumerate(vehicles):
        p = veh.path
        inside = np.minimum(q, p.length)
        h_unwrapped = np.interp(inside, p.s, p.heading)
        beyond = q - inside  # extend straight past the end
        xy[i, :, 0] = np.interp(inside, p.s, p.xy[:, 0]) + beyond * np.cos(h_unwrapped)
        xy[i, :, 1] = np.interp(inside, p.s, p.xy[:, 1]) + beyond * np.sin(h_unwrapped)
        heading[i] = h_unwrapped
        kappa = np.abs(np.gradient(_smooth(h_unwrapped, 8), PATH_STEP_M))
        limit = np.interp(inside, p.s, veh.speed_limit_mps) * veh.driver.speed_factor
        cap = np.sqrt(veh.driver.lat_accel_mps2 / np.maximum(kappa, 1e-6))
        v = np.minimum(np.minimum(limit, cap), veh.max_speed_mps)
        if veh.center_offset_m > 0:  # the ego comes to rest at the end of its path
            v = np.where(q > p.length - veh.length_m, 0.0, v)
        # Anticipate lower caps ahead: v^2(s) <= min_{s' >= s} v^2(s') + 2 b (s' - s).
        b = veh.driver.anticipation_mps2
        w = v**2 + 2 * b * q
        vdes[i] = np.sqrt(np.maximum(np.minimum.accumulate(w[::-1])[::-1] - 2 * b * q, 0.0))
    lengths = np.array([v.path.length for v in vehicles])
    return _Packed(xy, heading, vdes, lengths)


def _smooth(x: FloatArray, half_width: int) -> FloatArray:
    """Moving average with edge padding."""
    if half_width <= 0 or len(x) < 3:
        return x
    k = np.ones(2 * half_width + 1) / (2 * half_width + 1)
    return np.convolve(np.pad(x, half_width, mode="edge"), k, mode="valid")


# ================================================================================= conflicts
@dataclass
class _Conflicts:
    """Vehicle-vehicle conflicts: ``a`` and ``b`` meet at ``sa`` / ``sb`` (centre-path arc)."""

    a: npt.NDArray[np.int64]
    b: npt.NDArray[np.int64]
    sa: FloatArray  # stop position of a's front bumper
    sb: FloatArray
    ca: FloatArray  # a's rear must pass this to have cleared the conflict
    cb: FloatArray
    merge: BoolArray  # a merge (paths join) rather than a crossing
    prio: npt.NDArray[np.int8]  # -1 undecided, 0 a goes first, 1 b goes first

    @staticmethod
    def empty() -> _Conflicts:
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return _Conflicts(zi, zi, z, z, z, z, np.zeros(0, bool), np.zeros(0, np.int8))


def connector_crossings(m: Map) -> dict[tuple[str, str], FloatArray]:
    """Crossing points of lane-connector baselines at more than 20 degrees, per id pair
    (both orders), computed once per map."""
    cached = _CROSSINGS.get(m)
    if cached is not None:
        return cached
    conns = [lane for lane in m.lanes.values() if lane.is_connector]
    out: dict[tuple[str, str], FloatArray] = {}
    if conns:
        lines = np.array([c.baseline.linestring for c in conns], dtype=object)
        ia, ib = shapely.STRtree(lines).query(lines, predicate="intersects")
        for i, j in zip(ia.tolist(), ib.tolist(), strict=True):
            if i >= j:
                continue
            ci, cj = conns[i], conns[j]
            if ci.outgoing == cj.outgoing or ci.incoming == cj.incoming:
                continue  # common end (a merge) or common start (a diverge)
            for pt in _conflict_points(shapely.intersection(lines[i], lines[j])):
                p = np.array([pt.x, pt.y])
                hi = ci.baseline.interpolate(ci.baseline.project(p))[2]
                hj = cj.baseline.interpolate(cj.baseline.project(p))[2]
                ang = abs(wrap_angle(hi - hj))
                if np.deg2rad(20) < ang < np.deg2rad(160):
                    out[(ci.id, cj.id)] = p
                    out[(cj.id, ci.id)] = p
                    break
    _CROSSINGS[m] = out
    return out


_CROSSINGS: weakref.WeakKeyDictionary[Map, dict[tuple[str, str], FloatArray]] = (
    weakref.WeakKeyDictionary()
)


def _find_conflicts(vehicles: Sequence[Vehicle], m: Map | None) -> _Conflicts:
    """Crossings (connectors that cross) and merges (different connectors into one lane)
    between the lane sequences of every pair of vehicles."""
    if m is None:
        return _Conflicts.empty()
    crossings = connector_crossings(m)
    out: dict[str, list[float]] = {k: [] for k in ("a", "b", "sa", "sb", "ca", "cb", "merge")}
    conn_sets = [[c for c in v.lanes if c in m.lanes and m.lanes[c].is_connector]
                 for v in vehicles]
    for i, j in combinations(range(len(vehicles)), 2):
        vi, vj = vehicles[i], vehicles[j]
        ci_list, cj_list = conn_sets[i], conn_sets[j]
        if not ci_list or not cj_list:
            continue
        for ci in ci_list:
            for cj in cj_list:
                if ci == cj:
                    continue
                if (ci, cj) in crossings:
                    p = crossings[(ci, cj)]
                    si, sj = float(vi.path.project(p)), float(vj.path.project(p))
                    if si < vi.s_m - vi.length_m or sj < vj.s_m - vj.length_m:
                        continue
                    hi, hj = vi.path.interpolate(si)[2], vj.path.interpolate(sj)[2]
                    sin = max(abs(np.sin(hi - hj)), 0.35)
                    clear_i = (vj.width_m / 2 + 1.0) / sin
                    clear_j = (vi.width_m / 2 + 1.0) / sin
                    _append(out, i, j, si - clear_i, sj - clear_j,
                            si + clear_i + vj.length_m / 2, sj + clear_j + vi.length_m / 2, False)
                elif m.lanes[ci].outgoing == m.lanes[cj].outgoing:
                    # Merge into the same lane: where the paths come within 2.2 m.
                    p = m.lanes[ci].baseline.xy[-1]
                    si, sj = float(vi.path.project(p)), float(vj.path.project(p))
                    if si < vi.s_m or sj < vj.s_m:
                        continue
                    sa, sb = _merge_start(vi.path, si, vj.path, sj)
                    _append(out, i, j, sa, sb, si + 5.0, sj + 5.0, True)
    if not out["a"]:
        return _Conflicts.empty()
    return _Conflicts(
        np.array(out["a"], np.int64), np.array(out["b"], np.int64), np.array(out["sa"]),
        np.array(out["sb"]), np.array(out["ca"]), np.array(out["cb"]),
        np.array(out["merge"], bool), np.full(len(out["a"]), -1, np.int8),
    )


def _append(out: dict[str, list[float]], i: int, j: int, sa: float, sb: float, ca: float,
            cb: float, merge: bool) -> None:
    for k, val in (("a", i), ("b", j), ("sa", sa), ("sb", sb), ("ca", ca), ("cb", cb),
                   ("merge", merge)):
        out[k].append(float(val))


def _conflict_points(geom: shapely.Geometry) -> list[shapely.Point]:
    pts: list[shapely.Point] = []
    for g in shapely.get_parts(geom):
        if isinstance(g, shapely.Point):
            pts.append(g)
        elif isinstance(g, shapely.LineString) and g.length > 0.5:
            pts.append(shapely.Point(g.coords[0]))
    return pts


def _merge_start(pa: Path, sa: float, pb: Path, sb: float) -> tuple[float, float]:
    """Walk back from a merge point to where the two paths are still 2.2 m apart."""
    back = np.arange(0.0, 40.0, 0.5)
    qa = pa.interpolate(np.maximum(sa - back, 0.0))[:, :2]
    qb = pb.interpolate(np.maximum(sb - back, 0.0))[:, :2]
    gap = np.hypot(*(qa - qb).T)
    far = np.flatnonzero(gap > 2.2)
    k = int(far[0]) if len(far) else len(back) - 1
    return max(sa - back[k], 0.0), max(sb - back[k], 0.0)


# ======================================================================= pedestrian conflicts
@dataclass
class _PedConflicts:
    veh: npt.NDArray[np.int64]
    s_stop: FloatArray  # front-bumper stop position
    s_clear: FloatArray  # rear must pass this to have cleared the crossing
    occupied: BoolArray  # (C, T): a pedestrian is (or will be within 2 s) on the path

    @staticmethod
    def empty(num_samples: int) -> _PedConflicts:
        return _PedConflicts(np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                             np.zeros((0, num_samples), bool))


def _find_ped_conflicts(
    vehicles: Sequence[Vehicle], fixed: Sequence[FixedObject], num_samples: int,
) -> _PedConflicts:
    """Where each pedestrian's walk crosses each vehicle's path, and when the pedestrian is
    within the vehicle's corridor there (dilated back in time by the driver's
    ``pedestrian_lookahead_s``)."""
    peds = []
    for f in fixed:
        if f.obj_type not in (ObjectType.PEDESTRIAN, ObjectType.BICYCLE) or not f.valid.any():
            continue
        xy = f.states[f.valid, :2]
        if np.ptp(xy[:, 0]) + np.ptp(xy[:, 1]) > 0.5:
            peds.append(f)
    if not peds:
        return _PedConflicts.empty(num_samples)
    walks = np.array([shapely.LineString(f.states[f.valid, :2]) for f in peds], dtype=object)
    paths = np.array([v.path.linestring for v in vehicles], dtype=object)
    pi, vi = shapely.STRtree(paths).query(walks, predicate="intersects")
    veh_idx: list[int] = []
    stops: list[float] = []
    clears: list[float] = []
    occ: list[BoolArray] = []
    t_idx = np.arange(num_samples)
    for p_k, v_k in zip(pi.tolist(), vi.tolist(), strict=True):
        veh = vehicles[v_k]
        if not veh.yield_to_pedestrians:
            continue
        f = peds[p_k]
        for pt in _conflict_points(shapely.intersection(walks[p_k], paths[v_k]))[:1]:
            p = np.array([pt.x, pt.y])
            s_c = float(veh.path.project(p))
            h = veh.path.interpolate(s_c)[2]
            d = f.states[:, :2] - p
            # Lateral distance of the pedestrian from the vehicle's path near the crossing.
            lat = np.abs(-np.sin(h) * d[:, 0] + np.cos(h) * d[:, 1])
            lon = np.abs(np.cos(h) * d[:, 0] + np.sin(h) * d[:, 1])
            inside = f.valid & (lat < veh.width_m / 2 + 1.2) & (lon < 4.0)
            if not inside.any():
                continue
            cs = np.concatenate([[0], np.cumsum(inside)])
            dil = round(veh.driver.pedestrian_lookahead_s / DT_S)
            hi = np.minimum(t_idx + dil + 1, num_samples)
            veh_idx.append(v_k)
            stops.append(s_c - 2.5)
            clears.append(s_c + 1.5 + veh.length_m / 2)
            occ.append(cs[hi] - cs[:-1] > 0)
    if not veh_idx:
        return _PedConflicts.empty(num_samples)
    return _PedConflicts(np.array(veh_idx, np.int64), np.array(stops), np.array(clears),
                         np.array(occ))


# ================================================================================ simulation
def simulate(
    vehicles: Sequence[Vehicle],
    fixed: Sequence[FixedObject],
    light_ids: Sequence[str],
    light_status: npt.NDArray[np.int8],
    num_samples: int,
    dt_s: float = DT_S,
    lane_map: Map | None = None,
) -> SimResult:
    """Simulate every vehicle over ``num_samples`` samples.

    Args:
        vehicles: The driven vehicles (D >= 1).
        fixed: Objects on precomputed trajectories, ``(T, 7)`` states each.
        light_ids: Connector ids of ``light_status``'s columns.
        light_status: ``(T, M)`` ``TrafficLightStatus`` codes.
        num_samples: T.
        dt_s: Step.
        lane_map: The map the vehicles' ``lanes`` refer to (for crossing and merge conflicts).
    """
    t_n = num_samples
    d_n = len(vehicles)
    packed = _pack(vehicles)
    length = np.array([veh.length_m for veh in vehicles])
    width = np.array([veh.width_m for veh in vehicles])
    off = np.array([veh.center_offset_m for veh in vehicles])
    acc_max = np.array([veh.driver.accel_mps2 for veh in vehicles])
    dec = np.array([veh.driver.decel_mps2 for veh in vehicles])
    brake = np.array([veh.driver.max_brake_mps2 for veh in vehicles])
    headway = np.array([veh.driver.headway_s for veh in vehicles])
    s0_gap = np.array([veh.driver.min_gap_m for veh in vehicles])
    delta = np.array([veh.driver.delta for veh in vehicles])
    yellow = np.array([veh.driver.yellow_decel_mps2 for veh in vehicles])
    jerk = np.array([veh.driver.jerk_mps3 or np.inf for veh in vehicles])
    lat_margin = np.array([veh.driver.lateral_margin_m for veh in vehicles])
    spawn_t = np.array([veh.spawn_s for veh in vehicles])
    ignore_conf = np.array([veh.ignore_conflicts for veh in vehicles])
    times = np.arange(t_n) * dt_s
    scale = np.ones((t_n, d_n))
    for i, veh in enumerate(vehicles):
        if veh.speed_scale:
            knots = sorted(veh.speed_scale)
            scale[:, i] = np.interp(times, [k[0] for k in knots], [k[1] for k in knots])
    prio_class = np.array([veh.priority for veh in vehicles])

    # Objects seen by the leader search: D vehicles, then F fixed objects (rows filled per step).
    f_n = len(fixed)
    m_n = d_n + f_n
    f_states = (np.stack([f.states for f in fixed], 1) if f_n else np.zeros((t_n, 0, 7)))
    f_valid = (np.stack([f.valid for f in fixed], 1) if f_n else np.zeros((t_n, 0), bool))
    f_speed = np.hypot(f_states[..., AgentIndex.VELOCITY_X], f_states[..., AgentIndex.VELOCITY_Y])
    o_xy = np.zeros((m_n, 2))
    o_h = np.zeros(m_n)
    o_len = np.concatenate([length, np.zeros(f_n)])
    o_wid = np.concatenate([width, np.zeros(f_n)])
    o_speed = np.zeros(m_n)
    o_alive = np.zeros(m_n, bool)
    o_extra = np.concatenate([np.zeros(d_n), np.array(
        [0.6 if f.obj_type == ObjectType.PEDESTRIAN else 0.0 for f in fixed])])
    is_vehicle = np.concatenate([np.ones(d_n, bool), np.zeros(f_n, bool)])
    # Light stops.
    col = {cid: k for k, cid in enumerate(light_ids)}
    ls_veh, ls_s, ls_col = [], [], []
    for i, veh in enumerate(vehicles):
        if veh.ignore_lights:
            continue
        for s_m, cid in veh.light_stops:
            if cid in col:
                ls_veh.append(i)
                ls_s.append(s_m)
                ls_col.append(col[cid])
    ls_veh_a = np.array(ls_veh, np.int64)
    ls_s_a = np.array(ls_s)
    ls_col_a = np.array(ls_col, np.int64)
    ls_committed = np.zeros(len(ls_veh), bool)
    # Stop signs: 0 approaching, 1 dwelling, 2 released.
    ss_veh = np.array([i for i, veh in enumerate(vehicles) for _ in veh.stop_signs], np.int64)
    ss_s = np.array([sv for veh in vehicles for sv, _ in veh.stop_signs])
    ss_dwell = np.array([w for veh in vehicles for _, w in veh.stop_signs])
    ss_state = np.zeros(len(ss_veh), np.int8)
    ss_since = np.zeros(len(ss_veh))
    # Holds.
    h_veh = np.array([i for i, veh in enumerate(vehicles) for _ in veh.holds], np.int64)
    h_s = np.array([h.s_m for veh in vehicles for h in veh.holds])
    h_from = np.array([h.from_s for veh in vehicles for h in veh.holds])
    h_until = np.array([h.until_s for veh in vehicles for h in veh.holds])

    conf = _find_conflicts(vehicles, lane_map) if d_n > 1 else _Conflicts.empty()
    ped = _find_ped_conflicts(vehicles, fixed, t_n)

    s = np.array([veh.s_m for veh in vehicles], dtype=np.float64)
    v = np.array([veh.v_mps for veh in vehicles], dtype=np.float64)
    a_prev = np.zeros(d_n)
    spawned = spawn_t <= 0.0
    finished = np.zeros(d_n, bool)
    out_s = np.zeros((t_n, d_n))
    out_v = np.zeros((t_n, d_n))
    out_a = np.zeros((t_n, d_n))
    out_alive = np.zeros((t_n, d_n), bool)
    out_states = np.zeros((t_n, d_n, len(AgentIndex)))
    win = np.arange(0.0, LOOKAHEAD_M, WINDOW_STEP_M)
    lead_prev: tuple[npt.NDArray[np.int64], FloatArray, FloatArray] | None = None
    v_prev = v

    for t in range(t_n):
        time_s = t * dt_s
        # Spawning: appear once the entry is clear.
        pending = ~spawned & (spawn_t <= time_s + 1e-9)
        alive = spawned & ~finished
        xy, hdg = packed.pose(s)
        if pending.any():
            for k in np.flatnonzero(pending).tolist():
                others = alive.copy()
                others[k] = False
                gap = np.hypot(*(xy[others] - xy[k]).T) if others.any() else np.array([np.inf])
                if gap.min() > length[k] + 6.0:
                    spawned[k] = True
            alive = spawned & ~finished
        centre = xy + off[:, None] * np.column_stack([np.cos(hdg), np.sin(hdg)])
        out_s[t], out_v[t], out_alive[t] = s, v, alive
        st = out_states[t]
        st[:, AgentIndex.X] = centre[:, 0]
        st[:, AgentIndex.Y] = centre[:, 1]
        st[:, AgentIndex.HEADING] = wrap_angle(hdg)
        st[:, AgentIndex.LENGTH] = length
        st[:, AgentIndex.WIDTH] = width
        st[:, AgentIndex.VELOCITY_X] = v * np.cos(hdg)
        st[:, AgentIndex.VELOCITY_Y] = v * np.sin(hdg)
        if t == t_n - 1:
            break

        s_c = s + off  # centre arc length along the (rear-axle) path
        front = s_c + length / 2
        # ------------------------------------------------------------ leaders in the corridor
        interaction = np.zeros(d_n)
        need = np.zeros(d_n)  # deceleration that kinematically suffices for the worst obstacle
        if t % 2 == 0 or lead_prev is None:
            o_xy[:d_n] = centre
            o_xy[d_n:] = f_states[t, :, :2]
            o_h[:d_n] = hdg
            o_h[d_n:] = f_states[t, :, AgentIndex.HEADING]
            o_len[d_n:] = f_states[t, :, AgentIndex.LENGTH]
            o_wid[d_n:] = f_states[t, :, AgentIndex.WIDTH]
            o_speed[:d_n] = v
            o_speed[d_n:] = f_speed[t]
            o_alive[:d_n] = alive
            o_alive[d_n:] = f_valid[t]
            lead = _leaders(packed, centre, hdg, s_c, width, length, lat_margin, alive, o_xy,
                            o_h, o_len, o_wid, o_speed, o_alive, o_extra, is_vehicle, win)
        else:
            # Odd steps: carry the leaders over, advancing each gap by the relative motion.
            li, lg, lv = lead_prev
            lead = (li, lg + (lv - v_prev[li]) * dt_s, lv)
        lead_prev = lead
        li, lg, lv = lead
        if len(li):
            term = _idm_term(v[li], lv, lg, s0_gap[li], headway[li], acc_max[li], dec[li])
            np.maximum.at(interaction, li, term)
            np.maximum.at(need, li, _kinematic_decel(v[li], lv, lg - s0_gap[li]))

        # ------------------------------------------------------------ virtual stops
        stop_at = np.full(d_n, np.inf)  # nearest front-bumper stop position ahead
        if len(ls_veh_a):
            status = light_status[t, ls_col_a]
            vi = ls_veh_a
            gap_l = ls_s_a - front[vi]
            before = gap_l > -0.5
            need_l = np.where(gap_l > 0.3, v[vi] ** 2 / (2 * np.maximum(gap_l, 0.3)), np.inf)
            is_yellow = status == TrafficLightStatus.YELLOW
            is_red = status == TrafficLightStatus.RED
            ls_committed |= is_yellow & before & (need_l > yellow[vi])
            ls_committed &= ~(status == TrafficLightStatus.GREEN)
            stop = before & (is_red | is_yellow) & ~ls_committed
            np.minimum.at(stop_at, vi[stop], ls_s_a[stop])
        if len(ss_veh):
            gap_s = ss_s - front[ss_veh]
            arrived = (ss_state == 0) & (gap_s < 3.0) & (v[ss_veh] < 0.2)
            ss_state[arrived] = 1
            ss_since[arrived] = time_s
            done = (ss_state == 1) & (time_s - ss_since >= ss_dwell)
            ss_state[done] = 2
            active = (ss_state < 2) & (gap_s > -1.0)
            np.minimum.at(stop_at, ss_veh[active], ss_s[active])
        if len(h_veh):
            active = (time_s >= h_from) & (time_s < h_until)
            np.minimum.at(stop_at, h_veh[active], h_s[active])
        own_stop = stop_at.copy()  # stops that make a vehicle "not arriving" at a conflict
        if len(conf.a):
            mv, mgap, mlead = _resolve_conflicts(conf, s_c, length, v, alive, own_stop,
                                                 ignore_conf, prio_class, stop_at)
            if len(mv):
                term = _idm_term(v[mv], mlead, np.maximum(mgap, 0.05), s0_gap[mv], headway[mv],
                                 acc_max[mv], dec[mv])
                np.maximum.at(interaction, mv, term)
                np.maximum.at(need, mv, _kinematic_decel(v[mv], mlead, mgap - s0_gap[mv]))
        if len(ped.veh):
            vi = ped.veh
            rear = s_c[vi] - length[vi] / 2
            dist = ped.s_stop - front[vi]
            committed = dist < v[vi] ** 2 / (2 * 5.0) - 0.5
            on = ped.occupied[:, t] & (rear < ped.s_clear) & ~committed & (dist > -1.0)
            np.minimum.at(stop_at, vi[on], ped.s_stop[on])
        has_stop = np.isfinite(stop_at)
        if has_stop.any():
            i_s = np.flatnonzero(has_stop & alive)
            gap_v = stop_at[i_s] - front[i_s]
            term = _idm_term(v[i_s], np.zeros(len(i_s)), gap_v, np.full(len(i_s), 0.5),
                             headway[i_s] * 0.5, acc_max[i_s], dec[i_s])
            np.maximum.at(interaction, i_s, term)
            np.maximum.at(need, i_s, _kinematic_decel(v[i_s], np.zeros(len(i_s)), gap_v - 0.5))

        # ------------------------------------------------------------ IDM and integration
        # Desired speed previewed 1 s ahead, so slowing for a bend or a lower limit starts in
        # time; above it, close the excess within about half a second.
        v_des = np.maximum(packed.at(packed.vdes, s_c + v) * scale[t], 0.1)
        free = 1.0 - (np.maximum(v, 0.0) / v_des) ** delta
        free = np.where(v > v_des, np.minimum(free, -2.0 * (v - v_des) / acc_max), free)
        a_cmd = np.minimum(np.maximum(acc_max * (free - interaction), -brake), acc_max)
        # IDM over-brakes when an obstacle first appears far ahead; never brake much harder
        # than what stops (or matches the leader's speed) in the gap (the ACC model's idea),
        # or than the free-road term alone asks for (slowing for a curve or a lower limit).
        a_free = np.maximum(acc_max * free, -brake)
        bound = np.minimum(-np.minimum(np.maximum(1.5 * need, 1.0), brake), a_free)
        a_cmd = np.maximum(a_cmd, bound)
        # Jerk-limited drivers ease into acceleration; braking may ramp fast when it must.
        up = jerk * dt_s
        down = np.where(interaction > 0.9, 15.0, np.maximum(jerk, 4.0)) * dt_s
        a = np.minimum(np.maximum(a_cmd, a_prev - down), a_prev + up)
        v_new = v + a * dt_s
        stopped = v_new < 0.0
        a = np.where(stopped, -v / dt_s, a)
        v_new = np.maximum(v_new, 0.0)
        ds = 0.5 * (v + v_new) * dt_s
        a = np.where(alive, a, 0.0)
        ds = np.where(alive, ds, 0.0)
        v_new = np.where(alive, v_new, v)
        out_a[t] = a
        s = s + ds
        v_prev = v
        v = v_new
        a_prev = np.where(alive, a, 0.0)
        finished |= spawned & (s + off + length / 2 >= packed.length + 0.0) & (off == 0.0)
    return SimResult(out_s, out_v, out_a, out_alive, out_states)


def _leaders(
    packed: _Packed, centre: FloatArray, hdg: FloatArray, s_c: FloatArray, width: FloatArray,
    length: FloatArray, lat_margin: FloatArray, alive: BoolArray, o_xy: FloatArray,
    o_h: FloatArray, o_len: FloatArray, o_wid: FloatArray, o_speed: FloatArray,
    o_alive: BoolArray, o_extra: FloatArray, is_vehicle: BoolArray, win: FloatArray,
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """Objects in each vehicle's corridor ahead: ``(vehicle, bumper gap, speed along path)``.

    Candidates are objects within reach, not far behind and (for vehicles) not oncoming; each
    is projected onto the nearest sample of the vehicle's path ahead and kept if its box
    overlaps the vehicle's width there (plus a margin, larger for pedestrians).
    """
    d_n = len(centre)
    ar = np.arange(d_n)
    kw_all = np.minimum(((s_c[:, None] + win[None, :]) * (1.0 / PATH_STEP_M) + 0.5).astype(np.int64),
                        packed.xy.shape[1] - 1)
    w_all = packed.xy[ar[:, None], kw_all]  # (D, W, 2) corridor samples ahead
    lo = w_all.min(axis=1)
    hi = w_all.max(axis=1)
    # Broad phase: objects near the corridor's bounding box, not far behind, not oncoming.
    reach = (width / 2 + lat_margin + 1.0)[:, None] + (0.5 * np.maximum(o_len, o_wid)
                                                         + o_extra)[None, :]
    ox, oy = o_xy[:, 0][None, :], o_xy[:, 1][None, :]
    cand = ((ox > lo[:, :1] - reach) & (ox < hi[:, :1] + reach)
            & (oy > lo[:, 1:] - reach) & (oy < hi[:, 1:] + reach)
            & o_alive[None, :] & alive[:, None])
    cand[ar, ar] = False
    ch, sh = np.cos(hdg), np.sin(hdg)
    rel_x = ox - centre[:, :1]
    rel_y = oy - centre[:, 1:]
    cand &= rel_x * ch[:, None] + rel_y * sh[:, None] > -8.0
    o_ch, o_sh = np.cos(o_h), np.sin(o_h)
    oncoming = ((ch[:, None] * o_ch[None, :] + sh[:, None] * o_sh[None, :]) < -0.5) \
        & is_vehicle[None, :]
    cand &= ~oncoming
    pi, pm = np.nonzero(cand)
    if not len(pi):
        return pi, np.zeros(0), np.zeros(0)
    r = o_xy[pm][:, None, :] - w_all[pi]
    d2 = r[..., 0] ** 2 + r[..., 1] ** 2
    kmin = np.argmin(d2, axis=1)
    rows = np.arange(len(pi))
    kw = kw_all[pi]
    rr = r[rows, kmin]
    hw = packed.heading[pi, kw[rows, kmin]]
    tx, ty = np.cos(hw), np.sin(hw)
    lon = rr[:, 0] * tx + rr[:, 1] * ty
    lat = np.abs(rr[:, 1] * tx - rr[:, 0] * ty)
    ahead = kmin * WINDOW_STEP_M + lon
    dh = o_h[pm] - hw
    cd, sd = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    side = 0.5 * (o_len[pm] * sd + o_wid[pm] * cd)
    hit = (lat < width[pi] / 2 + side + lat_margin[pi] + o_extra[pm]) & (ahead > 0.0) \
        & (kmin < len(win) - 1)
    pi, pm = pi[hit], pm[hit]
    ext = 0.5 * (o_len[pm] * cd[hit] + o_wid[pm] * sd[hit])
    gap = ahead[hit] - length[pi] / 2 - ext
    v_lead = np.maximum(o_speed[pm] * np.cos(dh[hit]), 0.0)
    return pi, gap, v_lead


def _idm_term(
    v: FloatArray, v_lead: FloatArray, gap: FloatArray, s0: FloatArray, headway: FloatArray,
    a: FloatArray, b: FloatArray,
) -> FloatArray:
    """IDM interaction term ``(s*/s)^2`` (the dynamic part of s* clamped at 0, so a faster
    leader never pulls; the gap floored at 5 cm)."""
    return idm_interaction_term(v, v_lead, gap, s0, headway, a, b, "dynamic", 0.05)


def _kinematic_decel(v: FloatArray, v_lead: FloatArray, gap: FloatArray) -> FloatArray:
    """Constant deceleration that brings ``v`` down to ``v_lead`` within ``gap`` (inf if the
    gap is gone)."""
    dv2 = np.maximum(v**2 - v_lead**2, 0.0)
    return np.where(gap > 0.1, dv2 / (2 * np.maximum(gap, 0.1)), np.inf)


def _resolve_conflicts(
    c: _Conflicts, s_c: FloatArray, length: FloatArray, v: FloatArray, alive: BoolArray,
    own_stop: FloatArray, ignore: BoolArray, prio_class: npt.NDArray[np.int64],
    stop_at: FloatArray,
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """Decide who goes first at each conflict.

    Crossings: whoever yields gets a stop before the conflict zone (added to ``stop_at``).
    Merges: whoever is behind follows the other as if it were already in its lane.

    Returns:
        ``(vehicle, gap_m, leader_speed_mps)`` of the virtual leaders that merges create.
    """
    a, b = c.a, c.b
    front_a = s_c[a] + length[a] / 2
    front_b = s_c[b] + length[b] / 2
    passed_a = s_c[a] - length[a] / 2 > c.ca
    passed_b = s_c[b] - length[b] / 2 > c.cb
    active = alive[a] & alive[b] & ~passed_a & ~passed_b
    c.prio[~active] = -1
    dist_a = c.sa - front_a
    dist_b = c.sb - front_b
    # A vehicle held by its own stop (red light, stop sign, hold) before the conflict is not
    # arriving.
    blocked_a = own_stop[a] < c.sa + 0.5
    blocked_b = own_stop[b] < c.sb + 0.5
    eta_a = np.where(blocked_a, np.inf, np.maximum(dist_a, 0.0) / np.maximum(v[a], 0.5))
    eta_b = np.where(blocked_b, np.inf, np.maximum(dist_b, 0.0) / np.maximum(v[b], 0.5))
    commit_a = (dist_a < v[a] ** 2 / (2 * 4.0) + 0.3) & ~blocked_a
    commit_b = (dist_b < v[b] ** 2 / (2 * 4.0) + 0.3) & ~blocked_b
    near = active & ((dist_a < 45.0) | (dist_b < 45.0))
    # Merges: the one further along (relative to where the paths meet) goes first.
    rel_a = s_c[a] - c.sa
    rel_b = s_c[b] - c.sb
    a_first = np.where(
        ignore[a] != ignore[b], ignore[a],
        np.where(c.merge, np.where(blocked_a != blocked_b, blocked_b, rel_a >= rel_b),
                 np.where(commit_a != commit_b, commit_a,
                          np.where(prio_class[a] != prio_class[b], prio_class[a] > prio_class[b],
                                   eta_a <= eta_b))),
    )
    decided = c.prio >= 0
    # Hysteresis: keep an earlier decision unless the other side is clearly earlier, or a
    # commitment / an ignoring driver overrules it.
    earlier_b = np.where(c.merge, (rel_b > rel_a + 3.0) | (blocked_a & ~blocked_b),
                         eta_b + 1.5 < eta_a)
    earlier_a = np.where(c.merge, (rel_a > rel_b + 3.0) | (blocked_b & ~blocked_a),
                         eta_a + 1.5 < eta_b)
    over_b = (commit_b & ~commit_a & ~c.merge) | (ignore[b] & ~ignore[a])
    over_a = (commit_a & ~commit_b & ~c.merge) | (ignore[a] & ~ignore[b])
    keep_a = decided & (c.prio == 0) & ~over_b & (~earlier_b | over_a)
    keep_b = decided & (c.prio == 1) & ~over_a & (~earlier_a | over_b)
    new_a = np.where(decided, keep_a | (~keep_b & a_first), a_first)
    c.prio = np.where(near, np.where(new_a, 0, 1), c.prio).astype(np.int8)
    cross = ~c.merge
    yield_a = near & cross & (c.prio == 1) & ~ignore[a] & (dist_a > -0.5)
    yield_b = near & cross & (c.prio == 0) & ~ignore[b] & (dist_b > -0.5)
    np.minimum.at(stop_at, a[yield_a], c.sa[yield_a])
    np.minimum.at(stop_at, b[yield_b], c.sb[yield_b])
    # Merge followers: project the leader onto the follower's path.
    fa = near & c.merge & (c.prio == 1) & ~ignore[a] & ~blocked_b & ~blocked_a
    fb = near & c.merge & (c.prio == 0) & ~ignore[b] & ~blocked_a & ~blocked_b
    gap_a = (s_c[b] - c.sb + c.sa) - s_c[a] - (length[a] + length[b]) / 2
    gap_b = (s_c[a] - c.sa + c.sb) - s_c[b] - (length[a] + length[b]) / 2
    veh = np.concatenate([a[fa], b[fb]])
    gap = np.concatenate([gap_a[fa], gap_b[fb]])
    lead_v = np.concatenate([v[b[fa]], v[a[fb]]])
    return veh, gap, lead_v


# ================================================================================= collisions
def box_overlaps(
    states_a: FloatArray, states_b: FloatArray, inflate_m: float = 0.0
) -> BoolArray:
    """Separating-axis overlap test of oriented boxes, broadcast over leading axes.

    Args:
        states_a: ``(..., 7)`` box states (``AgentIndex``).
        states_b: ``(..., 7)`` box states, broadcastable against ``states_a``.
        inflate_m: Grow every box by this margin on each side.
    """
    ca = _corners(states_a, inflate_m)
    cb = _corners(states_b, inflate_m)
    ca, cb = np.broadcast_arrays(ca, cb)
    sep = np.zeros(ca.shape[:-2], bool)
    for poly in (ca, cb):
        for k in range(2):
            edge = poly[..., k + 1, :] - poly[..., k, :]
            axis = np.stack([-edge[..., 1], edge[..., 0]], -1)
            pa = np.einsum("...kd,...d->...k", ca, axis)
            pb = np.einsum("...kd,...d->...k", cb, axis)
            sep |= (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~sep


def _corners(states: FloatArray, inflate_m: float) -> FloatArray:
    """Box corners of ``(..., 7)`` object states, each half-size grown by ``inflate_m``."""
    hl = states[..., AgentIndex.LENGTH] / 2 + inflate_m
    hw = states[..., AgentIndex.WIDTH] / 2 + inflate_m
    return box_corners(states[..., :3], 2.0 * hl, 2.0 * hw)


def colliding_pairs(
    states: FloatArray, valid: BoolArray, inflate_m: float = 0.0
) -> list[tuple[int, int, int]]:
    """Pairs of objects whose boxes overlap at some sample: ``(first sample, i, j)``, i < j.

    Args:
        states: ``(T, N, 7)`` box states.
        valid: ``(T, N)``.
        inflate_m: Safety margin added to every box.
    """
    n = valid.shape[1]
    if n < 2:
        return []
    iu, ju = np.triu_indices(n, 1)
    radius = 0.5 * np.hypot(states[..., AgentIndex.LENGTH], states[..., AgentIndex.WIDTH])
    dx = states[:, iu, 0] - states[:, ju, 0]
    dy = states[:, iu, 1] - states[:, ju, 1]
    near = (np.hypot(dx, dy) < radius[:, iu] + radius[:, ju] + 2 * inflate_m) & valid[:, iu] & valid[:, ju]
    tt, pp = np.nonzero(near)
    if not len(tt):
        return []
    hit = box_overlaps(states[tt, iu[pp]], states[tt, ju[pp]], inflate_m)
    found: dict[tuple[int, int], int] = {}
    for t, p in zip(tt[hit].tolist(), pp[hit].tolist(), strict=True):
        key = (int(iu[p]), int(ju[p]))
        if key not in found:
            found[key] = t
    return sorted((t, i, j) for (i, j), t in found.items())


# =============================================================================== fixed objects
def static_object(token: str, obj_type: ObjectType, pose: Sequence[float], length_m: float,
                  width_m: float, num_samples: int, essential: bool = False) -> FixedObject:
    """An object that never moves."""
    st = np.zeros((num_samples, len(AgentIndex)))
    st[:, :3] = pose
    st[:, AgentIndex.LENGTH] = length_m
    st[:, AgentIndex.WIDTH] = width_m
    return FixedObject(token, obj_type, st, np.ones(num_samples, bool), essential)


@dataclass(frozen=True)
class Walk:
    """A pedestrian's plan: walk ``path`` from time ``start_s`` at ``speed_mps``.

    Attributes:
        path: Walking line.
        start_s: When it starts walking (it stands at the start before).
        speed_mps: Walking speed.
        pauses: ``(arc_m, duration_s)``: stand at that point along the path for a while.
        size_m: Box (length, width).
        appear_s: When it is first observed.
        vanish_at_end: Unobserved once it reaches the end of its path.
    """

    path: Path
    start_s: float
    speed_mps: float
    pauses: tuple[tuple[float, float], ...] = ()
    size_m: tuple[float, float] = (0.6, 0.6)
    appear_s: float = 0.0
    vanish_at_end: bool = True


def pedestrian(token: str, walk: Walk, num_samples: int, dt_s: float = DT_S,
               essential: bool = False) -> FixedObject:
    """A pedestrian on a scripted walk (smooth 1.5 m/s^2 starts, 3 m/s^2 stops)."""
    t = np.arange(num_samples) * dt_s
    arc = np.zeros(num_samples)
    speed_t = np.zeros(num_samples)
    pos, speed = 0.0, 0.0
    pauses = sorted(walk.pauses)
    pause_until = -1.0
    for k in range(1, num_samples):
        tk = t[k]
        target = walk.speed_mps if tk >= walk.start_s else 0.0
        if pauses and pos >= pauses[0][0]:
            pause_until = tk + pauses[0][1]
            pauses = pauses[1:]
        if tk < pause_until:
            target = 0.0
        speed = max(speed + min(max(target - speed, -3.0 * dt_s), 1.5 * dt_s), 0.0)
        pos = min(pos + speed * dt_s, walk.path.length)
        arc[k] = pos
        speed_t[k] = speed if pos < walk.path.length else 0.0
    pose = walk.path.interpolate(arc)
    st = np.zeros((num_samples, len(AgentIndex)))
    st[:, :3] = pose
    st[:, AgentIndex.LENGTH], st[:, AgentIndex.WIDTH] = walk.size_m
    st[:, AgentIndex.VELOCITY_X] = speed_t * np.cos(pose[:, 2])
    st[:, AgentIndex.VELOCITY_Y] = speed_t * np.sin(pose[:, 2])
    valid = t >= walk.appear_s - 1e-9
    if walk.vanish_at_end:
        valid &= arc < walk.path.length - 1e-6
    return FixedObject(token, ObjectType.PEDESTRIAN, st, valid, essential)


def lane_speed_limits(m: Map, lane_ids: Sequence[str], path: Path, default_mps: float) -> FloatArray:
    """Speed limit at each vertex of a path built from ``lane_ids`` (``default`` where None)."""
    starts = np.concatenate([[0.0], np.cumsum([m.lanes[i].baseline.length for i in lane_ids])])
    limits = np.array([m.lanes[i].speed_limit_mps or default_mps for i in lane_ids])
    k = np.clip(np.searchsorted(starts, path.s, side="right") - 1, 0, len(lane_ids) - 1)
    return limits[k]
