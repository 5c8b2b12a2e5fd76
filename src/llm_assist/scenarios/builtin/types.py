"""One generator per scenario type: each draws a plan (``compose.Spec``) from a numpy Generator.

The 14 Val14 types carry their nuPlan names; the hard long-tail set (``hard_*``) is modelled on
the qualitative cases of the LLM-Assist paper. A generator only uses the Generator it is given,
so a scenario is a pure function of (seed, type, index). Times are seconds from the first
sample (iteration 0 is at ``T0_S`` = 2 s); arc lengths are metres along a vehicle's path.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import shapely

from llm_assist.core.indices import ObjectType
from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import maps, shapes, traffic
from llm_assist.scenarios.builtin.compose import (
    NUM_SAMPLES,
    T0_S,
    Ctx,
    Spec,
    cone,
    phase_of,
    phases_4way,
    signal_plan,
)
from llm_assist.scenarios.builtin.expert import LaneChange, build_ego_path
from llm_assist.scenarios.builtin.maps import ARMS, MPH, IntersectionInfo, MapBuilder, RoadInfo
from llm_assist.scenarios.builtin.traffic import CAREFUL, Driver, Hold, Vehicle, Walk
from llm_assist.world.map import Layer

Generator = Callable[[np.random.Generator], Spec]
GENERATORS: dict[str, Generator] = {}
HARD: list[str] = []

FRONT_M = PACIFICA.front_length_m
"""Rear axle to front bumper of the ego."""


def _register(name: str, *, hard: bool = False) -> Callable[[Generator], Generator]:
    def deco(fn: Generator) -> Generator:
        GENERATORS[name] = fn
        if hard:
            HARD.append(name)
        return fn

    return deco


# ===================================================================================== helpers
def _limit(rng: np.random.Generator, mph: Sequence[int]) -> float:
    return float(rng.choice(np.asarray(mph))) * MPH


def _lane_width(rng: np.random.Generator) -> float:
    return float(np.round(rng.uniform(3.3, 3.7), 2))


def _road(ctx: Ctx, ref: np.ndarray, n_fwd: int | Sequence[int], n_bwd: int, limit: float,
          *, width: float | None = None, name: str = "builtin-road", **kw: object) -> RoadInfo:
    b = MapBuilder(name)
    fwd = [n_fwd] if isinstance(n_fwd, int) else list(n_fwd)
    road = maps.add_road(b, "r", ref, fwd_lanes=fwd, bwd_lanes=n_bwd,
                         lane_width_m=width or _lane_width(ctx.rng), speed_limit_mps=limit,
                         **kw)  # type: ignore[arg-type]
    ctx.map = b.build()
    return road


def _greens(rng: np.random.Generator) -> list[float]:
    """Green times of the 4-phase cycle: through phases 14-22 s, protected lefts 6-10 s."""
    return [float(rng.uniform(14.0, 22.0)), float(rng.uniform(6.0, 10.0)),
            float(rng.uniform(14.0, 22.0)), float(rng.uniform(6.0, 10.0))]


def _intersection(ctx: Ctx, *, signalised: bool, lanes: int, limit: float,
                  arm_m: dict[str, float] | None = None) -> IntersectionInfo:
    b = MapBuilder("builtin-intersection")
    arms = arm_m or {a: float(ctx.rng.uniform(110.0, 140.0)) for a in ARMS}
    ix = maps.add_intersection(b, "x", lanes_in=lanes, lanes_out=lanes,
                               lane_width_m=_lane_width(ctx.rng), arm_length_m=arms,
                               speed_limit_mps=limit, signalised=signalised)
    ctx.map = b.build()
    return ix


def _movement(ctx: Ctx, ix: IntersectionInfo, arm_in: str, arm_out: str,
              lane: int | None = None) -> list[str]:
    """[incoming lane, connector, outgoing lane] of a movement (a random eligible lane)."""
    conns = ix.connectors[(arm_in, arm_out)]
    m = ctx.m
    if lane is not None:
        pick = [c for c in conns if m.lanes[c].incoming[0] == ix.arms[arm_in].incoming[lane]]
        conn = pick[0] if pick else conns[0]
    else:
        conn = conns[int(ctx.rng.integers(len(conns)))]
    c = m.lanes[conn]
    return [c.incoming[0], conn, c.outgoing[0]]


def _out_arm(arm_in: str, turn: str) -> str:
    k = ARMS.index(arm_in)
    return ARMS[(k + {"STRAIGHT": 2, "RIGHT": 1, "LEFT": 3}[turn]) % 4]


def _lane_len(ctx: Ctx, lane: str) -> float:
    return ctx.m.lanes[lane].baseline.length


def _cross_traffic(
    ctx: Ctx, ix: IntersectionInfo, skip_arms: Sequence[str], *,
    light_ids: Sequence[str] = (), light_status: np.ndarray | None = None,
    per_lane: tuple[int, int] = (1, 4), flow_gap: tuple[float, float] = (8.0, 40.0),
    turn_p: tuple[float, float, float] = (0.7, 0.15, 0.15), major_priority: bool = False,
    stop_sign_dwell: float | None = None,
) -> list[Vehicle]:
    """Vehicles approaching the intersection on the other arms, consistent with the lights at
    the first sample: a standing queue behind a red (or yellow), a moving platoon on green or
    on an uncontrolled approach (the first one ``flow_gap`` before the stop line)."""
    rng = ctx.rng
    col = {c: k for k, c in enumerate(light_ids)}
    out: list[Vehicle] = []
    for arm in ARMS:
        if arm in skip_arms:
            continue
        inc = ix.arms[arm].incoming
        for k, lane in enumerate(inc):
            n = int(rng.integers(per_lane[0], per_lane[1] + 1))
            if n == 0:
                continue
            length = _lane_len(ctx, lane)
            turns = ["STRAIGHT"]
            if k == 0:
                turns.append("LEFT")
            if k == len(inc) - 1:
                turns.append("RIGHT")
            p = np.array([turn_p[["STRAIGHT", "LEFT", "RIGHT"].index(t)] for t in turns])
            moves = [str(rng.choice(turns, p=p / p.sum())) for _ in range(n)]
            seqs = [_movement(ctx, ix, arm, _out_arm(arm, t), k) for t in moves]
            head_conn = seqs[0][1]
            stopped = False
            if light_status is not None and head_conn in col:
                stopped = int(light_status[0, col[head_conn]]) != 0  # not green
            is_minor_stop = stop_sign_dwell is not None and arm not in ix.major_arms
            prio = 1 if (major_priority and arm in ix.major_arms) else 0
            signs: tuple[tuple[float, float], ...] = ()
            if is_minor_stop:
                signs = ((length - 0.3, float(stop_sign_dwell)),)  # type: ignore[arg-type]
            drv = ctx.driver()
            v_flow = (ctx.m.lanes[lane].speed_limit_mps or 12.0) * drv.speed_factor
            if stopped or (is_minor_stop and rng.uniform() < 0.5):
                s_front, v = length - float(rng.uniform(0.8, 2.0)), 0.0
            else:
                s_front, v = length - float(rng.uniform(*flow_gap)), v_flow
            for seq in seqs:
                size = ctx.car_size()
                centre = s_front - size[0] / 2
                if centre < size[0]:
                    break
                out.append(ctx.vehicle(seq, centre, v, size=size, driver=drv, priority=prio,
                                       stop_signs=signs))
                gap = (float(rng.uniform(2.0, 3.5)) if v == 0.0
                       else drv.min_gap_m + v * drv.headway_s * float(rng.uniform(1.0, 2.5)))
                s_front = centre - size[0] / 2 - gap
                drv = ctx.driver()
    return out


def _departing(ctx: Ctx, ix: IntersectionInfo, arms: Sequence[str], n: tuple[int, int] = (0, 3)
               ) -> list[Vehicle]:
    """Vehicles already past the intersection, driving away on outgoing lanes."""
    out: list[Vehicle] = []
    for arm in arms:
        for lane in ix.arms[arm].outgoing:
            k = int(ctx.rng.integers(n[0], n[1] + 1))
            if k:
                out += ctx.stream([lane], 5.0, _lane_len(ctx, lane) - 5.0, spacing=(15.0, 40.0),
                                  max_count=k)
    return out


def _crossing_peds(ctx: Ctx, ix: IntersectionInfo, arms: Sequence[str], start: tuple[float, float],
                   count: tuple[int, int] = (1, 3)) -> list[traffic.FixedObject]:
    """Pedestrians walking across the crosswalks of ``arms`` starting within ``start`` [s]."""
    out = []
    for arm in arms:
        walk = ix.arms[arm].crosswalk_walk
        if not len(walk):
            continue
        for _ in range(int(ctx.rng.integers(count[0], count[1] + 1))):
            xy = walk if ctx.rng.uniform() < 0.5 else walk[::-1]
            d = xy[-1] - xy[0]
            n = np.array([-d[1], d[0]]) / np.hypot(*d)
            xy = xy + n * float(ctx.rng.uniform(-1.3, 1.3))
            w = Walk(Path(xy), float(ctx.rng.uniform(*start)), float(ctx.rng.uniform(1.1, 1.6)))
            out.append(traffic.pedestrian(ctx.token("ped"), w, NUM_SAMPLES))
    return out


def _stop_rear_s(ctx: Ctx, lanes: Sequence[str], gap_m: float = 0.5) -> float:
    """Ego rear-axle arc length when its front is ``gap_m`` before the end of ``lanes[0]``."""
    return _lane_len(ctx, lanes[0]) - FRONT_M - gap_m


def _queue_ahead(ctx: Ctx, lanes: Sequence[str], front_s: float, count: int,
                 gaps: tuple[float, float] = (2.0, 3.5)) -> tuple[list[Vehicle], float]:
    """``count`` stationary vehicles whose first front bumper is at ``front_s`` (going back).

    Returns the vehicles and the arc length of the last one's rear bumper.
    """
    out = []
    s = front_s
    rear = front_s
    for _ in range(count):
        size = ctx.car_size()
        if s - size[0] < 2.0:
            break
        out.append(ctx.vehicle(lanes, s - size[0] / 2, 0.0, size=size))
        rear = s - size[0]
        s = rear - float(ctx.rng.uniform(*gaps))
    return out, rear


# ============================================================================ intersection types
def _starting_turn(rng: np.random.Generator, turn: str) -> Spec:
    ctx = Ctx(rng)
    signalised = bool(rng.uniform() < 0.6)
    limit = _limit(rng, (25, 30, 35))
    ix = _intersection(ctx, signalised=signalised, lanes=int(rng.integers(1, 3)), limit=limit)
    m = ctx.m
    arm = str(rng.choice(ARMS if signalised else np.array([a for a in ARMS
                                                           if a not in ix.major_arms])))
    out_arm = _out_arm(arm, turn)
    lanes = _movement(ctx, ix, arm, out_arm, 0 if turn == "LEFT" else -1)
    ego = build_ego_path(m, lanes)
    stop_s = _stop_rear_s(ctx, lanes)
    vehicles: list[Vehicle] = []
    fixed: list[traffic.FixedObject] = []
    ids: tuple[str, ...] = ()
    status = None
    signs: tuple[tuple[float, float], ...] = ()
    from_stop = bool(rng.uniform() < 0.6)
    if signalised:
        ph = phase_of(arm, out_arm)
        t_green = float(rng.uniform(3.0, 6.5))
        greens = _greens(rng)
        ids, status = signal_plan(ix, phases_4way(greens), ph, t_green)
        if from_stop:
            s0, v0 = stop_s, 0.0
        else:
            v0 = float(rng.uniform(4.0, 7.0))
            s0 = stop_s - v0 * float(rng.uniform(2.0, 4.0))
        vehicles += _cross_traffic(ctx, ix, [arm], light_ids=ids, light_status=status)
        vehicles += _departing(ctx, ix, [a for a in ARMS if a != out_arm])
        # Pedestrians cross the arms parallel to the N/S or E/W through phase.
        par = ("E", "W") if arm in ("N", "S") else ("N", "S")
        if turn == "RIGHT":
            fixed += _crossing_peds(ctx, ix, [out_arm] if out_arm in par else [],
                                    (t_green, t_green + 2.5), (0, 2))
    else:
        dwell = float(rng.uniform(1.0, 2.5))
        signs = ((_lane_len(ctx, lanes[0]) - 0.3, dwell),)
        v0 = float(rng.uniform(0.0, 6.0)) if not from_stop else 0.0
        s0 = stop_s - (v0 * float(rng.uniform(2.0, 4.0)) if v0 > 0 else 0.0)
        vehicles += _cross_traffic(ctx, ix, [arm], per_lane=(0, 2), flow_gap=(25.0, 90.0),
                                   major_priority=True,
                                   stop_sign_dwell=float(rng.uniform(1.0, 2.0)))
    # Followers behind the ego.
    n_behind = int(rng.integers(0, 3))
    if n_behind:
        behind, _ = _queue_ahead(ctx, lanes, s0 - PACIFICA.rear_length_m - 2.5 - 1.5 * v0,
                                 n_behind, (2.5 + 1.5 * v0, 4.0 + 1.5 * v0))
        vehicles += [replace(v, v_mps=v0) for v in behind]
    desc = (f"the ego starts a {turn.lower()} turn at a "
            f"{'signalised' if signalised else 'stop-sign'} intersection")
    return Spec(m, ego, s0, v0, desc, ego_stop_signs=signs, vehicles=vehicles, fixed=fixed,
                light_ids=ids, light_status=status,
                details={"signalised": signalised})


@_register("starting_left_turn")
def starting_left_turn(rng: np.random.Generator) -> Spec:
    """The ego turns left at an intersection, from a stop or a slow approach."""
    return _starting_turn(rng, "LEFT")


@_register("starting_right_turn")
def starting_right_turn(rng: np.random.Generator) -> Spec:
    """The ego turns right at an intersection, from a stop or a slow approach."""
    return _starting_turn(rng, "RIGHT")


@_register("starting_straight_traffic_light_intersection_traversal")
def starting_straight_traffic_light_intersection_traversal(rng: np.random.Generator) -> Spec:
    """The ego waits at a red light (or arrives during red), it turns green, the ego goes
    straight across."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    ix = _intersection(ctx, signalised=True, lanes=int(rng.integers(1, 3)), limit=limit)
    m = ctx.m
    arm = str(rng.choice(np.asarray(ARMS)))
    out_arm = _out_arm(arm, "STRAIGHT")
    lanes = _movement(ctx, ix, arm, out_arm)
    ego = build_ego_path(m, lanes)
    t_green = float(rng.uniform(T0_S + 1.5, T0_S + 6.5))
    greens = _greens(rng)
    ids, status = signal_plan(ix, phases_4way(greens), phase_of(arm, out_arm), t_green)
    stop_s = _stop_rear_s(ctx, lanes)
    vehicles: list[Vehicle] = []
    mode = rng.integers(3)
    if mode == 0:  # first at the line
        s0, v0 = stop_s, 0.0
    elif mode == 1:  # behind one or two waiting vehicles
        queue, rear = _queue_ahead(ctx, lanes, _lane_len(ctx, lanes[0]) - 1.0,
                                   int(rng.integers(1, 3)))
        vehicles += queue
        s0, v0 = rear - FRONT_M - float(rng.uniform(2.0, 3.0)), 0.0
    else:  # arriving while red
        v0 = float(rng.uniform(6.0, 10.0))
        s0 = stop_s - float(rng.uniform(35.0, 70.0))
    vehicles += _cross_traffic(ctx, ix, [arm], light_ids=ids, light_status=status)
    vehicles += _departing(ctx, ix, [a for a in ARMS if a != out_arm])
    return Spec(m, ego, s0, v0, "the ego waits at a red light, then crosses straight on green",
                vehicles=vehicles, light_ids=ids, light_status=status)


@_register("stopping_with_lead")
def stopping_with_lead(rng: np.random.Generator) -> Spec:
    """The lead vehicle brakes to a stop (a light turns red, or a queue ahead) and so does
    the ego behind it."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    v0 = float(rng.uniform(0.7, 0.9)) * limit
    gap = float(rng.uniform(12.0, 22.0)) + v0 * 0.8
    vehicles: list[Vehicle] = []
    ids: tuple[str, ...] = ()
    status = None
    if rng.uniform() < 0.6:
        arm_len = 200.0
        ix = _intersection(ctx, signalised=True, lanes=int(rng.integers(1, 3)), limit=limit,
                           arm_m={a: arm_len for a in ARMS})
        m = ctx.m
        arm = str(rng.choice(np.asarray(ARMS)))
        out_arm = _out_arm(arm, "STRAIGHT")
        lanes = _movement(ctx, ix, arm, out_arm)
        t_yellow = float(rng.uniform(T0_S + 0.5, T0_S + 2.5))
        lane_len = _lane_len(ctx, lanes[0])
        d_lead = float(rng.uniform(30.0, 45.0)) + v0 * 0.5  # lead front to the line at yellow
        lead_front0 = lane_len - d_lead - v0 * t_yellow
        greens = _greens(rng)
        green_s = greens[phase_of(arm, out_arm)]
        ids, status = signal_plan(ix, phases_4way(greens), phase_of(arm, out_arm),
                                  t_yellow - green_s)
        vehicles += _cross_traffic(ctx, ix, [arm], light_ids=ids, light_status=status,
                                   per_lane=(0, 3))
        vehicles += _departing(ctx, ix, [a for a in ARMS if a != out_arm])
        desc = "the lead vehicle stops at a red light and the ego stops behind it"
    else:
        road = _road(ctx, maps.straight_ref(420.0), int(rng.integers(1, 3)), 1, limit)
        m = ctx.m
        lanes = [road.fwd[0][-1]]
        # A standing queue ahead (its head holds for the whole scenario).
        q_front = float(rng.uniform(180.0, 230.0))
        queue, _ = _queue_ahead(ctx, lanes, q_front, int(rng.integers(2, 5)))
        queue[0] = replace(queue[0], holds=(Hold(q_front + 0.5, 1e9),))
        vehicles += queue
        lead_front0 = q_front - float(rng.uniform(60.0, 90.0))
        for lane in road.bwd[0]:
            vehicles += ctx.stream([lane], 0.0, 400.0, spacing=(25.0, 60.0))
        desc = "the lead vehicle stops at the end of a queue and the ego stops behind it"
    ego = build_ego_path(m, lanes)
    size = ctx.car_size()
    lead = ctx.vehicle(lanes, lead_front0 - size[0] / 2, v0, size=size, essential=True,
                       driver=ctx.driver(speed_factor=float(rng.uniform(0.9, 1.0)),
                                         decel_mps2=float(rng.uniform(2.0, 2.6))))
    vehicles.append(lead)
    s0 = lead_front0 - size[0] - gap - FRONT_M
    return Spec(m, ego, s0, v0, desc, vehicles=vehicles, light_ids=ids, light_status=status)


@_register("stationary_in_traffic")
def stationary_in_traffic(rng: np.random.Generator) -> Spec:
    """The ego stands in a queue at a red light while cross traffic flows."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    n_lanes = int(rng.integers(1, 3))
    ix = _intersection(ctx, signalised=True, lanes=n_lanes, limit=limit)
    m = ctx.m
    arm = str(rng.choice(np.asarray(ARMS)))
    out_arm = _out_arm(arm, "STRAIGHT")
    lanes = _movement(ctx, ix, arm, out_arm)
    greens = _greens(rng)
    # The cross street has its through green for most of the scenario; the ego's comes later.
    cross = ARMS[(ARMS.index(arm) + 1) % 4]
    ids, status = signal_plan(ix, phases_4way(greens), phase_of(cross, _out_arm(cross, "STRAIGHT")),
                              float(rng.uniform(-8.0, 0.0)))
    queue, rear = _queue_ahead(ctx, lanes, _lane_len(ctx, lanes[0]) - 1.0,
                               int(rng.integers(2, 6)))
    s0 = rear - FRONT_M - float(rng.uniform(2.0, 3.0))
    vehicles = list(queue)
    behind, _ = _queue_ahead(ctx, lanes, s0 - PACIFICA.rear_length_m - 2.5,
                             int(rng.integers(1, 3)))
    vehicles += behind
    for k, lane in enumerate(ix.arms[arm].incoming):  # the neighbour lane queues too
        if lane != lanes[0]:
            seq = _movement(ctx, ix, arm, out_arm, k)
            q2, _ = _queue_ahead(ctx, seq, _lane_len(ctx, lane) - 1.0, int(rng.integers(3, 8)))
            vehicles += q2
    vehicles += _cross_traffic(ctx, ix, [arm], light_ids=ids, light_status=status,
                               per_lane=(2, 5))
    vehicles += _departing(ctx, ix, [a for a in ARMS if a != out_arm], (1, 3))
    return Spec(m, build_ego_path(m, lanes), s0, 0.0,
                "the ego waits in a queue at a red light while cross traffic flows",
                vehicles=vehicles, light_ids=ids, light_status=status)


# ================================================================================= road types
def _oncoming(ctx: Ctx, road: RoadInfo, spacing: tuple[float, float] = (25.0, 60.0),
              **kw: object) -> list[Vehicle]:
    out: list[Vehicle] = []
    for k in range(len(road.bwd[0])):
        seq = [seg[k] for seg in road.bwd]
        seq = _with_connectors(ctx, seq)
        out += ctx.stream(seq, 0.0, ctx.m.lanes[seq[0]].baseline.length
                          + sum(ctx.m.lanes[i].baseline.length for i in seq[1:]) - 5.0,
                          spacing=spacing, **kw)  # type: ignore[arg-type]
    return out


def _with_connectors(ctx: Ctx, lanes: Sequence[str]) -> list[str]:
    """Insert the connectors between consecutive lanes of a road."""
    out = [lanes[0]]
    for nxt in lanes[1:]:
        conn = [c for c in ctx.m.lanes[out[-1]].outgoing if ctx.m.lanes[c].outgoing[0] == nxt]
        if not conn:
            raise ValueError(f"no connector from {out[-1]} to {nxt}")
        out += [conn[0], nxt]
    return out


def _seq_len(ctx: Ctx, lanes: Sequence[str]) -> float:
    return float(sum(ctx.m.lanes[i].baseline.length for i in lanes))


def _fwd_lane(ctx: Ctx, road: RoadInfo, k: int) -> list[str]:
    """The k-th forward lane (from the left) through every segment, with connectors."""
    return _with_connectors(ctx, [seg[min(k, len(seg) - 1)] for seg in road.fwd])


def _neighbour_traffic(ctx: Ctx, road: RoadInfo, skip: Sequence[int], s_to: float,
                       spacing: tuple[float, float] = (20.0, 45.0), **kw: object) -> list[Vehicle]:
    out: list[Vehicle] = []
    for k in range(len(road.fwd[0])):
        if k in skip:
            continue
        seq = _fwd_lane(ctx, road, k)
        out += ctx.stream(seq, 0.0, min(s_to, _seq_len(ctx, seq) - 5.0), spacing=spacing,
                          **kw)  # type: ignore[arg-type]
    return out


@_register("following_lane_with_lead")
def following_lane_with_lead(rng: np.random.Generator) -> Spec:
    """Cruising behind a slower lead vehicle in the same lane (straight or gently curved)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35, 40))
    n_fwd = int(rng.integers(1, 3))
    if rng.uniform() < 0.5:
        ref = maps.straight_ref(440.0)
    else:
        k = float(rng.uniform(1 / 400, 1 / 150)) * float(rng.choice([-1.0, 1.0]))
        ref = shapes.from_curvature((0.0, 0.0, 0.0), [100, 60, 120, 60, 100],
                                    [0, 0, k, k, 0, 0], 1.0)
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    ego = build_ego_path(ctx.m, lanes)
    v_lead = float(rng.uniform(0.6, 0.85)) * limit
    v0 = v_lead + float(rng.uniform(0.0, 1.5))
    s0 = 25.0
    lead_gap = float(rng.uniform(8.0, 16.0)) + 1.2 * v0
    lead = ctx.vehicle(lanes, s0 + FRONT_M + lead_gap + 2.5, v_lead, essential=True,
                       driver=ctx.driver(speed_factor=v_lead / limit))
    vehicles = [lead]
    vehicles += ctx.stream(lanes, lead.s_m + 30.0, _seq_len(ctx, lanes) - 5.0,
                           spacing=(30.0, 80.0), max_count=3)
    vehicles += _neighbour_traffic(ctx, road, [lane_idx], 420.0)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "the ego follows a slower lead vehicle in its lane",
                vehicles=vehicles)


@_register("behind_long_vehicle")
def behind_long_vehicle(rng: np.random.Generator) -> Spec:
    """Following a bus or a truck (10-16 m long) in the ego lane."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(420.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    v_lead = float(rng.uniform(0.5, 0.8)) * limit
    v0 = v_lead + float(rng.uniform(-0.5, 1.0))
    s0 = 30.0
    size = ctx.long_size()
    gap = float(rng.uniform(6.0, 12.0)) + 1.0 * v0
    truck = ctx.vehicle(lanes, s0 + FRONT_M + gap + size[0] / 2, v_lead, size=size,
                        essential=True, prefix="truck",
                        driver=ctx.driver(speed_factor=v_lead / limit, accel_mps2=0.9),
                        max_speed_mps=v_lead)
    vehicles = [truck]
    vehicles += _neighbour_traffic(ctx, road, [lane_idx], 400.0, long_share=0.15)
    vehicles += _oncoming(ctx, road, long_share=0.15)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, max(v0, 0.0),
                "the ego follows a long vehicle (bus or truck) in its lane", vehicles=vehicles)


@_register("high_magnitude_speed")
def high_magnitude_speed(rng: np.random.Generator) -> Spec:
    """Fast driving on a wide arterial (45-55 mph) near the speed limit."""
    ctx = Ctx(rng)
    limit = _limit(rng, (45, 50, 55))
    n_fwd = int(rng.integers(2, 4))
    k = float(rng.uniform(-1 / 1500, 1 / 1500))
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [200, 300, 200], [0, k, k, 0], 1.0)
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit, shoulder_m=1.0)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    v0 = 0.93 * limit
    s0 = 20.0
    drv = replace(CAREFUL, speed_factor=0.95, headway_s=1.6)
    vehicles: list[Vehicle] = []
    if rng.uniform() < 0.6:  # a lead far ahead at a similar speed
        vehicles.append(ctx.vehicle(lanes, s0 + float(rng.uniform(55.0, 80.0)),
                                    0.97 * limit, driver=ctx.driver(speed_factor=1.0)))
    for j in range(n_fwd):
        if j == lane_idx:
            continue
        seq = _fwd_lane(ctx, road, j)
        vehicles += ctx.stream(seq, 0.0, _seq_len(ctx, seq) - 5.0, spacing=(30.0, 70.0),
                               driver=ctx.driver(speed_factor=float(rng.uniform(0.9, 1.0))))
    vehicles += _oncoming(ctx, road, spacing=(40.0, 90.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego drives close to the speed limit on a fast multi-lane road",
                ego_driver=drv, vehicles=vehicles)


@_register("high_lateral_acceleration")
def high_lateral_acceleration(rng: np.random.Generator) -> Spec:
    """A bend of 25-60 m radius taken briskly (lateral acceleration up to about 3 m/s^2)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (30, 35, 40))
    radius = float(rng.uniform(25.0, 60.0))
    angle = float(rng.uniform(np.deg2rad(60), np.deg2rad(130)))
    sign = float(rng.choice([-1.0, 1.0]))
    kappa = sign / radius
    arc = radius * angle
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [90.0, 20.0, arc, 20.0, 200.0],
                                [0, 0, kappa, kappa, 0, 0], 0.5)
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, ref, n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    drv = replace(CAREFUL, lat_accel_mps2=float(rng.uniform(2.8, 3.3)), speed_factor=0.97)
    v0 = 0.9 * limit
    s0 = float(rng.uniform(15.0, 40.0))
    # Traffic stays clear of the ego through the bend: a box extrapolated straight along its
    # heading (as nuPlan's TTC does) would otherwise "meet" the neighbours there.
    vehicles = ctx.stream(lanes, s0 + 90.0, _seq_len(ctx, lanes) - 5.0, spacing=(40.0, 90.0),
                          max_count=2)
    for j in range(n_fwd):
        if j != lane_idx:
            seq = _fwd_lane(ctx, road, j)
            vehicles += ctx.stream(seq, s0 + 80.0, _seq_len(ctx, seq) - 5.0, spacing=(30.0, 60.0))
    if sign > 0:  # in a right bend, straight-ahead extrapolation runs into oncoming lanes
        vehicles += _oncoming(ctx, road, spacing=(60.0, 120.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes, smooth_m=1.0), s0, v0,
                f"the ego takes a {radius:.0f} m radius bend briskly", ego_driver=drv,
                vehicles=vehicles, details={"bend_radius_m": round(radius, 2)})


@_register("low_magnitude_speed")
def low_magnitude_speed(rng: np.random.Generator) -> Spec:
    """Crawling in congested traffic (the queue ahead moves at 1-2.5 m/s)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(300.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    crawl = float(rng.uniform(1.0, 2.5))
    s0 = 40.0
    v0 = crawl
    vehicles: list[Vehicle] = []
    for j in range(n_fwd):
        seq = _fwd_lane(ctx, road, j)
        head = float(rng.uniform(110.0, 150.0))
        # The jam head crawls; everyone behind it follows at the crawling speed.
        s = head
        first = True
        while s > 5.0 and len(vehicles) < 40:
            size = ctx.car_size()
            centre = s - size[0] / 2
            if j == lane_idx and centre - size[0] / 2 < s0 + FRONT_M + 3.0 + 2 * crawl \
                    and centre + size[0] / 2 > s0 - PACIFICA.rear_length_m - 3.0:
                s = s0 - PACIFICA.rear_length_m - 4.0 - 1.5 * crawl
                continue
            kw: dict[str, object] = {"max_speed_mps": crawl * float(rng.uniform(0.9, 1.1))} \
                if first else {}
            vehicles.append(ctx.vehicle(seq, centre, crawl, size=size, **kw))  # type: ignore[arg-type]
            first = False
            s = centre - size[0] / 2 - float(rng.uniform(3.0, 4.5)) - 1.5 * crawl
    vehicles += _oncoming(ctx, road, spacing=(10.0, 40.0))
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego crawls along in congested traffic", vehicles=vehicles)


@_register("near_multiple_vehicles")
def near_multiple_vehicles(rng: np.random.Generator) -> Spec:
    """Dense traffic on a multi-lane road: many vehicles within 30 m of the ego."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    n_fwd = int(rng.integers(2, 4))
    n_bwd = int(rng.integers(2, 4))
    road = _road(ctx, maps.straight_ref(360.0), n_fwd, n_bwd, limit)
    lane_idx = int(rng.integers(0, n_fwd))
    lanes = _fwd_lane(ctx, road, lane_idx)
    speed = float(rng.uniform(0.35, 0.7)) * limit
    s0 = float(rng.uniform(60.0, 90.0))
    vehicles: list[Vehicle] = []
    gap_fwd = (4.0 + 1.0 * speed, 8.0 + 1.5 * speed)
    reach = speed * 17.0 + 40.0  # how far the ego gets, plus what it sees around it
    for j in range(n_fwd):
        seq = _fwd_lane(ctx, road, j)
        avoid = [(s0 - 8.0 - speed, s0 + FRONT_M + 6.0 + 1.4 * speed)] if j == lane_idx else []
        vehicles += ctx.stream(seq, max(s0 - 50.0, 0.0), min(s0 + reach, 330.0), spacing=gap_fwd,
                               avoid=avoid, v_mps=speed, max_count=14,
                               driver=ctx.driver(speed_factor=speed / limit))
    for k in range(n_bwd):
        seq = _with_connectors(ctx, [seg[k] for seg in road.bwd])
        total = _seq_len(ctx, seq)
        # Oncoming traffic that meets the ego during the scenario.
        lo = max(total - s0 - reach - 60.0, 0.0)
        vehicles += ctx.stream(seq, lo, total - s0 + 20.0, spacing=(6.0, 20.0), max_count=12)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, speed,
                "the ego drives in dense multi-lane traffic", vehicles=vehicles)


@_register("changing_lane")
def changing_lane(rng: np.random.Generator) -> Spec:
    """The ego changes to a neighbouring lane (to overtake a slow vehicle or to reposition),
    into a gap in that lane's traffic."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35, 40))
    n_fwd = int(rng.integers(2, 4))
    road = _road(ctx, maps.straight_ref(440.0), n_fwd, int(rng.integers(1, 3)), limit)
    lane_idx = int(rng.integers(0, n_fwd))
    target_idx = lane_idx + (1 if lane_idx == 0 else -1 if lane_idx == n_fwd - 1
                             else int(rng.choice([-1, 1])))
    lanes = _fwd_lane(ctx, road, lane_idx)
    target = _fwd_lane(ctx, road, target_idx)
    v0 = float(rng.uniform(0.65, 0.9)) * limit
    s0 = 25.0
    t_lc = float(rng.uniform(T0_S + 0.5, T0_S + 4.0))
    dur = float(rng.uniform(4.0, 6.0))
    lc0 = s0 + v0 * t_lc
    change = LaneChange(tuple(target), lc0, lc0 + v0 * dur)
    ego = build_ego_path(ctx.m, lanes, change=change)
    vehicles: list[Vehicle] = []
    if rng.uniform() < 0.6:  # a slower vehicle ahead motivates the change
        vehicles.append(ctx.vehicle(lanes, s0 + 35.0 + v0 * 1.5, 0.6 * v0,
                                    driver=ctx.driver(speed_factor=0.6 * v0 / limit)))
    # Target-lane traffic with a gap around where the ego merges in.
    gap_lo = lc0 - 25.0 - 0.3 * v0 * dur
    gap_hi = lc0 + v0 * dur + 30.0
    v_t = v0 * float(rng.uniform(0.95, 1.05))
    vehicles += ctx.stream(target, 0.0, 420.0, spacing=(20.0, 45.0), v_mps=v_t,
                           avoid=[(gap_lo - v_t * t_lc, gap_hi - v_t * t_lc + 20.0)],
                           driver=ctx.driver(speed_factor=v_t / limit))
    for j in range(n_fwd):
        if j not in (lane_idx, target_idx):
            vehicles += ctx.stream(_fwd_lane(ctx, road, j), 0.0, 420.0, spacing=(20.0, 50.0))
    vehicles += _oncoming(ctx, road)
    side = "left" if target_idx < lane_idx else "right"
    return Spec(ctx.m, ego, s0, v0, f"the ego changes lane to the {side}", vehicles=vehicles,
                details={"direction": side})


def _parked(ctx: Ctx, xy: np.ndarray, heading: float, size: tuple[float, float] | None = None,
            essential: bool = False) -> traffic.FixedObject:
    length, width = size or ctx.car_size()
    return traffic.static_object(ctx.token("parked"), ObjectType.VEHICLE,
                                 (float(xy[0]), float(xy[1]), heading), length, width,
                                 NUM_SAMPLES, essential)


def _road_point(road: RoadInfo, s_m: float, lateral_m: float) -> tuple[np.ndarray, float]:
    """A point ``lateral_m`` left of the road centre line at arc ``s_m``, and the heading."""
    ref = Path(road.ref)
    pose = ref.from_frenet(s_m, lateral_m)
    return pose[:2], float(pose[2])


@_register("traversing_pickup_dropoff")
def traversing_pickup_dropoff(rng: np.random.Generator) -> Spec:
    """The ego drives past a pick-up / drop-off bay (a car park beside the road) with cars
    standing in it, people walking to them and a car pulling out."""
    ctx = Ctx(rng)
    limit = _limit(rng, (20, 25))
    n_fwd = int(rng.integers(1, 3))
    w = _lane_width(rng)
    b = MapBuilder("builtin-pickup")
    road = maps.add_road(b, "r", maps.straight_ref(360.0), fwd_lanes=[n_fwd], bwd_lanes=1,
                         lane_width_m=w, speed_limit_mps=limit)
    bay_s0 = float(rng.uniform(110.0, 140.0))
    bay_len = float(rng.uniform(35.0, 60.0))
    depth = float(rng.uniform(3.0, 5.0))
    edge = -(n_fwd * w + 0.6)
    q = np.arange(bay_s0, bay_s0 + bay_len + 0.5, 1.0)
    ref = Path(road.ref)
    inner = ref.from_frenet(q, np.full(len(q), edge + 0.05))[:, :2]
    outer = ref.from_frenet(q, np.full(len(q), edge - depth))[:, :2]
    bay = shapes.ring(inner, outer)
    bay_poly = shapely.Polygon(bay)
    b.cut_areas(Layer.WALKWAY, bay_poly)
    b.add_area(Layer.CARPARK_AREA, "pudo_0", bay_poly)
    behind = ref.from_frenet(q, np.full(len(q), edge - depth - 2.5))[:, :2]
    b.add_area(Layer.WALKWAY, "pudo_walk", shapely.Polygon(shapes.ring(outer, behind)))
    ctx.map = b.build()
    lane_idx = n_fwd - 1  # the kerb lane, right beside the bay
    lanes = _fwd_lane(ctx, road, lane_idx)
    drv = replace(CAREFUL, speed_factor=0.8)
    v0 = 0.75 * limit
    s0 = float(rng.uniform(30.0, 60.0))
    fixed: list[traffic.FixedObject] = []
    vehicles: list[Vehicle] = []
    # Cars standing in the bay.
    slots = np.arange(bay_s0 + 4.0, bay_s0 + bay_len - 4.0, 7.5)
    taken = rng.uniform(size=len(slots)) < 0.6
    lat_bay = edge - depth / 2
    for s_m in slots[taken]:
        xy, h = _road_point(road, float(s_m), lat_bay)
        fixed.append(_parked(ctx, xy, h))
    # People walking along the bay or between a car and the walkway.
    for _ in range(int(rng.integers(1, 4))):
        s_a = float(rng.uniform(bay_s0, bay_s0 + bay_len))
        lat = edge - depth - 1.2
        start, _ = _road_point(road, s_a, lat)
        end, _ = _road_point(road, s_a + float(rng.choice([-1.0, 1.0])) * float(rng.uniform(8, 25)),
                             lat)
        fixed.append(traffic.pedestrian(
            ctx.token("ped"), Walk(Path(shapes.line(start, end, 0.5)), float(rng.uniform(0, 6)),
                                   float(rng.uniform(1.0, 1.5))), NUM_SAMPLES))
    # A car pulls out of the bay ahead of the ego.
    if rng.uniform() < 0.7 and (~taken).any():
        s_p = float(bay_s0 + bay_len * float(rng.uniform(0.3, 0.7)))
        lane_path = maps.lane_sequence_path(ctx.m, lanes)
        bay_line = lane_path.offset(lat_bay - (-(lane_idx + 0.5) * w))
        pull_path = maps.blend_paths(bay_line, lane_path, s_p + 2.0, s_p + 18.0)
        v_ego_est = v0
        t_go = max((s_p - 45.0 - s0) / max(v_ego_est, 1.0), 0.5)
        size = ctx.car_size()
        limits = np.full(len(pull_path.xy), limit)
        vehicles.append(Vehicle(
            token=ctx.token("veh"), path=pull_path, speed_limit_mps=limits, length_m=size[0],
            width_m=size[1], s_m=s_p, v_mps=0.0, driver=ctx.driver(accel_mps2=1.5),
            holds=(Hold(s_p + size[0] / 2 + 0.3, t_go),), lanes=tuple(lanes)))
    vehicles += _oncoming(ctx, road)
    vehicles += ctx.stream(lanes, s0 + 60.0, _seq_len(ctx, lanes) - 5.0, spacing=(30.0, 70.0),
                           max_count=3)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes), s0, v0,
                "the ego drives past a pick-up / drop-off bay", ego_driver=drv,
                vehicles=vehicles, fixed=fixed, details={"pickup_dropoff_area": "pudo_0"})


def _crosswalk_road(ctx: Ctx, limit: float, n_fwd: int, s_cw: float, shoulder_m: float = 0.6
                    ) -> tuple[RoadInfo, np.ndarray]:
    b = MapBuilder("builtin-crosswalk")
    road = maps.add_road(b, "r", maps.straight_ref(360.0), fwd_lanes=[n_fwd],
                         bwd_lanes=int(ctx.rng.integers(1, 3)), lane_width_m=_lane_width(ctx.rng),
                         speed_limit_mps=limit, shoulder_m=shoulder_m)
    _, walk, _ = maps.add_crosswalk(b, "cw_0", road, s_cw)
    ctx.map = b.build()
    return road, walk


def _corridor_entry_time(path: Path, ped: traffic.FixedObject, half_width_m: float) -> float:
    """First time [s] a pedestrian comes within ``half_width_m`` of a path (inf if never)."""
    fr = path.frenet(ped.states[:, :2])
    inside = ped.valid & (np.abs(fr[:, 1]) < half_width_m) & (fr[:, 0] > 0.5)
    return float(np.argmax(inside)) * 0.1 if inside.any() else np.inf


@_register("waiting_for_pedestrian_to_cross")
def waiting_for_pedestrian_to_cross(rng: np.random.Generator) -> Spec:
    """Pedestrians cross at a zebra crossing in front of the ego, which stops and waits."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    s_cw = float(rng.uniform(150.0, 180.0))
    road, walk = _crosswalk_road(ctx, limit, n_fwd, s_cw)
    lanes = _fwd_lane(ctx, road, int(rng.integers(0, n_fwd)))
    ego = build_ego_path(ctx.m, lanes)
    drv = replace(CAREFUL, speed_factor=float(rng.uniform(0.6, 0.9)))
    v0 = drv.speed_factor * limit  # cruising: the arrival time below holds
    t_ped = float(rng.uniform(T0_S - 1.0, T0_S + 2.0))
    base = walk if rng.uniform() < 0.5 else walk[::-1]
    d = base[-1] - base[0]
    n = np.array([-d[1], d[0]]) / np.hypot(*d)
    fixed = []
    for k in range(int(rng.integers(1, 5))):
        xy = base + n * float(rng.uniform(-1.4, 1.4))
        fixed.append(traffic.pedestrian(
            ctx.token("ped"), Walk(Path(xy), t_ped + k * float(rng.uniform(0.0, 1.2)),
                                   float(rng.uniform(1.1, 1.5))), NUM_SAMPLES, essential=k == 0))
    # The ego would reach the crossing shortly after the first pedestrian enters its lane.
    t_enter = _corridor_entry_time(ego.path, fixed[0], PACIFICA.half_width_m + 1.2)
    t_arrive = t_enter - float(rng.uniform(0.0, 1.0))
    s0 = max(s_cw - 2.0 - FRONT_M - v0 * t_arrive, 5.0)
    vehicles = _oncoming(ctx, road)
    vehicles += ctx.stream(lanes, s_cw + 20.0, _seq_len(ctx, lanes) - 5.0, spacing=(30.0, 70.0),
                           max_count=3)
    for j in range(n_fwd):
        if lanes[0] != road.fwd[0][j]:
            vehicles += ctx.stream(_fwd_lane(ctx, road, j), 0.0, s0 - 15.0, spacing=(20.0, 40.0))
    return Spec(ctx.m, ego, s0, v0, "pedestrians cross at a zebra crossing; the ego stops and waits",
                ego_driver=drv, vehicles=vehicles, fixed=fixed)


# ==================================================================================== hard set
def _two_lane_road(ctx: Ctx, limit: float, length_m: float = 420.0) -> RoadInfo:
    return _road(ctx, maps.straight_ref(length_m), 2, int(ctx.rng.integers(1, 3)), limit)


def _time_to_reach(dist_m: float, v0: float, limit: float, accel: float = 1.2) -> float:
    """Time to cover ``dist_m`` for an ego at ``v0`` until iteration 0 that then accelerates
    at ``accel`` up to the speed limit (how a limit-seeking planner would drive)."""
    d_hist = v0 * T0_S
    if dist_m <= d_hist:
        return dist_m / max(v0, 0.1)
    rest = dist_m - d_hist
    t_acc = max(limit - v0, 0.0) / accel
    d_acc = v0 * t_acc + 0.5 * accel * t_acc**2
    if rest <= d_acc:
        return T0_S + (-v0 + np.sqrt(v0**2 + 2 * accel * rest)) / accel
    return T0_S + t_acc + (rest - d_acc) / max(limit, 0.1)


def _cruise(rng: np.random.Generator, limit: float, lo: float, hi: float) -> tuple[Driver, float]:
    """A careful expert cruising at a random fraction of the limit (and that speed)."""
    drv = replace(CAREFUL, speed_factor=float(rng.uniform(lo, hi)))
    return drv, drv.speed_factor * limit


@_register("hard_cones_intruding_lane", hard=True)
def hard_cones_intruding_lane(rng: np.random.Generator) -> Spec:
    """Cones intrude from one side past the centre of the ego lane, starting 11-17 m ahead: the
    centerline and both default +-1 m offsets are blocked, so a planner that keeps to them
    stops (and fails to progress); passing needs a larger lateral offset into the free
    neighbour lane, which the expert takes right away."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    road = _two_lane_road(ctx, limit)
    w = road.lane_width_m
    ego_idx = int(rng.integers(0, 2))
    cone_side = 1.0 if ego_idx == 0 else -1.0  # cones on the left of lane 0 / right of lane 1
    lanes = _fwd_lane(ctx, road, ego_idx)
    drv, v0 = _cruise(rng, limit, 0.6, 0.75)
    s0 = 25.0
    s_it0 = s0 + v0 * T0_S  # rear axle at iteration 0
    zone0 = s_it0 + FRONT_M + float(rng.uniform(11.0, 17.0))
    zone_len = float(rng.uniform(22.0, 40.0))
    depth = float(rng.uniform(1.8, 2.3))
    centre_lat = -(ego_idx + 0.5) * w
    edge_lat = centre_lat + cone_side * w / 2
    fixed = []
    xs = np.arange(zone0, zone0 + zone_len + 0.1, float(rng.uniform(3.0, 4.0)))
    u = (xs - zone0) / zone_len
    prof = np.clip(np.minimum(u / 0.25, (1 - u) / 0.2), 0.0, 1.0)
    for x, p in zip(xs, prof, strict=True):
        d = 0.6 + (depth - 0.6) * p  # intrusion of the cone's inner edge into the lane
        lat = edge_lat - cone_side * (d - 0.25)
        xy, h = _road_point(road, float(x), lat)
        fixed.append(cone(ctx.token("cone"), (float(xy[0]), float(xy[1])), h))
    sign_xy, sh = _road_point(road, zone0 - 8.0, edge_lat - cone_side * 0.4)
    fixed.append(traffic.static_object(ctx.token("sign"), ObjectType.CZONE_SIGN,
                                       (float(sign_xy[0]), float(sign_xy[1]), sh), 0.6, 0.6,
                                       NUM_SAMPLES))
    inner = edge_lat - cone_side * depth  # deepest inner edge (road frame)
    need = inner - cone_side * (PACIFICA.half_width_m + 0.6) - centre_lat  # ego lateral offset
    # The nudge starts 1 s before iteration 0 (the ego is still well inside its lane then).
    offsets = ((s_it0 - v0, 0.0), (zone0 - FRONT_M + 0.2 * zone_len, need),
               (zone0 + zone_len + 4.0, need), (zone0 + zone_len + 35.0, 0.0))
    ego = build_ego_path(ctx.m, lanes, offsets=offsets)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    vehicles = ctx.stream(other, zone0 + zone_len + 90.0, _seq_len(ctx, other) - 5.0,
                          spacing=(30.0, 60.0), max_count=3)
    vehicles += ctx.stream(other, 0.0, max(s0 - 40.0, 1.0), spacing=(25.0, 40.0), max_count=2)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "cones intrude past the middle of the ego lane",
                ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"intrusion_m": round(depth, 3), "ego_offset_m": round(float(need), 3)})


@_register("hard_stopped_vehicle_blocking_lane", hard=True)
def hard_stopped_vehicle_blocking_lane(rng: np.random.Generator) -> Spec:
    """A broken-down vehicle 20-27 m ahead blocks the whole ego lane (every default PDM path
    hits it, so keeping to them means stopping behind it for good); the neighbour lane is
    free and the expert changes into it to pass."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    road = _two_lane_road(ctx, limit)
    w = road.lane_width_m
    ego_idx = int(rng.integers(0, 2))
    lanes = _fwd_lane(ctx, road, ego_idx)
    drv, v0 = _cruise(rng, limit, 0.65, 0.8)
    s0 = 25.0
    s_it0 = s0 + v0 * T0_S
    size = (float(rng.uniform(4.8, 6.0)), float(rng.uniform(2.0, 2.2)))
    s_stop = s_it0 + FRONT_M + float(rng.uniform(20.0, 27.0)) + size[0] / 2
    xy, h = _road_point(road, s_stop, -(ego_idx + 0.5) * w + float(rng.uniform(-0.2, 0.2)))
    fixed = [_parked(ctx, xy, h + float(rng.uniform(-0.05, 0.05)), size, essential=True)]
    shift = w if ego_idx == 1 else -w
    back = rng.uniform() < 0.5
    offsets: list[tuple[float, float]] = [(s_it0 - v0, 0.0),
                                          (s_stop - size[0] / 2 - FRONT_M - 3.0, shift)]
    if back:
        c = s_stop + size[0] / 2 + 12.0
        offsets += [(c, shift), (c + 40.0, 0.0)]
    ego = build_ego_path(ctx.m, lanes, offsets=offsets)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    vehicles = ctx.stream(other, s_stop + 120.0, _seq_len(ctx, other) - 5.0, spacing=(30.0, 60.0),
                          max_count=3)
    vehicles += ctx.stream(other, 0.0, max(s0 - 45.0, 1.0), spacing=(25.0, 40.0), max_count=2)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "a stopped vehicle blocks the ego lane; the ego passes it "
                "in the free neighbour lane", ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"returns_to_lane": bool(back)})


@_register("hard_lane_end_early_merge", hard=True)
def hard_lane_end_early_merge(rng: np.random.Generator) -> Spec:
    """The ego lane narrows below the ego's width (without a shoulder) and ends 60-80 m ahead
    beside a dense platoon that keeps the ego's speed. Keeping to the lane leaves the road, a
    +-1 m offset runs into the platoon; the expert drops back after iteration 0 and merges
    early into the gap behind it."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    v_p = float(rng.uniform(0.75, 0.85)) * limit  # platoon speed = the ego's at first
    v_e = v_p - float(rng.uniform(3.0, 4.0))  # the expert drops back to meet the gap
    t_slow = T0_S + 0.2
    drv = replace(CAREFUL, speed_factor=min(v_p / limit, 0.95))
    scale = ((t_slow, 1.0), (t_slow + 1.5, v_e / v_p))
    v0 = v_p
    s0 = 60.0
    decel = 0.9  # what the jerk-limited expert achieves when easing off

    def pos(t: float) -> float:  # expected rear-axle arc of the expert
        if t < t_slow:
            return s0 + v_p * t
        t_dec = (v_p - v_e) / decel
        u = min(t - t_slow, t_dec)
        x = s0 + v_p * t_slow + v_p * u - 0.5 * decel * u * u
        return x + v_e * max(t - t_slow - t_dec, 0.0)

    t_lc = T0_S + float(rng.uniform(2.5, 3.5))
    dur = float(rng.uniform(3.5, 4.5))
    lc0, lc1 = pos(t_lc), pos(t_lc + dur)
    t_mid = t_lc + dur / 2
    centre_mid = pos(t_mid) + PACIFICA.rear_axle_to_center_m
    taper = float(rng.uniform(28.0, 35.0))
    drop_gap = 12.0
    taper_end = max(lc1 + FRONT_M + float(rng.uniform(10.0, 20.0)),
                    pos(T0_S) + float(rng.uniform(60.0, 80.0)))
    cut = taper_end + drop_gap / 2
    road = _road(ctx, maps.straight_ref(cut + 250.0), [2, 1], 1, limit, cuts_m=[cut], taper_m=taper,
                 drop_gap_m=drop_gap, drop_end_width_m=float(rng.uniform(0.6, 1.0)),
                 drop_shoulder_m=0.0, name="builtin-lane-end")
    lanes = _with_connectors(ctx, [road.fwd[0][1], road.fwd[1][0]])
    target = _fwd_lane(ctx, road, 0)
    ego = build_ego_path(ctx.m, lanes, change=LaneChange(tuple(target), lc0, lc1))
    # The platoon (about 1 s headway) with one gap: where the expert merges, seen at t = 0.
    half_gap = float(rng.uniform(12.0, 15.0))
    gap = (centre_mid - v_p * t_mid - half_gap, centre_mid - v_p * t_mid + half_gap)
    drv_p = ctx.driver(speed_factor=v_p / limit, headway_s=1.0, min_gap_m=2.0)
    vehicles = ctx.stream(target, 0.0, min(cut + 200.0, _seq_len(ctx, target) - 5.0),
                          spacing=(3.0 + 0.6 * v_p, 4.0 + 0.8 * v_p), avoid=[gap], v_mps=v_p,
                          driver=drv_p, max_count=40)
    vehicles += _oncoming(ctx, road)
    return Spec(ctx.m, ego, s0, v0, "the ego lane narrows and ends beside a dense platoon; the "
                "ego drops back and merges early into the gap", ego_driver=drv,
                ego_speed_scale=scale, vehicles=vehicles, details={"lane_end_m": round(cut, 2)})


@_register("hard_sharp_turn_too_fast", hard=True)
def hard_sharp_turn_too_fast(rng: np.random.Generator) -> Spec:
    """A sharp bend (13-18 m radius in the ego lane, narrow lanes) on a fast road with traffic
    alongside in the outer lane: at the speed limit the bend is far beyond comfortable lateral
    acceleration and a wide line runs into the neighbour; the expert brakes early and takes
    it slowly."""
    ctx = Ctx(rng)
    limit = _limit(rng, (35, 40))
    w = float(np.round(rng.uniform(3.0, 3.3), 2))
    r_lane = float(rng.uniform(13.0, 18.0))
    sign = float(rng.choice([-1.0, 1.0]))
    # The ego takes the inner lane: lane 1 (kerb side) in a right bend, lane 0 in a left one.
    ego_idx = 1 if sign < 0 else 0
    r_ref = r_lane + 1.5 * w if sign < 0 else r_lane - 0.5 * w
    angle = float(rng.uniform(np.deg2rad(80), np.deg2rad(110)))
    kappa = sign / r_ref
    ref = shapes.from_curvature((0.0, 0.0, 0.0), [170.0, 10.0, r_ref * angle, 10.0, 150.0],
                                [0, 0, kappa, kappa, 0, 0], 0.5)
    road = _road(ctx, ref, 2, int(rng.integers(1, 3)), limit, width=w)
    lanes = _fwd_lane(ctx, road, ego_idx)
    other = _fwd_lane(ctx, road, 1 - ego_idx)
    v0 = 0.9 * limit
    s0 = float(rng.uniform(30.0, 50.0))
    vehicles: list[tuple[float, Vehicle]] = []
    for ds in np.sort(rng.uniform(-35.0, 35.0, int(rng.integers(2, 5)))):
        if vehicles and ds - vehicles[-1][0] < 11.0:
            continue
        size = (float(rng.uniform(4.6, 5.4)), float(rng.uniform(1.9, 2.1)))
        vehicles.append((float(ds), ctx.vehicle(
            other, s0 + float(ds), v0, size=size,
            driver=ctx.driver(lat_accel_mps2=float(rng.uniform(2.0, 2.8)), speed_factor=0.9))))
    veh = [v for _, v in vehicles] + _oncoming(ctx, road)
    return Spec(ctx.m, build_ego_path(ctx.m, lanes, smooth_m=1.0), s0, v0,
                f"a {r_lane:.0f} m radius bend approached at {v0:.0f} m/s",
                ego_driver=replace(CAREFUL, lat_accel_mps2=2.2), vehicles=veh,
                details={"bend_radius_m": round(r_lane, 2)})


@_register("hard_pedestrian_stepping_out", hard=True)
def hard_pedestrian_stepping_out(rng: np.random.Generator) -> Spec:
    """A pedestrian steps out between parked cars, away from any crossing, just in front of
    the moving ego (who saw them coming, slows early and stops for them)."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30))
    n_fwd = int(rng.integers(1, 3))
    road = _road(ctx, maps.straight_ref(360.0), n_fwd, 1, limit, shoulder_m=2.6)
    w = road.lane_width_m
    lanes = _fwd_lane(ctx, road, n_fwd - 1)
    drv, v0 = _cruise(rng, limit, 0.8, 0.92)
    s0 = 25.0
    s_x = s0 + float(rng.uniform(110.0, 140.0))
    kerb = -(n_fwd * w + 2.6)
    fixed = []
    # Parked cars along the kerb, with a gap where the pedestrian appears.
    for s_m in np.arange(s_x - 60.0, s_x + 40.0, 7.0):
        if abs(s_m - s_x) < 4.5 or rng.uniform() < 0.25:
            continue
        size = ctx.car_size()
        xy, h = _road_point(road, float(s_m), kerb + 0.2 + size[1] / 2)
        fixed.append(_parked(ctx, xy, h, size))
    speed = float(rng.uniform(2.2, 3.0))
    start, _ = _road_point(road, s_x, kerb - 1.2)
    mid, _ = _road_point(road, s_x, 0.3)
    end, _ = _road_point(road, s_x, road.lane_width_m + 2.0)
    pause = ((float(np.hypot(*(mid - start))), float(rng.uniform(1.0, 3.0))),) \
        if rng.uniform() < 0.5 else ()
    line = Path(np.vstack([shapes.line(start, mid, 0.5), shapes.line(mid, end, 0.5)[1:]]))
    ego = build_ego_path(ctx.m, lanes)
    # How long the pedestrian needs from stepping off to the ego's side of its lane.
    probe = traffic.pedestrian("probe", Walk(line, 0.0, speed, pauses=pause), NUM_SAMPLES)
    t_in = _corridor_entry_time(ego.path, probe, PACIFICA.half_width_m + 0.3)
    # Step off so that an ego speeding up to the limit after iteration 0 (as a rule-based
    # planner does) would have its front 3-9 m before the walking line when the pedestrian
    # gets there; the slower, careful expert sees it coming and stops in time.
    d_front = float(rng.uniform(0.0, 5.0))
    t_step = max(_time_to_reach(s_x - FRONT_M - d_front - s0, v0, limit) - t_in, T0_S + 0.3)
    walk = Walk(line, t_step, speed, pauses=pause)
    fixed.append(traffic.pedestrian(ctx.token("ped"), walk, NUM_SAMPLES, essential=True))
    vehicles = _oncoming(ctx, road)
    if n_fwd > 1:
        vehicles += ctx.stream(_fwd_lane(ctx, road, 0), 0.0, s0 - 20.0, spacing=(25.0, 40.0),
                               max_count=2)
    return Spec(ctx.m, ego, s0, v0,
                "a pedestrian steps out between parked cars in front of the ego",
                ego_driver=drv, vehicles=vehicles, fixed=fixed,
                details={"pedestrian_speed_mps": round(speed, 2)})


@_register("hard_cross_traffic_running_red", hard=True)
def hard_cross_traffic_running_red(rng: np.random.Generator) -> Spec:
    """The ego crosses on green; a car waiting on red in the cross street suddenly drives
    into the intersection, timed to reach the ego's path when the ego would. The expert, wary
    of the creeping car, stops before the intersection and lets it pass."""
    ctx = Ctx(rng)
    limit = _limit(rng, (25, 30, 35))
    ix = _intersection(ctx, signalised=True, lanes=int(rng.integers(1, 3)), limit=limit,
                       arm_m={a: 150.0 for a in ARMS})
    m = ctx.m
    arm = str(rng.choice(np.asarray(ARMS)))
    out_arm = _out_arm(arm, "STRAIGHT")
    lanes = _movement(ctx, ix, arm, out_arm)
    ego = build_ego_path(m, lanes)
    greens = _greens(rng)
    greens[phase_of(arm, out_arm)] = float(rng.uniform(21.0, 24.0))  # green all along
    ids, status = signal_plan(ix, phases_4way(greens), phase_of(arm, out_arm),
                              float(rng.uniform(-6.0, -2.0)))
    drv, v0 = _cruise(rng, limit, 0.7, 0.92)
    lane_len = _lane_len(ctx, lanes[0])
    d_line = float(rng.uniform(45.0, 65.0)) + v0 * T0_S  # ego front to its stop line at t=0
    s0 = lane_len - FRONT_M - d_line
    # The runner: first in the queue of a crossing approach, from the ego's left or right.
    r_arm = ARMS[(ARMS.index(arm) + int(rng.choice([1, 3]))) % 4]
    r_out = _out_arm(r_arm, "STRAIGHT")
    k_lane = int(rng.integers(0, len(ix.arms[r_arm].incoming)))
    r_lanes = _movement(ctx, ix, r_arm, r_out, k_lane)
    r_len = _lane_len(ctx, r_lanes[0])
    size = ctx.car_size()
    runner_s = r_len - 0.5 - size[0] / 2
    runner_drv = ctx.driver(accel_mps2=float(rng.uniform(3.0, 3.6)), speed_factor=1.0)
    proto = ctx.vehicle(r_lanes, runner_s, 0.0, size=size, prefix="runner", essential=True,
                        driver=runner_drv, ignore_lights=True, ignore_conflicts=True)
    # When does the runner's front reach the ego's path if released at t = 0? Simulate it.
    cross = proto.path.linestring.intersection(m.lanes[lanes[1]].baseline.linestring)
    cross_xy = (np.array(cross.coords[0]) if isinstance(cross, shapely.Point)
                else m.lanes[lanes[1]].baseline.xy[len(m.lanes[lanes[1]].baseline.xy) // 2])
    alone = traffic.simulate([proto], [], (), np.zeros((NUM_SAMPLES, 0), np.int8), NUM_SAMPLES)
    s_cross = float(proto.path.project(cross_xy)) - PACIFICA.half_width_m
    reach = alone.s[:, 0] + size[0] / 2 >= s_cross
    t_run = float(np.argmax(reach)) * 0.1 if reach.any() else 3.0
    t_ego = _time_to_reach(float(ego.path.project(cross_xy)) - s0 - FRONT_M, v0, limit)
    t_go = t_ego - t_run + float(rng.uniform(-0.4, 0.2))
    runner = replace(proto, holds=(Hold(r_len + 0.3, t_go),))
    # The rest of the cross queue waits behind it.
    queue, _ = _queue_ahead(ctx, r_lanes, runner_s - size[0] / 2 - 2.5, int(rng.integers(0, 3)))
    vehicles: list[Vehicle] = [runner, *queue]
    vehicles += _cross_traffic(ctx, ix, [arm, r_arm, _out_arm(arm, "STRAIGHT")],
                               light_ids=ids, light_status=status, per_lane=(0, 3))
    vehicles += _departing(ctx, ix, [out_arm], (0, 2))
    stop_front = lane_len - 0.5
    hold = Hold(stop_front, t_go + t_run + float(rng.uniform(1.5, 2.5)), t_go - 1.5)
    return Spec(m, ego, s0, v0, "a car runs the red light across the ego's path on green",
                ego_driver=drv, ego_holds=(hold,), vehicles=vehicles, light_ids=ids,
                light_status=status, details={"runner": runner.token})
