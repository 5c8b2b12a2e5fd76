"""Built-in generators at intersections: starting turns, the signalised traversal, queues."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import maps, traffic
from llm_assist.scenarios.builtin.compose import (
    T0_S,
    Ctx,
    Spec,
    phase_of,
    phases_4way,
    signal_plan,
)
from llm_assist.scenarios.builtin.expert import build_ego_path
from llm_assist.scenarios.builtin.gen_kit import (
    FRONT_M,
    _cross_traffic,
    _crossing_peds,
    _departing,
    _greens,
    _intersection,
    _lane_len,
    _limit,
    _movement,
    _out_arm,
    _queue_ahead,
    _register,
    _road,
    _stop_rear_s,
)
from llm_assist.scenarios.builtin.maps import ARMS
from llm_assist.scenarios.builtin.traffic import Hold, Vehicle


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
