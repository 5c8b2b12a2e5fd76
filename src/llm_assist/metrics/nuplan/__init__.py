"""nuPlan's closed-loop metrics, one module per metric (each registers itself on import).

``CLOSED_LOOP_METRICS`` is the metric set of nuPlan's ``closed_loop_{nonreactive,reactive}_agents``
challenges in the devkit's order (low-level metrics first). ``ego_acceleration``,
``ego_lat_jerk`` and ``ego_mean_speed`` are registered too (devkit metrics outside that set).
"""

from __future__ import annotations

from llm_assist.metrics.nuplan import (  # noqa: F401  (imported to register)
    drivable_area_compliance,
    driving_direction_compliance,
    ego_acceleration,
    ego_is_comfortable,
    ego_is_making_progress,
    ego_jerk,
    ego_lane_change,
    ego_lat_acceleration,
    ego_lat_jerk,
    ego_lon_acceleration,
    ego_lon_jerk,
    ego_mean_speed,
    ego_progress_along_expert_route,
    ego_yaw_acceleration,
    ego_yaw_rate,
    no_ego_at_fault_collisions,
    speed_limit_compliance,
    time_to_collision_within_bound,
)

CLOSED_LOOP_METRICS: tuple[str, ...] = (
    "ego_lane_change",
    "ego_jerk",
    "ego_lat_acceleration",
    "ego_lon_acceleration",
    "ego_lon_jerk",
    "ego_yaw_acceleration",
    "ego_yaw_rate",
    "ego_progress_along_expert_route",
    "drivable_area_compliance",
    "no_ego_at_fault_collisions",
    "time_to_collision_within_bound",
    "speed_limit_compliance",
    "ego_is_comfortable",
    "ego_is_making_progress",
    "driving_direction_compliance",
)
"""nuPlan's closed-loop metric set, in the devkit's computation order."""
