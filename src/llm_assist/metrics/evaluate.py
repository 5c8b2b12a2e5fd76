"""Evaluate one simulation history: every closed-loop metric and the nuPlan scenario score.

The entry point is the pure function :func:`evaluate_history`; its signature is stable (the
simulator CLI calls it for inline evaluation).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from llm_assist.core.jsonio import json_number
from llm_assist.metrics.collisions import Collision
from llm_assist.metrics.config import CLOSED_LOOP, MetricsConfig
from llm_assist.metrics.context import EvaluationContext, EvaluationError
from llm_assist.metrics.nuplan import CLOSED_LOOP_METRICS
from llm_assist.metrics.result import MetricResult
from llm_assist.metrics.route import RouteEntry
from llm_assist.metrics.score import ScoreParts, scenario_score
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario

__all__ = ["EvaluationError", "EvaluationInternals", "ScenarioEvaluation", "evaluate_history"]


@dataclass(frozen=True, slots=True)
class EvaluationInternals:
    """Intermediate values shared between metrics (for inspection and reference tests).

    Attributes:
        ego_driven_route: Per sample, the lanes / connectors under the ego centre.
        in_common_or_connected_route: Per sample, the four corners share a lane or sit in
            connected lanes.
        collisions: Every collision (at fault or not), in time order.
    """

    ego_driven_route: tuple[RouteEntry, ...]
    in_common_or_connected_route: tuple[bool, ...]
    collisions: tuple[Collision, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict in the layout of the devkit reference files."""
        return {
            "ego_driven_route": [list(e) for e in self.ego_driven_route],
            "in_common_or_connected_route": list(self.in_common_or_connected_route),
            "collisions": [
                {"time_us": c.time_us, "track_token": c.track_token,
                 "object_type": c.object_type.name.lower(), "collision_type": c.collision_type.name,
                 "at_fault": c.at_fault, "ego_delta_v": json_number(c.ego_delta_v_mps)}
                for c in self.collisions
            ],
        }


@dataclass(frozen=True, eq=False)
class ScenarioEvaluation:
    """All metric results and the score of one scenario run.

    Attributes:
        scenario_token: The scenario.
        scenario_type: Its type (rows of the per-type table).
        planner_name: The evaluated planner.
        mode: Simulation mode (``"nonreactive"`` / ``"reactive"``).
        score: The nuPlan scenario score in [0, 1].
        parts: Multiplier and weighted parts of the score.
        metrics: Results by metric name, in computation order.
        internals: Shared intermediates.
    """

    scenario_token: str
    scenario_type: str
    planner_name: str
    mode: str
    score: float
    parts: ScoreParts
    metrics: Mapping[str, MetricResult]
    internals: EvaluationInternals

    def metric_score(self, name: str) -> float | None:
        """The score of one metric (None if it has none or was not computed)."""
        res = self.metrics.get(name)
        return None if res is None else res.score

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (the ``closed_loop`` layout of the devkit reference files)."""
        return {
            "scenario_token": self.scenario_token, "scenario_type": self.scenario_type,
            "planner_name": self.planner_name, "mode": self.mode,
            "scenario_score": self.score, "score_parts": self.parts.to_dict(),
            "metrics": {k: v.to_dict() for k, v in self.metrics.items()},
            "internals": self.internals.to_dict(),
        }


def evaluate_history(
    history: SimulationHistory,
    scenario: Scenario,
    config: MetricsConfig = CLOSED_LOOP,
    metrics: Sequence[str] = CLOSED_LOOP_METRICS,
) -> ScenarioEvaluation:
    """Compute nuPlan's closed-loop metrics and scenario score for one run.

    Args:
        history: The run: H samples of ego state (rear axle, ``EgoIndex``), observations and
            timestamps; sample 0 is iteration 0.
        scenario: The scenario it ran (map, logged expert in ``expert_iterations``, vehicle).
        config: Metric parameters (default: nuPlan's closed-loop challenge).
        metrics: Names of the metrics to compute (default: the closed-loop set); metrics they
            depend on are computed too but only the named ones are reported and scored.

    Returns:
        The results of every named metric, the score and the shared intermediates.

    Raises:
        EvaluationError: The history cannot be evaluated (too short, non-finite states,
            timestamps not increasing, another scenario's history).
        KeyError: An unknown metric name.
    """
    ctx = EvaluationContext(history, scenario, config)
    results = {name: ctx.result(name) for name in metrics}
    parts = scenario_score(results, config)
    internals = EvaluationInternals(
        tuple(ctx.ego_driven_route),
        tuple(bool(x) for x in ctx.in_common_lane),
        tuple(ctx.collisions),
    )
    return ScenarioEvaluation(
        scenario_token=scenario.token,
        scenario_type=history.scenario_type or scenario.scenario_type,
        planner_name=history.planner_name,
        mode=history.mode,
        score=parts.score,
        parts=parts,
        metrics=MappingProxyType(results),
        internals=internals,
    )
