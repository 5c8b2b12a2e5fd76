"""The ``val14`` suite: the 14 Val14 types with human behaviours (``behaviours``) layered on.

Each type starts from the ``easy`` generator's plan (the same map, situation and actors, drawn
from this suite's own RNG stream) and then applies, in this order, the behaviours of its row in
``MIX``: always a human expert and human background traffic, and each optional behaviour with
the probability given there (one Bernoulli draw per scenario). See docs/scenarios.md for the
table and the distributions of every behaviour's parameters.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from types import MappingProxyType

import numpy as np
import shapely

from llm_assist.core.geometry import box_corners
from llm_assist.core.indices import AgentIndex
from llm_assist.scenarios.builtin import types as easy
from llm_assist.scenarios.builtin.calibrated import behaviours as bh
from llm_assist.scenarios.builtin.compose import Spec
from llm_assist.scenarios.builtin.situations import PREDICATES
from llm_assist.world.scenario import Scenario

Behaviour = Callable[[Spec, np.random.Generator], Spec]

OPTIONAL: Mapping[str, Behaviour] = MappingProxyType({
    "permissive": bh.permissive_lights,
    "all_way_stop": bh.all_way_stop,
    "cut_in": bh.cut_in,
    "hard_brake": bh.hard_brake,
    "tailgater": bh.tailgater,
    "jaywalker": bh.jaywalker,
    "cyclist": lambda spec, rng: bh.jaywalker(spec, rng, kind="cyclist"),
})
"""The behaviours a type may add, by name (applied in this order)."""

_LEAD = {"cut_in": 0.4, "hard_brake": 0.5, "tailgater": 0.3, "jaywalker": 0.1}
_JUNCTION = {"permissive": 0.8, "all_way_stop": 0.9, "tailgater": 0.3, "jaywalker": 0.2, "cyclist": 0.1}

MIX_3: Mapping[str, Mapping[str, float]] = MappingProxyType({
    "starting_left_turn": _JUNCTION,
    "starting_right_turn": _JUNCTION,
    "starting_straight_traffic_light_intersection_traversal": _JUNCTION,
    "stationary_in_traffic": {"permissive": 0.8, "tailgater": 0.3, "jaywalker": 0.1},
    "stopping_with_lead": {"permissive": 0.5, "cut_in": 0.3, "tailgater": 0.4},
    "following_lane_with_lead": _LEAD,
    "behind_long_vehicle": {"cut_in": 0.3, "hard_brake": 0.3, "tailgater": 0.3},
    "high_magnitude_speed": {"cut_in": 0.5, "hard_brake": 0.3, "tailgater": 0.3},
    "high_lateral_acceleration": {"tailgater": 0.3},
    "low_magnitude_speed": {"cut_in": 0.4, "hard_brake": 0.5},
    "near_multiple_vehicles": {"cut_in": 0.6, "hard_brake": 0.4, "tailgater": 0.3,
                               "jaywalker": 0.1},
    "changing_lane": {"hard_brake": 0.3, "tailgater": 0.3},
    "traversing_pickup_dropoff": {"jaywalker": 0.5, "tailgater": 0.2},
    "waiting_for_pedestrian_to_cross": {"jaywalker": 0.3, "tailgater": 0.3},
})
"""``val14-3``: per type, probability of each optional behaviour (types not listed in a row
never get it)."""

OPTIONAL_4: Mapping[str, Behaviour] = MappingProxyType({
    "tight_queue": bh.tight_queue,
    "obstruction": bh.obstruction,
    "no_turn_on_red": bh.no_turn_on_red,
})
"""Behaviours added in ``val14-4`` (drawn after those of ``OPTIONAL``)."""

_ADDED_4: Mapping[str, Mapping[str, float]] = {
    "starting_left_turn": {"tight_queue": 0.6},
    "starting_right_turn": {"tight_queue": 0.6},
    "starting_straight_traffic_light_intersection_traversal": {"tight_queue": 0.6},
    "stationary_in_traffic": {"tight_queue": 0.9},
    "stopping_with_lead": {"tight_queue": 0.9, "no_turn_on_red": 0.9},
    "high_lateral_acceleration": {"obstruction": 0.7},
    "high_magnitude_speed": {"obstruction": 0.7},
    "traversing_pickup_dropoff": {"obstruction": 0.7},
    "waiting_for_pedestrian_to_cross": {"obstruction": 0.5},
    "following_lane_with_lead": {"obstruction": 0.3},
    "near_multiple_vehicles": {"obstruction": 0.3},
    "behind_long_vehicle": {"obstruction": 0.3},
    "low_magnitude_speed": {"obstruction": 0.3},
}

MIX: Mapping[str, Mapping[str, float]] = MappingProxyType({
    name: MappingProxyType({**mix, **_ADDED_4.get(name, {})}) for name, mix in MIX_3.items()})
"""The current version's mix (``val14-4``): ``MIX_3`` plus the ``OPTIONAL_4`` behaviours."""


CLEARANCE_M = 0.6
"""The calibrated expert keeps at least this gap to every other box (people accept tight
gaps, not scrapes; log replay's tracker lags the log by up to about a metre at a start)."""


def min_clearance(s: Scenario) -> float:
    """Smallest distance [m] between the expert's box and any observed object box."""
    if s.tracks.num_tracks == 0:
        return float("inf")
    st = s.tracks.states
    boxes = shapely.polygons(box_corners(st[..., :3], st[..., AgentIndex.LENGTH],
                                         st[..., AgentIndex.WIDTH]))
    centre = s.vehicle.rear_axle_to_center(s.ego_states[:, :3])
    ego = shapely.polygons(box_corners(centre, s.vehicle.length_m, s.vehicle.width_m))
    dist = shapely.distance(ego[:, None], boxes)
    return float(np.where(s.tracks.valid, dist, np.inf).min())


def _checked(scenario_type: str) -> Callable[[Scenario], bool]:
    situation = PREDICATES.get(scenario_type)

    def check(s: Scenario) -> bool:
        return (situation is None or situation(s)) and min_clearance(s) >= CLEARANCE_M

    return check


JUNCTION_TYPES = frozenset({"starting_left_turn", "starting_right_turn",
                            "starting_straight_traffic_light_intersection_traversal",
                            "stationary_in_traffic", "stopping_with_lead"})
"""Types at intersections: the expert keeps the type's cornering (see ``human_expert``)."""


def _apply(spec: Spec, rng: np.random.Generator, behaviours: Mapping[str, Behaviour],
           mix: Mapping[str, float], applied: list[str]) -> Spec:
    """One Bernoulli draw per behaviour (all drawn first), then the drawn ones in order."""
    drawn = {name: bool(rng.uniform() < mix.get(name, 0.0)) for name in behaviours}
    for name, behaviour in behaviours.items():
        if drawn[name]:
            before = spec
            spec = behaviour(spec, rng)
            if spec is not before:
                applied.append(name)
    return spec


def calibrate(spec: Spec, rng: np.random.Generator, mix: Mapping[str, float], *,
              corners: bool = True, version: int = 3) -> Spec:
    """Apply the human expert, human traffic and the drawn optional behaviours (``version``
    4 on: then the behaviours of ``OPTIONAL_4``, drawn after the others so that version 3's
    draws stay the same)."""
    spec = bh.human_expert(spec, rng, corners=corners)
    spec = bh.human_traffic(spec, rng)
    applied: list[str] = []
    spec = _apply(spec, rng, OPTIONAL, mix, applied)
    if version >= 4:
        spec = _apply(spec, rng, OPTIONAL_4, mix, applied)
    return replace(spec, details={**spec.details, "behaviours": applied})


def _make(name: str, version: int) -> Callable[[np.random.Generator], Spec]:
    base = easy.GENERATORS[name]
    mix = (MIX_3 if version == 3 else MIX)[name]

    check = _checked(name)

    def generate(rng: np.random.Generator) -> Spec:
        spec = calibrate(base(rng), rng, mix, corners=name not in JUNCTION_TYPES,
                         version=version)
        return replace(spec, check=check)

    generate.__doc__ = base.__doc__
    generate.__name__ = name
    return generate


VERSIONS: tuple[str, ...] = ("val14-3", "val14-4")
"""Generator versions this code reproduces (the last one is the suite's current version)."""

GENERATORS_BY_VERSION: Mapping[str, Mapping[str, Callable[[np.random.Generator], Spec]]] = (
    MappingProxyType({v: MappingProxyType({name: _make(name, int(v.rsplit("-", 1)[1]))
                                           for name in MIX}) for v in VERSIONS}))
"""The generators of every reproducible version, by version and type."""

GENERATORS: Mapping[str, Callable[[np.random.Generator], Spec]] = GENERATORS_BY_VERSION[VERSIONS[-1]]
