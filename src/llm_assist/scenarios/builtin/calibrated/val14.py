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

MIX: Mapping[str, Mapping[str, float]] = MappingProxyType({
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
"""Per type: probability of each optional behaviour (types not listed in a row never get it)."""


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


def calibrate(spec: Spec, rng: np.random.Generator, mix: Mapping[str, float], *,
              corners: bool = True) -> Spec:
    """Apply the human expert, human traffic and the drawn optional behaviours."""
    spec = bh.human_expert(spec, rng, corners=corners)
    spec = bh.human_traffic(spec, rng)
    drawn = {name: bool(rng.uniform() < mix.get(name, 0.0)) for name in OPTIONAL}
    applied = []
    for name, behaviour in OPTIONAL.items():
        if drawn[name]:
            before = spec
            spec = behaviour(spec, rng)
            if spec is not before:
                applied.append(name)
    return replace(spec, details={**spec.details, "behaviours": applied})


def _make(name: str) -> Callable[[np.random.Generator], Spec]:
    base = easy.GENERATORS[name]
    mix = MIX[name]

    check = _checked(name)

    def generate(rng: np.random.Generator) -> Spec:
        spec = calibrate(base(rng), rng, mix, corners=name not in JUNCTION_TYPES)
        return replace(spec, check=check)

    generate.__doc__ = base.__doc__
    generate.__name__ = name
    return generate


GENERATORS: dict[str, Callable[[np.random.Generator], Spec]] = {name: _make(name) for name in MIX}
