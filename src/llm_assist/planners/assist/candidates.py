"""A candidate trajectory of one triggered step, and the choice among a step's candidates."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from llm_assist.planners.assist.params import ParValue
from llm_assist.planners.assist.pdm_view import PDMOutcome
from llm_assist.planners.assist.reasoning_log import CandidateRecord
from llm_assist.sim.planner import Trajectory

__all__ = ["Candidate", "select"]


@dataclass(frozen=True, eq=False)
class Candidate:
    """A candidate trajectory of one triggered step.

    Attributes:
        index: 0 = PDM's default; then in the order produced.
        source: ``"pdm"``, ``"llm"`` or ``"search"``.
        trajectory: The trajectory, or None when the candidate failed.
        score: Its predicted score, or None when it failed.
        reference_score: PDM's default score in the same evaluation.
        metrics: Sub-scores.
        cleared: Whether it resolves the triggers.
        emergency_brake: Whether the brake fired for it.
        args: PAR parameters, if any.
        waypoints: UNC waypoints (scene frame), if any.
        outcome: The PDM evaluation, if any (its score table feeds back to the LLM).
        query: The query that produced it.
        error: Why it failed.
        own_score: With the joint comparison, the score from its own evaluation (``score``
            is then the joint one).
    """

    index: int
    source: str
    trajectory: Trajectory | None = None
    score: float | None = None
    reference_score: float | None = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    cleared: bool = False
    emergency_brake: bool = False
    args: Mapping[str, ParValue] | None = None
    waypoints: tuple[tuple[float, float], ...] | None = None
    outcome: PDMOutcome | None = None
    query: int | None = None
    error: str | None = None
    own_score: float | None = None

    @property
    def ok(self) -> bool:
        """Whether it produced a scored trajectory."""
        return self.trajectory is not None and self.score is not None

    @property
    def eligible(self) -> bool:
        """Scored and at least as good as PDM's default in the same evaluation."""
        if not self.ok:
            return False
        assert self.score is not None
        ref = self.reference_score
        return ref is None or self.score >= ref - 1e-12

    def record(self) -> CandidateRecord:
        """The log form."""
        args = None if self.args is None else {k: list(v) if isinstance(v, tuple) else v
                                                for k, v in self.args.items()}
        return CandidateRecord(self.index, self.source, self.query, args, self.waypoints,
                               self.score, self.reference_score, dict(self.metrics),
                               self.cleared, self.emergency_brake, self.error, self.own_score)


def select(candidates: Sequence[Candidate]) -> int:
    """Index (into ``candidates``) of the choice: eligible, clearing first, best, earliest."""
    best = 0
    key: tuple[bool, float] | None = None
    for i, c in enumerate(candidates):
        if not c.eligible:
            continue
        assert c.score is not None
        k = (c.cleared, c.score)
        if key is None or k > key:
            best, key = i, k
    return best
