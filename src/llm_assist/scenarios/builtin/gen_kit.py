"""Shared pieces of the built-in generators: the type registry and the map / traffic helpers.

``GENERATORS`` maps each type name to its generator (filled when ``builtin.types`` imports the
generator modules); the helpers build roads, intersections and traffic the generators share.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from llm_assist.core.indices import ObjectType
from llm_assist.core.path import Path
from llm_assist.core.vehicle import PACIFICA
from llm_assist.scenarios.builtin import maps, traffic
from llm_assist.scenarios.builtin.compose import (
    NUM_SAMPLES,
    Ctx,
    Spec,
)
from llm_assist.scenarios.builtin.map_builder import MapBuilder
from llm_assist.scenarios.builtin.maps import ARMS, MPH, IntersectionInfo, RoadInfo
from llm_assist.scenarios.builtin.traffic import Vehicle, Walk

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
