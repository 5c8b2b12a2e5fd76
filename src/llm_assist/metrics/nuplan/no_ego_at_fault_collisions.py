"""``no_ego_at_fault_collisions`` (multiplier): at-fault collisions by object class.

Each track collides at most once (its first contact, see :mod:`llm_assist.metrics.collisions`).
Classes, first match wins: ego speed <= 0.05 m/s -> STOPPED_EGO; object static or <= 0.05 m/s
-> STOPPED_TRACK; object centre more than 150 deg off the ego heading (seen from the rear axle)
-> ACTIVE_REAR; ego front bumper (FL-FR) touching the object -> ACTIVE_FRONT; else
ACTIVE_LATERAL. At fault: ACTIVE_FRONT and STOPPED_TRACK always, ACTIVE_LATERAL only while the
ego corners are not in one common or connected lane. Score: 1 without at-fault collisions, else
``s(n_vru, 0) * s(n_vehicle, 0) * s(n_object, 1)`` with ``s(n, m) = max(0, 1 - n / (m + 1))``.
"""

from __future__ import annotations

import numpy as np

from llm_assist.core.indices import ObjectType
from llm_assist.metrics import registry
from llm_assist.metrics.collisions import OBJECT_TYPES, VEHICLE_TYPES, VRU_TYPES
from llm_assist.metrics.context import EvaluationContext
from llm_assist.metrics.result import MetricResult, Statistic, StatisticType

NAME = "no_ego_at_fault_collisions"
GROUPS: tuple[tuple[str, tuple[ObjectType, ...]], ...] = (
    ("VRUs", VRU_TYPES), ("vehicles", VEHICLE_TYPES), ("objects", OBJECT_TYPES))


def collision_score(count: int, tolerated: int) -> float:
    """``max(0, 1 - count / (tolerated + 1))``."""
    return max(0.0, 1.0 - count / (tolerated + 1))


def compute(ctx: EvaluationContext) -> MetricResult:
    """At-fault collision counts, energies per group and the score."""
    at_fault = [c for c in ctx.collisions if c.at_fault]
    count_unit = StatisticType.COUNT.unit
    stats = [
        Statistic(NAME, StatisticType.BOOLEAN.unit, StatisticType.BOOLEAN, len(at_fault) == 0),
        Statistic("number_of_all_at_fault_collisions", count_unit, StatisticType.COUNT,
                  len(at_fault)),
    ]
    energies: dict[str, list[float]] = {}
    for group, types in GROUPS:
        # nuPlan lists energies type by type (in the group's type order), each in time order.
        energies[group] = [c.ego_delta_v_mps for t in types for c in at_fault if c.object_type == t]
        stats.append(Statistic(f"number_of_at_fault_collisions_with_{group}", count_unit,
                               StatisticType.COUNT, len(energies[group])))
    for group, values in energies.items():
        if values:
            stats += [
                Statistic(f"max_collision_energy_with_{group}", "meters_per_second",
                          StatisticType.MAX, max(values)),
                Statistic(f"min_collision_energy_with_{group}", "meters_per_second",
                          StatisticType.MIN, min(values)),
                Statistic(f"mean_collision_energy_with_{group}", "meters_per_second",
                          StatisticType.MEAN, float(np.mean(values))),
            ]
    cfg = ctx.config
    if not at_fault:
        score = 1.0
    else:
        score = (collision_score(len(energies["VRUs"]), cfg.max_collisions_vru)
                 * collision_score(len(energies["vehicles"]), cfg.max_collisions_vehicle)
                 * collision_score(len(energies["objects"]), cfg.max_collisions_object))
    return MetricResult(NAME, "Dynamics", score, "float", tuple(stats))


SPEC = registry.register(NAME, compute, "at-fault collisions (VRU / vehicle / object)")
