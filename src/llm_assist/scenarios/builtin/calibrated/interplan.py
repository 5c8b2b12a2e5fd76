"""The ``interplan`` suite: interPlan-style long-tail families (procedural, deterministic per seed).

interPlan (Hallgarten et al.) edits nuPlan scenarios: traffic density variants (conservative,
assertive or mixed agents), a navigation goal in the neighbouring lane, stopped vehicles and
buses, construction zones with cones, jaywalkers. Each family here builds the same situation
from a built-in plan (the hard set's where one exists) plus the human behaviours of
``behaviours``, and records in ``metadata["interplan"]`` what its extra metric checks
(``metrics.interplan``): a point the ego must pass (``pass_xy``) or the lanes it must end in
(``goal_lanes``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from llm_assist.core.indices import AgentIndex, ObjectType
from llm_assist.scenarios.builtin import traffic
from llm_assist.scenarios.builtin import types as easy
from llm_assist.scenarios.builtin.calibrated import behaviours as bh
from llm_assist.scenarios.builtin.compose import Spec
from llm_assist.scenarios.builtin.situations import PREDICATES

Generator = Callable[[np.random.Generator], Spec]
GENERATORS: dict[str, Generator] = {}

DENSITY_VARIANTS = ("conservative", "assertive", "mixed")

TRIANGLE_M = 0.45
"""Side of the warning triangle set out before a stopped vehicle [m]."""
TRIANGLE_GAP_M = 0.8
"""Its gap to the vehicle's front [m]: under nuPlan's 1 m IDM jam distance, so a reactive
agent spawned from the stopped vehicle does not move off."""


def _register(name: str) -> Callable[[Generator], Generator]:
    def deco(fn: Generator) -> Generator:
        GENERATORS[name] = fn
        return fn

    return deco


def _humanise(spec: Spec, rng: np.random.Generator) -> Spec:
    return bh.human_traffic(bh.human_expert(spec, rng), rng)


def _farthest(spec: Spec, objects: list[traffic.FixedObject]) -> list[float]:
    """The object point farthest along the expert's path (what the ego must get past)."""
    pts = np.concatenate([o.states[o.valid][:, :2] for o in objects])
    s = spec.ego.path.project(pts)
    return [round(float(v), 3) for v in pts[int(np.argmax(s))]]


def _tagged(spec: Spec, base: str, family: str, **extra: object) -> Spec:
    return replace(spec, check=PREDICATES.get(base),
                   details={**spec.details, "interplan": {"family": family, **extra}})


@_register("construction_zone")
def interplan_construction_zone(rng: np.random.Generator) -> Spec:
    """A construction zone: cones and a sign intrude past the middle of the ego lane; passing
    needs a large lateral offset into the neighbour lane (metric: passed the zone)."""
    spec = _humanise(easy.GENERATORS["hard_cones_intruding_lane"](rng), rng)
    cones = [f for f in spec.fixed if f.obj_type == ObjectType.TRAFFIC_CONE]
    return _tagged(spec, "hard_cones_intruding_lane", "construction_zone",
                   metric="passed_construction_zone", pass_xy=_farthest(spec, cones))


@_register("stopped_vehicle")
def interplan_stopped_vehicle(rng: np.random.Generator) -> Spec:
    """A stopped car (60 %) or bus (40 %, 10-13 m) blocks the ego lane; the expert passes in the
    free neighbour lane (metric: passed the stopped vehicle)."""
    spec = easy.GENERATORS["hard_stopped_vehicle_blocking_lane"](rng)
    blocker = next(f for f in spec.fixed if f.essential)
    kind = "car"
    if rng.uniform() < 0.4:
        kind = "bus"
        st = blocker.states.copy()
        old = float(st[0, AgentIndex.LENGTH])
        new = float(rng.uniform(10.0, 13.0))
        heading = st[:, AgentIndex.HEADING]
        shift = (new - old) / 2  # keep the rear where it was: the bus reaches further ahead
        st[:, AgentIndex.X] += shift * np.cos(heading)
        st[:, AgentIndex.Y] += shift * np.sin(heading)
        st[:, AgentIndex.LENGTH] = new
        st[:, AgentIndex.WIDTH] = float(rng.uniform(2.5, 2.6))
        bus = replace(blocker, states=st)
        spec = replace(spec, fixed=[bus if f is blocker else f for f in spec.fixed])
        blocker = bus
    spec = _humanise(spec, rng)
    front = blocker.states[0]
    h = float(front[AgentIndex.HEADING])
    half = float(front[AgentIndex.LENGTH]) / 2
    tip = [round(float(front[AgentIndex.X] + half * np.cos(h)), 3),
           round(float(front[AgentIndex.Y] + half * np.sin(h)), 3)]
    # A warning triangle just ahead of it: a broken-down vehicle stays put in the reactive
    # challenge too (nuPlan's IDM agents keep their jam gap to a static object in their lane
    # instead of driving the stopped vehicle away).
    d = TRIANGLE_GAP_M + TRIANGLE_M / 2
    pose = (tip[0] + d * np.cos(h), tip[1] + d * np.sin(h), h)
    triangle = traffic.static_object("triangle_000", ObjectType.TRAFFIC_CONE, pose,
                                     TRIANGLE_M, TRIANGLE_M, len(blocker.states))
    spec = replace(spec, fixed=[*spec.fixed, triangle])
    return _tagged(spec, "hard_stopped_vehicle_blocking_lane", "stopped_vehicle",
                   metric="passed_stopped_vehicle", pass_xy=tip, blocker=kind)


@_register("jaywalker")
def interplan_jaywalker(rng: np.random.Generator) -> Spec:
    """A jaywalker walks between two points across the road, out from between parked cars,
    in front of the ego (metric: passed the pedestrian's crossing line)."""
    spec = _humanise(easy.GENERATORS["hard_pedestrian_stepping_out"](rng), rng)
    ped = next(f for f in spec.fixed if f.essential and f.obj_type == ObjectType.PEDESTRIAN)
    return _tagged(spec, "hard_pedestrian_stepping_out", "jaywalker",
                   metric="passed_pedestrian", pass_xy=_farthest(spec, [ped]))


@_register("goal_neighbour_lane")
def interplan_goal_neighbour_lane(rng: np.random.Generator) -> Spec:
    """The goal lies in the neighbouring lane: the ego lane ends beside a dense platoon and the
    ego must merge into it (metric: ended in the goal lane)."""
    spec = _humanise(easy.GENERATORS["hard_lane_end_early_merge"](rng), rng)
    m = spec.map
    last = spec.ego.lanes[-1]
    goal = [lane for lane in spec.ego.lanes
            if m.lanes[lane].roadblock_id == m.lanes[last].roadblock_id
            or lane in _downstream(spec)]
    return _tagged(spec, "hard_lane_end_early_merge", "goal_neighbour_lane",
                   metric="reached_goal_lane", goal_lanes=sorted(set(goal)))


def _downstream(spec: Spec) -> set[str]:
    """Lanes of the expert after its lane change: those of the continuing (target) lane."""
    m = spec.map
    seen: dict[str, str] = {}
    out: set[str] = set()
    for lane in spec.ego.lanes:
        rb = m.lanes[lane].roadblock_id
        if rb in seen or out:  # the second lane of a roadblock: the change target, and all after it
            out.add(lane)
        seen[rb] = lane
    return out


@_register("dense_traffic")
def interplan_dense_traffic(rng: np.random.Generator) -> Spec:
    """Dense multi-lane traffic whose drivers are all conservative (0.6-0.8 x the limit, 2-3 s
    headway), all assertive (1.05-1.2 x, 0.6-0.9 s, with cut-ins) or mixed (each one drawn),
    one variant per seed (metric: none beyond the nuPlan score; the variant is recorded)."""
    variant = str(rng.choice(np.asarray(DENSITY_VARIANTS)))
    spec = bh.human_expert(easy.GENERATORS["near_multiple_vehicles"](rng), rng)
    out = []
    for v in spec.vehicles:
        style = variant if variant != "mixed" else str(rng.choice(["conservative", "assertive"]))
        if style == "conservative":
            k, hw = float(rng.uniform(0.6, 0.8)), float(rng.uniform(2.0, 3.0))
        else:
            k, hw = float(rng.uniform(1.05, 1.2)), float(rng.uniform(0.6, 0.9))
        drv = replace(v.driver, speed_factor=v.driver.speed_factor * k, headway_s=hw)
        out.append(replace(v, driver=drv, v_mps=v.v_mps * k))
    spec = replace(spec, vehicles=out)
    if variant != "conservative":
        for _ in range(int(rng.integers(1, 3))):
            spec = bh.cut_in(spec, rng)
    return _tagged(spec, "near_multiple_vehicles", "dense_traffic", variant=variant)

