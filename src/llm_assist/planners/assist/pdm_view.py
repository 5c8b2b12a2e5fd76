"""What the LLM-Assist planners need from PDM-Closed, as small neutral records and a protocol.

The planners never touch PDM internals: a :class:`PDMBackend` plans a step (advancing PDM's
state exactly as PDM-Closed alone would), evaluates other parameter sets at the same step
without advancing, and scores an external trajectory beside PDM's own proposals (UNC). The
adapter to the real ``PDMClosedPlanner`` lives in :mod:`llm_assist.planners.assist.pdm_backend`;
tests can substitute any object with the same methods.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from llm_assist.planners.assist.params import ParValue
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = [
    "METRIC_NAMES",
    "PDMBackend",
    "PDMOutcome",
    "ProposalScores",
    "TrajectoryScore",
]

FloatArray = npt.NDArray[np.float64]

METRIC_NAMES: tuple[str, ...] = ("collision", "drivable", "direction", "progress", "ttc",
                                 "comfort")
"""PDM's sub-scores per proposal, each in [0, 1] (progress: normalised to the best)."""


@dataclass(frozen=True, eq=False)
class ProposalScores:
    """PDM's scores of one evaluation.

    Attributes:
        total: ``(N,)`` total predicted score per proposal.
        metrics: Sub-scores per :data:`METRIC_NAMES` name, each ``(N,)``.
        params: Per proposal, its parameter values by PAR name (one number each).
        best_index: The proposal PDM selects (first maximum).
        emergency_brake: Whether the emergency brake replaced the best proposal.
        brake_reason: Why it fired (None if it did not).
    """

    total: FloatArray
    metrics: Mapping[str, FloatArray]
    params: tuple[Mapping[str, ParValue], ...]
    best_index: int
    emergency_brake: bool = False
    brake_reason: str | None = None

    @property
    def num_proposals(self) -> int:
        """N."""
        return len(self.total)

    @property
    def best_score(self) -> float:
        """Total score of the selected proposal."""
        return float(self.total[self.best_index]) if len(self.total) else 0.0

    @property
    def best_metrics(self) -> dict[str, float]:
        """Sub-scores of the selected proposal."""
        return {k: float(v[self.best_index]) for k, v in self.metrics.items() if len(v)}

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (best score, sub-scores, brake)."""
        return {
            "best_index": int(self.best_index),
            "best_score": round(self.best_score, 6),
            "best_metrics": {k: round(v, 6) for k, v in self.best_metrics.items()},
            "num_proposals": self.num_proposals,
            "emergency_brake": bool(self.emergency_brake),
            "brake_reason": self.brake_reason,
        }


@dataclass(frozen=True, eq=False)
class PDMOutcome:
    """One PDM planning result.

    Attributes:
        trajectory: The output trajectory (rear axle, >= 8 s).
        scores: The proposals' scores.
        args: The PAR-view parameters the proposals were built from.
        raw: The backend's own result object (for its report), or None.
    """

    trajectory: Trajectory
    scores: ProposalScores
    args: Mapping[str, ParValue] = field(default_factory=dict)
    raw: Any = None


@dataclass(frozen=True, eq=False)
class TrajectoryScore:
    """An external trajectory scored as one more proposal beside PDM's.

    Attributes:
        score: Its total predicted score.
        metrics: Its sub-scores.
        pdm_best_score: PDM's best proposal's score in the same (joint) evaluation.
        pdm_scores: All of PDM's proposals' scores in that evaluation ``(N,)``.
    """

    score: float
    metrics: Mapping[str, float]
    pdm_best_score: float
    pdm_scores: FloatArray


@runtime_checkable
class PDMBackend(Protocol):
    """The PDM-Closed operations the LLM-Assist planners use."""

    @property
    def default_args(self) -> Mapping[str, ParValue]:
        """PDM's configured parameters, in the PAR dictionary's names and shapes."""
        ...

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario."""
        ...

    def plan(self, planner_input: PlannerInput) -> PDMOutcome:
        """PDM-Closed's own step with its configured parameters (advances its state)."""
        ...

    def evaluate(self, planner_input: PlannerInput, args: Mapping[str, ParValue]) -> PDMOutcome:
        """Plan the current step with other parameters, without advancing any state.

        ``args`` holds a complete PAR dictionary; ``emergency_brake`` says whether the brake
        check runs. Raises ``ValueError`` if PDM rejects the parameters.
        """
        ...

    def score_trajectory(self, planner_input: PlannerInput,
                         trajectory: Trajectory) -> TrajectoryScore:
        """Score an external trajectory beside the proposals of the current step (UNC)."""
        ...

    def score_trajectories(self, planner_input: PlannerInput,
                           trajectories: Sequence[Trajectory]) -> list[TrajectoryScore]:
        """Score several trajectories in one evaluation beside the proposals (joint choice)."""
        ...

    def report(self) -> dict[str, Any]:
        """PDM's JSON-safe report of the last :meth:`plan`."""
        ...
