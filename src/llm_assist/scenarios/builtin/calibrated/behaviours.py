"""Human behaviours layered onto a scenario plan: each one a pure function of the plan and an RNG.

The ``easy`` generators (``builtin.types``) describe careful, rule-abiding traffic; nuPlan's logs
are people. Each behaviour below takes a ``compose.Spec`` and returns a new one, drawing its
parameters from the distribution its docstring states (uniform unless said otherwise), so the
calibrated suite is still a pure function of ``(seed, type, index)``. ``compose.realise`` then
simulates everything together with the expert (which reacts, so it stays collision-free and on
the road; plans it cannot make safe are redrawn).

Names: ``s`` arc length along the expert's rear-axle path [m], ``t`` seconds from the first
sample (iteration 0 at ``T0_S`` = 2 s), ``v`` speeds [m/s].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely

from llm_assist.core.indices import ObjectType
from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import shapes, traffic
from llm_assist.scenarios.builtin.compose import NUM_SAMPLES, T0_S, Ctx, Spec
from llm_assist.scenarios.builtin.expert import offset_ego_path
from llm_assist.scenarios.builtin.traffic import Driver, Hold, Vehicle, Walk
from llm_assist.world.map import Map

FRONT_M = PACIFICA.front_length_m
REAR_M = PACIFICA.rear_length_m


@dataclass(frozen=True, slots=True)
class Range:
    """A uniform distribution ``U(lo, hi)``."""

    lo: float
    hi: float

    def draw(self, rng: np.random.Generator) -> float:
        """One sample."""
        return float(rng.uniform(self.lo, self.hi))


# ==================================================================================== experts
EXPERT_SPEED = Range(0.96, 1.08)
"""Desired speed of a human expert as a fraction of the limit (PDM-Closed targets at most 1.0)."""
EXPERT_ACCEL = Range(1.6, 2.4)
EXPERT_HEADWAY = Range(0.9, 1.5)
EXPERT_JERK = Range(3.0, 4.5)
EXPERT_LAT = Range(2.6, 3.4)
EXPERT_PED_LOOKAHEAD = Range(2.5, 3.5)


def human_expert(spec: Spec, rng: np.random.Generator, speed: Range = EXPERT_SPEED, *,
                 corners: bool = True) -> Spec:
    """A human expert: desired speed ``speed`` x limit, accel 1.6-2.4 m/s^2, headway 0.9-1.5 s,
    jerk 3-4.5 m/s^3, curve lateral acceleration 2.6-3.4 m/s^2 (``corners``; at junctions the
    type's own, since tight turns taken faster are more than a log-replay tracker follows),
    yields 2.5-3.5 s before a pedestrian. Scenario-specific slow experts (factor below 0.9) are
    sped up by the same ratio but kept under 1.0. The initial speed is scaled with the desired
    speed when cruising."""
    old = spec.ego_driver
    factor = speed.draw(rng)
    lat = EXPERT_LAT.draw(rng) if corners else old.lat_accel_mps2
    if old.speed_factor < 0.9:  # the type wants a slow expert (crossings, bays, bends)
        factor = min(old.speed_factor * factor / 0.95, 0.98)
    drv = replace(
        old, speed_factor=factor, accel_mps2=max(old.accel_mps2, EXPERT_ACCEL.draw(rng)),
        headway_s=min(old.headway_s, EXPERT_HEADWAY.draw(rng)),
        min_gap_m=min(old.min_gap_m, 2.5), jerk_mps3=EXPERT_JERK.draw(rng),
        lat_accel_mps2=max(old.lat_accel_mps2, lat),
        pedestrian_lookahead_s=min(old.pedestrian_lookahead_s, EXPERT_PED_LOOKAHEAD.draw(rng)),
        lateral_margin_m=min(old.lateral_margin_m, 0.35),
    )
    v0 = spec.ego_v_mps
    limit0 = float(spec.ego.speed_limit_mps[0])
    if v0 > 0.8 * old.speed_factor * limit0:  # cruising at its desired speed
        v0 = v0 * min(factor / old.speed_factor, 1.15)
    return replace(spec, ego_driver=drv, ego_v_mps=v0,
                   details={**spec.details, "expert_speed_factor": round(factor, 4)})


TRAFFIC_SPEED = Range(1.0, 1.12)
"""Multiplier on a background driver's desired speed (people drive at or above the limit)."""
TRAFFIC_ACCEL = Range(1.4, 2.4)
"""How hard every driver pulls away [m/s^2] (at least its own; nuPlan's IDM agents: 1.0)."""


def human_traffic(spec: Spec, rng: np.random.Generator, speed: Range = TRAFFIC_SPEED,
                  headway: Range = Range(0.8, 1.0), accel: Range = TRAFFIC_ACCEL) -> Spec:
    """Every driver pulls away at ``accel`` (queues clear the way people's do); background
    drivers (not the scenario's essential actors, not capped ones) also drive ``speed`` x
    faster and keep ``headway`` x their time gap. nuPlan's reactive IDM agents drive at the
    limit and accelerate at 1 m/s^2, so a logged expert that follows such traffic closely runs
    into them in the reactive challenge: what separates the two challenges there."""
    out = []
    for v in spec.vehicles:
        a = max(v.driver.accel_mps2, accel.draw(rng))
        v = replace(v, driver=replace(v.driver, accel_mps2=a))
        if v.essential or np.isfinite(v.max_speed_mps) or v.holds:
            out.append(v)
            continue
        k = speed.draw(rng)
        drv = replace(v.driver, speed_factor=v.driver.speed_factor * k,
                      headway_s=v.driver.headway_s * headway.draw(rng))
        out.append(replace(v, driver=drv, v_mps=v.v_mps * k))
    return replace(spec, vehicles=out)


# ============================================================================ lane geometry
def _siblings(m: Map, lane_id: str, side: int) -> str | None:
    lane = m.lanes[lane_id]
    for other in m.lanes.values():
        if (other.roadblock_id == lane.roadblock_id and not other.is_connector
                and other.index == lane.index + side):
            return other.id
    return None


def parallel_lanes(m: Map, lanes: Sequence[str], side: int) -> list[str] | None:
    """The lane sequence beside ``lanes`` (``side`` -1: left, +1: right) through the same
    roadblocks, joined by connectors; None where a lane has no such neighbour (intersections,
    lane drops)."""
    out: list[str] = []
    for lane_id in lanes:
        if m.lanes[lane_id].is_connector:
            continue
        sib = _siblings(m, lane_id, side)
        if sib is None:
            return None
        if out:
            conn = [c for c in m.lanes[out[-1]].outgoing if m.lanes[c].outgoing
                    and m.lanes[c].outgoing[0] == sib]
            if not conn:
                return None
            out.append(conn[0])
        out.append(sib)
    return out or None


def _ego_lane_ids(spec: Spec) -> list[str]:
    """The expert's base lanes up to its first lane change (same roadblock twice = a change)."""
    m = spec.map
    seen: set[str] = set()
    out: list[str] = []
    for lane_id in spec.ego.lanes:
        rb = m.lanes[lane_id].roadblock_id
        if rb in seen:
            break
        seen.add(rb)
        out.append(lane_id)
    return out


def _ego_s_at(spec: Spec, t: float) -> float:
    """Rough expert rear-axle arc at time ``t`` (constant speed: where a rule-based follower
    would be; the simulation decides the real one)."""
    return spec.ego_s_m + max(spec.ego_v_mps, 1.0) * t


# ===================================================================================== cut-ins
CUT_IN_GAP = Range(3.0, 10.0)
"""Bumper gap to the expert's front when the cut-in vehicle is in the lane [m]."""
CUT_IN_DV = Range(-3.0, 2.0)
"""Its speed minus the expert's initial speed [m/s]."""
CUT_IN_TIME = Range(T0_S + 1.0, T0_S + 8.0)
CUT_IN_DURATION = Range(2.0, 3.5)


def cut_in(spec: Spec, rng: np.random.Generator) -> Spec:
    """A vehicle from a neighbouring lane (side drawn 50/50 where both exist) changes into the
    expert's lane in front of it: completes at ``CUT_IN_TIME`` within ``CUT_IN_GAP`` of the
    expert's front, ``CUT_IN_DV`` faster, over ``CUT_IN_DURATION`` s. No-op on roads without a
    parallel lane."""
    m = spec.map
    lanes = _ego_lane_ids(spec)
    sides = [k for k in (-1, 1) if parallel_lanes(m, lanes, k)]
    if not sides:
        return spec
    side = int(rng.choice(sides))
    source = parallel_lanes(m, lanes, side)
    assert source is not None
    ctx = Ctx(rng, m)
    ctx._count = {"cutin": sum(v.token.startswith("cutin_") for v in spec.vehicles)}
    size = ctx.car_size()
    v_c = max(spec.ego_v_mps + CUT_IN_DV.draw(rng), 2.0)
    t_c = CUT_IN_TIME.draw(rng)
    dur = CUT_IN_DURATION.draw(rng)
    centre_c = _ego_s_at(spec, t_c) + FRONT_M + CUT_IN_GAP.draw(rng) + size[0] / 2
    s_start = centre_c - v_c * t_c
    s1 = centre_c
    s0 = max(s1 - v_c * dur, s_start + 1.0)
    if s_start < size[0] or s0 >= s1:
        return spec
    limit = float(np.interp(s1, spec.ego.path.s, spec.ego.speed_limit_mps))
    drv = ctx.driver(speed_factor=max(v_c / max(limit, 1.0), 0.5) * 1.02, headway_s=0.8,
                     min_gap_m=1.5)
    veh = ctx.vehicle(source, s_start, v_c, size=size, driver=drv, change=(lanes, s0, s1),
                      prefix="cutin", essential=True)
    return replace(spec, vehicles=[*spec.vehicles, veh],
                   details={**spec.details, "cut_in": {"side": side, "t_s": round(t_c, 2)}})


# =============================================================================== hard braking
HARD_BRAKE_DECEL = Range(3.0, 4.5)
"""The lead's braking [m/s^2] (nuPlan's comfort bound is 4.05)."""
HARD_BRAKE_TIME = Range(T0_S + 1.0, T0_S + 9.0)
HARD_BRAKE_DWELL = Range(0.5, 4.0)
"""How long it stays stopped (or slowed) before driving on [s]."""


def _lead(spec: Spec) -> int | None:
    """Index of the nearest vehicle starting ahead of the expert on its own lanes."""
    own = set(spec.ego.lanes)
    best, best_d = None, np.inf
    for k, v in enumerate(spec.vehicles):
        if not own & set(v.lanes) or v.holds or v.ignore_lights:
            continue
        xy = v.path.interpolate(v.s_m)[:2]
        s_on = float(spec.ego.path.project(xy))
        if np.hypot(*(spec.ego.path.interpolate(s_on)[:2] - xy)) > 1.0:
            continue
        d = s_on - spec.ego_s_m
        if 0.0 < d < best_d:
            best, best_d = k, d
    return best


def hard_brake(spec: Spec, rng: np.random.Generator) -> Spec:
    """The expert's lead brakes at ``HARD_BRAKE_DECEL`` to a stop at ``HARD_BRAKE_TIME`` (a
    scripted hold placed at its stopping distance), waits ``HARD_BRAKE_DWELL``, then goes on.
    No-op without a lead."""
    k = _lead(spec)
    if k is None:
        return spec
    v = spec.vehicles[k]
    t_b = HARD_BRAKE_TIME.draw(rng)
    decel = HARD_BRAKE_DECEL.draw(rng)
    v_b = max(v.v_mps, 1.0)
    s_b = v.s_m + v_b * t_b
    stop = s_b + v.length_m / 2 + v_b**2 / (2 * decel) + 0.5
    if stop > v.path.length - 5.0:
        return spec
    drv = replace(v.driver, decel_mps2=decel, max_brake_mps2=decel + 0.8, min_gap_m=1.0)
    lead = replace(v, driver=drv, holds=(Hold(stop, t_b + HARD_BRAKE_DWELL.draw(rng), t_b),),
                   essential=True)
    vehicles = list(spec.vehicles)
    vehicles[k] = lead
    return replace(spec, vehicles=vehicles,
                   details={**spec.details, "hard_brake": {"t_s": round(t_b, 2),
                                                           "decel_mps2": round(decel, 2)}})


# ============================================================================= all-way stops
STOP_DWELL = Range(0.8, 2.0)
"""How long a driver stands at an all-way stop sign before going by arrival order [s]."""
STOP_DECEL_MPS2 = 2.2
"""A major-road driver farther than its stopping distance at this deceleration (+1 m) from the
line stops; a nearer one keeps its right of way."""


def all_way_stop(spec: Spec, rng: np.random.Generator) -> Spec:
    """A stop-sign junction becomes an all-way stop, as most of nuPlan's unsignalised US
    intersections are: drivers on the major arms that can still stop comfortably also stop
    (dwell ``STOP_DWELL``) and then go by arrival order (the simulation's conflict rules), so
    in the log they wait for the expert. nuPlan's reactive IDM agents know no stop signs: they
    drive through at the limit, which is what the reactive challenge tests here. No-op at
    signalised junctions or where the expert has no stop sign."""
    if spec.light_ids or not spec.ego_stop_signs:
        return spec
    out, changed = [], 0
    for v in spec.vehicles:
        if v.priority < 1 or v.stop_signs or not v.lanes:
            out.append(v)
            continue
        line = spec.map.lanes[v.lanes[0]].baseline.length - 0.3
        d = line - v.s_m - v.length_m / 2
        if d < v.v_mps**2 / (2 * STOP_DECEL_MPS2) + 1.0:
            out.append(v)
            continue
        out.append(replace(v, stop_signs=((line, STOP_DWELL.draw(rng)),), priority=0))
        changed += 1
    if not changed:
        return spec
    return replace(spec, vehicles=out, details={**spec.details, "all_way_stop": changed})


# ================================================================================= tailgaters
TAILGATE_HEADWAY = Range(0.5, 0.9)


def tailgater(spec: Spec, rng: np.random.Generator) -> Spec:
    """A vehicle close behind the expert: time gap ``TAILGATE_HEADWAY`` s, desired speed
    1.05-1.15 x the limit. A planner that brakes earlier than the expert gets rear-ended
    (not its fault in nuPlan) and is crowded in the reactive challenge."""
    lanes = _ego_lane_ids(spec)
    ctx = Ctx(rng, spec.map)
    ctx._count = {"tail": 0}
    size = ctx.car_size()
    hw = TAILGATE_HEADWAY.draw(rng)
    v0 = spec.ego_v_mps
    gap = 2.0 + v0 * hw
    path = spec.ego.path
    base = ctx.vehicle(lanes, 1.0, size=size)
    xy = path.interpolate(spec.ego_s_m)[:2]
    s_here = float(base.path.project(xy))
    centre = s_here - REAR_M - gap - size[0] / 2
    if centre < size[0]:
        return spec
    drv = ctx.driver(headway_s=hw, min_gap_m=1.5, speed_factor=float(rng.uniform(1.05, 1.15)))
    veh = replace(base, token="tail_000", s_m=centre, v_mps=v0, driver=drv)
    return replace(spec, vehicles=[*spec.vehicles, veh])


# ================================================================================= jaywalkers
JAYWALK_SPEED = Range(1.1, 1.9)
JAYWALK_AHEAD_S = Range(3.0, 6.0)
"""When the expert would reach the walking line, the walker is this long before it [s]."""


def jaywalker(spec: Spec, rng: np.random.Generator, *, kind: str = "pedestrian") -> Spec:
    """A pedestrian (or cyclist, 3-5 m/s) crosses the road away from any crosswalk, 40-110 m
    ahead of the expert along its path, from a random side, reaching the expert's lane
    ``JAYWALK_AHEAD_S`` s before a constant-speed expert would get there. The expert yields."""
    path = spec.ego.path
    v_e = max(spec.ego_v_mps, 3.0)
    d_ahead = float(rng.uniform(40.0, 110.0)) + v_e * T0_S
    s_x = spec.ego_s_m + d_ahead
    if s_x > path.length - 20.0:
        return spec
    side = float(rng.choice([-1.0, 1.0]))
    half = float(rng.uniform(5.5, 8.0))
    start = path.from_frenet(np.array([s_x]), np.array([side * half]))[0, :2]
    end = path.from_frenet(np.array([s_x + float(rng.uniform(-3.0, 3.0))]),
                           np.array([-side * half]))[0, :2]
    speed = JAYWALK_SPEED.draw(rng) if kind == "pedestrian" else float(rng.uniform(3.0, 5.0))
    t_arrive = d_ahead / v_e
    t_lane = t_arrive - JAYWALK_AHEAD_S.draw(rng)
    t_start = t_lane - (half - 2.0) / speed
    if t_start < 0.5:
        return spec
    line = Path(shapes.line(start, end, 0.5))
    size = (0.6, 0.6) if kind == "pedestrian" else (1.8, 0.7)
    walk = Walk(line, t_start, speed, size_m=size)
    ped = traffic.pedestrian(f"jay_{kind[:3]}_000", walk, NUM_SAMPLES)
    if kind != "pedestrian":
        from llm_assist.core.indices import ObjectType

        ped = replace(ped, obj_type=ObjectType.BICYCLE)
    return replace(spec, fixed=[*spec.fixed, ped],
                   details={**spec.details, "jaywalker": {"kind": kind,
                                                          "s_m": round(s_x, 2)}})


# ============================================================================== tight queues
QUEUE_GAP = Range(0.6, 1.0)
"""Bumper gap [m] of a standing queue ahead of the expert once it has closed up (under nuPlan's
1 m IDM jam distance: a reactive agent spawned there stands instead of creeping forward)."""
QUEUE_STANDING_MPS = 0.5
"""A vehicle slower than this at the first sample counts as standing."""
QUEUE_LINK_M = 6.0
"""Vehicles this close (bumper to bumper) belong to the same queue."""


def _ahead_on_path(spec: Spec) -> list[tuple[int, float]]:
    """``(index, centre arc on the expert's path)`` of the vehicles whose centre lies on the
    expert's path (within 1 m laterally) ahead of it, nearest last."""
    own = set(spec.ego.lanes)
    out = []
    for k, v in enumerate(spec.vehicles):
        if not own & set(v.lanes):
            continue
        xy = v.path.interpolate(v.s_m)[:2]
        s_on = float(spec.ego.path.project(xy))
        if np.hypot(*(spec.ego.path.interpolate(s_on)[:2] - xy)) > 1.0:
            continue
        if s_on > spec.ego_s_m:
            out.append((k, s_on))
    return sorted(out, key=lambda kv: -kv[1])


def tight_queue(spec: Spec, rng: np.random.Generator) -> Spec:
    """A standing queue ahead of the expert closes up to ``QUEUE_GAP`` bumper gaps, as people
    queue at lights: the front vehicle stays where it is, the ones behind it move up (and keep
    that jam gap), and a standing expert moves up by as much as its own lead did. In the log
    nothing changes for the expert; nuPlan's reactive IDM agents (1 m jam gap) spawned there
    stand instead of creeping forward, so the queue no longer opens room for a follower that
    creeps into it (what nuPlan's IDM planner does in both challenges). No-op without a
    standing queue of at least two vehicles ahead."""
    chain = [(k, s_c) for k, s_c in _ahead_on_path(spec)
             if spec.vehicles[k].v_mps < QUEUE_STANDING_MPS and not spec.vehicles[k].holds]
    if len(chain) < 2:
        return spec
    vehicles = list(spec.vehicles)
    k0, old_c = chain[0]
    new_c, prev_len = old_c, vehicles[k0].length_m
    shift, moved, whole = 0.0, 0, True
    for k, s_c in chain[1:]:
        v = vehicles[k]
        if old_c - prev_len / 2 - (s_c + v.length_m / 2) > QUEUE_LINK_M:
            whole = False
            break
        gap = QUEUE_GAP.draw(rng)
        shift = max(new_c - prev_len / 2 - gap - v.length_m / 2 - s_c, 0.0)
        vehicles[k] = replace(v, s_m=v.s_m + shift,
                              driver=replace(v.driver, min_gap_m=min(v.driver.min_gap_m, gap)))
        moved += 1
        old_c, new_c, prev_len = s_c, s_c + shift, v.length_m
    if not moved:
        return spec
    standing = whole and spec.ego_v_mps < QUEUE_STANDING_MPS
    ego_s = spec.ego_s_m + (shift if standing else 0.0)
    return replace(spec, vehicles=vehicles, ego_s_m=ego_s,
                   details={**spec.details, "tight_queue": moved})


# ============================================================================= no turn on red
def no_turn_on_red(spec: Spec, rng: np.random.Generator) -> Spec:
    """While the expert's own connector into a signalised junction is red, every other
    connector out of the same lane is red too (no turn on red, no protected-left phase for
    that lane meanwhile). In the log nothing the expert does changes; nuPlan's reactive IDM
    agents extend their route through any green connector out of their lane, so without this
    the expert's lead, stopped at red, turns off on the next green arrow instead of standing
    in front of the expert. No-op without lights on the expert's route."""
    from llm_assist.core.indices import TrafficLightStatus as TL

    if spec.light_status is None or not spec.light_ids:
        return spec
    ids = list(spec.light_ids)
    mine = next((c for c in spec.ego.lanes if c in ids), None)
    if mine is None:
        return spec
    m = spec.map
    into = next((i for i in spec.ego.lanes if mine in m.lanes[i].outgoing), None)
    if into is None:
        return spec
    others = [ids.index(c) for c in m.lanes[into].outgoing if c != mine and c in ids]
    st = spec.light_status.copy()
    red = st[:, ids.index(mine)] == TL.RED
    if not others or not red.any():
        return spec
    for j in others:
        st[red, j] = TL.RED
    if np.array_equal(st, spec.light_status):
        return spec
    return replace(spec, light_status=st.astype(np.int8),
                   details={**spec.details, "no_turn_on_red": True})


# ============================================================================== obstructions
OBSTRUCTION_AHEAD = Range(8.0, 20.0)
"""Gap from the expert's front at iteration 0 (constant speed) to the object [m]."""
OBSTRUCTION_PENETRATION = Range(0.15, 0.4)
"""How far the object reaches into the footprint of an ego centred in the lane [m]."""
OBSTRUCTION_LENGTH = Range(1.2, 3.0)
OBSTRUCTION_WIDTH = Range(0.8, 1.6)
NUDGE_CLEARANCE_M = 0.7
"""The expert passes the object with this gap (more than ``val14.CLEARANCE_M``)."""


def _clear_ahead(spec: Spec, xy: np.ndarray, reach_m: float) -> bool:
    """No vehicle other than the expert would meet a static object at ``xy`` (its path passes
    within ``reach_m`` + its half width of it, ahead of where it starts)."""
    for v in spec.vehicles:
        s_o = float(v.path.project(xy))
        if s_o < v.s_m - v.length_m:
            continue
        if np.hypot(*(v.path.interpolate(s_o)[:2] - xy)) < reach_m + v.width_m / 2 + 0.5:
            return False
    return True


def _kerb_place(spec: Spec, s_c: float, length: float) -> np.ndarray | None:
    """The expert's path pose at arc ``s_c`` where it drives in the kerb lane, or None
    where the expert changes lane, the route ends within 40 m after the object, or the lane
    is not the kerb (rightmost) lane."""
    m = spec.map
    lanes = _ego_lane_ids(spec)
    if len(lanes) != len({m.lanes[i].roadblock_id for i in spec.ego.lanes}):
        return None  # a lane change somewhere on the route
    if s_c + length / 2 + 40.0 > spec.ego.path.length:
        return None
    pose = spec.ego.path.interpolate(np.array([s_c]))[0]
    lane = next((i for i in lanes if not m.lanes[i].is_connector
                 and shapely.contains_xy(m.lanes[i].polygon, float(pose[0]), float(pose[1]))),
                None)
    if lane is None or _siblings(m, lane, 1) is not None:
        return None
    return pose


def _nudge_past(spec: Spec, s_c: float, length: float, shift: float) -> Spec:
    """The expert's path shifted left by ``shift`` while it passes an object centred at arc
    ``s_c`` (in over up to 25 m before its front reaches the object, out over 20 m)."""
    s = spec.ego.path.s
    s0 = s_c - length / 2 - FRONT_M  # fully nudged from here ...
    s1 = s_c + length / 2 + REAR_M  # ... to here
    ramp_in = max(min(s0 - _ego_s_at(spec, T0_S - 1.0), 25.0), 8.0)
    prof = shift * (shapes.smoothstep((s - (s0 - ramp_in)) / ramp_in)
                    - shapes.smoothstep((s - s1) / 20.0))
    return replace(spec, ego=offset_ego_path(spec.map, spec.ego, prof))


def obstruction(spec: Spec, rng: np.random.Generator) -> Spec:
    """A static object (a skip, a delivery cage, road-works kit: nuPlan's ``generic_object``)
    stands at the kerb and reaches ``OBSTRUCTION_PENETRATION`` into the footprint of an ego
    centred in its lane, ``OBSTRUCTION_AHEAD`` ahead; the expert nudges past it with
    ``NUDGE_CLEARANCE_M``. A planner that keeps to the centerline stops behind it for good (it
    is replayed in both challenges: static objects are not reactive agents); PDM-Closed's
    +-1 m proposals pass it. No-op unless the expert's lane is the kerb lane there, has no
    lane change, and no other vehicle would meet the object."""
    length, width = OBSTRUCTION_LENGTH.draw(rng), OBSTRUCTION_WIDTH.draw(rng)
    s_c = _ego_s_at(spec, T0_S) + FRONT_M + OBSTRUCTION_AHEAD.draw(rng) + length / 2
    pen = OBSTRUCTION_PENETRATION.draw(rng)
    pose = _kerb_place(spec, s_c, length)
    if pose is None:
        return spec
    lat = -(PACIFICA.half_width_m - pen + width / 2)  # its centre, right of the expert's line
    xy = spec.ego.path.from_frenet(np.array([s_c]), np.array([lat]))[0, :2]
    if not _clear_ahead(spec, xy, max(length, width) / 2):
        return spec
    obj = traffic.static_object("obstacle_000", ObjectType.GENERIC_OBJECT,
                                (float(xy[0]), float(xy[1]), float(pose[2])), length, width,
                                NUM_SAMPLES)
    spec = _nudge_past(spec, s_c, length, pen + NUDGE_CLEARANCE_M)
    return replace(spec, fixed=[*spec.fixed, obj],
                   details={**spec.details, "obstruction": {"penetration_m": round(pen, 3),
                                                            "s_m": round(s_c, 2)}})


# ============================================================================= permissive turns
PERMISSIVE_GREEN = Range(14.0, 22.0)
"""Green time of the expert's axis once its own signal turns green [s]."""


def _heading_at_start(m: Map, lane_id: str) -> float:
    xy = m.lanes[lane_id].baseline.xy
    d = xy[min(4, len(xy) - 1)] - xy[0]
    return float(np.arctan2(d[1], d[0]))


def permissive_lights(spec: Spec, rng: np.random.Generator) -> Spec:
    """Permissive phasing, as at most of nuPlan's intersections: from the moment the expert's
    signal turns green, every movement of its axis (its own approach and the opposite one:
    through, right and left) is green together for ``PERMISSIVE_GREEN`` s, then yellow 3 s;
    the cross axis is red meanwhile (and green after a 1 s all-red). A left turn now has to
    find a gap in oncoming traffic, which the expert does (it yields by the simulation's
    conflict rules); a planner that ignores crossing traffic does not. No-op without lights
    or when the expert's signal never turns green within the scenario."""
    from llm_assist.core.indices import TrafficLightStatus as TL

    if spec.light_status is None or not spec.light_ids:
        return spec
    ids = list(spec.light_ids)
    mine = [c for c in spec.ego.lanes if c in ids]
    if not mine:
        return spec
    st = spec.light_status.copy()
    col = st[:, ids.index(mine[0])]
    green = np.flatnonzero(col == TL.GREEN)
    if not len(green):
        return spec
    k0 = int(green[0])
    dt = 0.1
    n_green = round(PERMISSIVE_GREEN.draw(rng) / dt)
    h_ego = _heading_at_start(spec.map, mine[0])
    axis = np.array([abs(np.cos(_heading_at_start(spec.map, c) - h_ego)) > 0.7 for c in ids])
    t = np.arange(len(st))
    rel = t - k0
    axis_state = np.where(rel < n_green, TL.GREEN, np.where(rel < n_green + 30, TL.YELLOW, TL.RED))
    cross_state = np.where(rel >= n_green + 40, TL.GREEN, TL.RED)
    after = rel >= 0
    st[np.ix_(after, axis)] = axis_state[after][:, None]
    st[np.ix_(after, ~axis)] = cross_state[after][:, None]
    # Before the expert's green the old plan stands (its all-red precedes that green).
    return replace(spec, light_status=st.astype(np.int8),
                   details={**spec.details, "permissive": True})


__all__ = [
    "Driver",
    "Range",
    "Vehicle",
    "all_way_stop",
    "cut_in",
    "hard_brake",
    "human_expert",
    "human_traffic",
    "jaywalker",
    "no_turn_on_red",
    "obstruction",
    "parallel_lanes",
    "permissive_lights",
    "tailgater",
    "tight_queue",
]
