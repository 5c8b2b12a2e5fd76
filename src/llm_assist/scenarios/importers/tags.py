"""nuPlan scenario-type tags derived from an imported log.

nuPlan tags log frames with scenario types (``stationary``, ``high_magnitude_speed``,
``starting_left_turn``, ``following_lane_with_lead``, ``near_multiple_vehicles``, ...) and cuts a
scenario around each tagged frame. A ScenarioNet log carries no tags, so they are derived from
what the log shows, with the predicates that define the built-in types
(``scenarios.builtin.situations``: one place per rule), plus ``stationary``. A scenario keeps
every tag that holds in ``metadata["scenario_tags"]``; its ``scenario_type`` is the first of
them in ``TAG_PRIORITY`` (the most specific situation), or ``unknown`` when none holds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from llm_assist.core.indices import EgoIndex
from llm_assist.scenarios.builtin.situations import PREDICATES
from llm_assist.world.scenario import Scenario

STATIONARY_SPEED_MPS = 0.2
"""The ego counts as standing still below this speed."""

STATIONARY_FRACTION = 0.9
"""``stationary``: the ego stands still for at least this fraction of the iterations."""

TAG_PRIORITY = (
    "waiting_for_pedestrian_to_cross",
    "starting_straight_traffic_light_intersection_traversal",
    "starting_left_turn",
    "starting_right_turn",
    "changing_lane",
    "stopping_with_lead",
    "stationary_in_traffic",
    "behind_long_vehicle",
    "following_lane_with_lead",
    "high_lateral_acceleration",
    "traversing_pickup_dropoff",
    "stationary",
    "high_magnitude_speed",
    "low_magnitude_speed",
    "near_multiple_vehicles",
)
"""Tags in the order in which one becomes the scenario type (events before states)."""


def stationary(s: Scenario) -> bool:
    """The ego stands still (< 0.2 m/s) for >= 90 % of the iterations."""
    v = np.abs(s.ego_states[s.num_history:, EgoIndex.VELOCITY_X])
    return bool(np.mean(v < STATIONARY_SPEED_MPS) >= STATIONARY_FRACTION)


TAGGERS: Mapping[str, Callable[[Scenario], bool]] = {
    **{name: PREDICATES[name] for name in TAG_PRIORITY if name in PREDICATES},
    "stationary": stationary,
}
"""The predicate of every derivable tag."""


def scenario_tags(s: Scenario) -> tuple[str, ...]:
    """The tags that hold for a scenario, in ``TAG_PRIORITY`` order."""
    return tuple(name for name in TAG_PRIORITY if name in TAGGERS and TAGGERS[name](s))


def with_log_tags(s: Scenario) -> Scenario:
    """``s`` typed by its derived tags (``metadata["scenario_tags"]`` lists all of them)."""
    tags = scenario_tags(s)
    return replace(s, scenario_type=tags[0] if tags else "unknown",
                   metadata={**s.metadata, "scenario_tags": list(tags)})
