"""Conflicts of the traffic simulation: where vehicles' lane sequences cross or merge and where
pedestrians' walks cross vehicles' paths, found once per scene, and who yields, decided every
step."""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import ObjectType
from llm_assist.core.path import Path
from llm_assist.core.units import DT_S
from llm_assist.scenarios.builtin.traffic import FixedObject, Vehicle
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

@dataclass
class VehicleConflicts:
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
    def empty() -> VehicleConflicts:
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return VehicleConflicts(zi, zi, z, z, z, z, np.zeros(0, bool), np.zeros(0, np.int8))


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


def find_conflicts(vehicles: Sequence[Vehicle], m: Map | None) -> VehicleConflicts:
    """Crossings (connectors that cross) and merges (different connectors into one lane)
    between the lane sequences of every pair of vehicles."""
    if m is None:
        return VehicleConflicts.empty()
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
        return VehicleConflicts.empty()
    return VehicleConflicts(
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
class PedestrianConflicts:
    """Vehicle-pedestrian conflicts: vehicle ``veh`` stops at ``s_stop`` while ``occupied``."""

    veh: npt.NDArray[np.int64]
    s_stop: FloatArray  # front-bumper stop position
    s_clear: FloatArray  # rear must pass this to have cleared the crossing
    occupied: BoolArray  # (C, T): a pedestrian is (or will be within 2 s) on the path

    @staticmethod
    def empty(num_samples: int) -> PedestrianConflicts:
        return PedestrianConflicts(np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                             np.zeros((0, num_samples), bool))


def find_pedestrian_conflicts(
    vehicles: Sequence[Vehicle], fixed: Sequence[FixedObject], num_samples: int,
) -> PedestrianConflicts:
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
        return PedestrianConflicts.empty(num_samples)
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
        return PedestrianConflicts.empty(num_samples)
    return PedestrianConflicts(np.array(veh_idx, np.int64), np.array(stops), np.array(clears),
                         np.array(occ))



def resolve_conflicts(
    c: VehicleConflicts, s_c: FloatArray, length: FloatArray, v: FloatArray, alive: BoolArray,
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


def resolve_pedestrian_conflicts(
    ped: PedestrianConflicts, t: int, s_c: FloatArray, front: FloatArray, length: FloatArray,
    v: FloatArray, stop_at: FloatArray,
) -> None:
    """Pedestrians have right of way: a vehicle stops before a walk that is (or soon will be)
    occupied until it has cleared it, unless it can no longer stop (added to ``stop_at``)."""
    if len(ped.veh):
        vi = ped.veh
        rear = s_c[vi] - length[vi] / 2
        dist = ped.s_stop - front[vi]
        committed = dist < v[vi] ** 2 / (2 * 5.0) - 0.5
        on = ped.occupied[:, t] & (rear < ped.s_clear) & ~committed & (dist > -1.0)
        np.minimum.at(stop_at, vi[on], ped.s_stop[on])
