"""Parameter search over PDM-Closed: what PAR and the search-assist control share, as a part.

A :class:`ParameterSearch` owns the PDM side of a planner that proposes *parameter sets*: PDM's
own step (candidate 0), the base dictionary that proposals edit, re-planning the same step with
an edited dictionary (without advancing PDM), and holding a call's choice for later steps. It
does not know where parameter sets come from: PAR composes it with the LLM's replies,
search-assist with a :class:`~llm_assist.planners.assist.search.ParameterSchedule`. Both
planners hold one as ``planner.search`` instead of inheriting it.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from llm_assist.planners.assist.candidates import Candidate
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.params import IDM_KEYS, PAPER_DEFAULTS, ParValue
from llm_assist.planners.assist.pdm_view import PDMBackend, PDMOutcome
from llm_assist.planners.assist.trigger import Trigger, TriggerDecision
from llm_assist.sim.planner import PlannerInitialization, PlannerInput
from llm_assist.world.scenario import Scenario

__all__ = [
    "HeldChoice",
    "ParameterSearch",
    "canonical_args",
    "default_pdm_backend",
    "outcome_candidate",
]

_log = logging.getLogger(__name__)


def default_pdm_backend() -> PDMBackend:
    """The adapter around a default-configured ``PDMClosedPlanner``."""
    from llm_assist.planners.assist.pdm_backend import PDMClosedBackend

    return PDMClosedBackend()


def canonical_args(args: Mapping[str, ParValue]) -> tuple[tuple[str, Any], ...]:
    """A comparable form of a PAR dictionary, equal for dictionaries PDM treats alike.

    The centerline (offset 0) and duplicate offsets are implicit in PDM; a 1-element IDM list
    is a float.
    """
    out: list[tuple[str, Any]] = []
    for k in sorted(args):
        v = args[k]
        if k == "lateral_offsets" and isinstance(v, tuple):
            v = tuple(dict.fromkeys(x for x in v if x != 0.0))
        elif k in IDM_KEYS and isinstance(v, tuple) and len(v) == 1:
            v = v[0]
        elif k == "speed_limit_fraction" and isinstance(v, float):
            v = (v,)
        out.append((k, v))
    return tuple(out)


def outcome_candidate(index: int, source: str, outcome: PDMOutcome, decision: TriggerDecision,
                      trigger: Trigger, reference: float | None,
                      query: int | None = None) -> Candidate:
    """A scored candidate from a PDM evaluation."""
    s = outcome.scores
    return Candidate(index, source, outcome.trajectory, s.best_score, reference, s.best_metrics,
                     trigger.clears(decision, outcome), s.emergency_brake,
                     dict(outcome.args), None, outcome, query)


@dataclass(frozen=True, eq=False)
class HeldChoice:
    """A held parameter set re-scored at this step.

    Attributes:
        candidate: Its evaluation at this step (eligible).
        args: The held parameter changes (empty: PDM's own parameters are held).
        step: How many steps it has been held, this one included.
    """

    candidate: Candidate
    args: Mapping[str, ParValue]
    step: int

    def to_dict(self) -> dict[str, Any]:
        """The report form (lists for tuples)."""
        return {"args": {k: list(v) if isinstance(v, tuple) else v for k, v in self.args.items()},
                "step": self.step, "score": self.candidate.score}


class ParameterSearch:
    """PDM's step, parameter-set evaluation and choice holding for one planner.

    Args:
        pdm: The PDM backend (advanced by :meth:`step` only).
        config: The planner's settings (``base_args``, ``llm_controls_brake``, ``persist``).
        trigger: The planner's trigger (decides whether a candidate clears).
        owner: The planner's name, for log messages.
    """

    def __init__(self, pdm: PDMBackend, config: AssistConfig, trigger: Trigger,
                 owner: str) -> None:
        self.pdm = pdm
        self.config = config
        self.trigger = trigger
        self.owner = owner
        self.base: dict[str, ParValue] = {}
        self._held: dict[str, ParValue] | None = None
        self._held_steps = 0

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None) -> None:
        """Start a scenario: PDM, the base dictionary, no hold."""
        self.pdm.initialize(initialization, scenario)
        self.base = self.base_args()
        self._held, self._held_steps = None, 0

    def base_args(self) -> dict[str, ParValue]:
        """The dictionary proposals edit (and the PAR prompt lists as defaults)."""
        pdm_args = dict(self.pdm.default_args)
        args = dict(PAPER_DEFAULTS) if self.config.base_args == "paper" else pdm_args
        if not self.config.llm_controls_brake:
            args["emergency_brake"] = pdm_args.get("emergency_brake", True)
        return args

    def step(self, planner_input: PlannerInput) -> tuple[PDMOutcome, TriggerDecision, Candidate]:
        """PDM's own step (advancing it), the trigger decision and candidate 0."""
        outcome = self.pdm.plan(planner_input)
        decision = self.trigger.decide(planner_input, outcome)
        cand0 = outcome_candidate(0, "pdm", outcome, decision, self.trigger,
                                  outcome.scores.best_score)
        return outcome, decision, cand0

    def evaluate(self, planner_input: PlannerInput, decision: TriggerDecision,
                 values: Mapping[str, ParValue], index: int, query: int | None,
                 source: str, cand0: Candidate) -> Candidate:
        """Merge ``values`` into the base dictionary and let PDM score it (never raises)."""
        args = dict(self.base)
        args.update(values)
        if not self.config.llm_controls_brake:
            args["emergency_brake"] = self.base.get("emergency_brake", True)
        ref = cand0.score
        if cand0.args is not None and canonical_args(args) == canonical_args(cand0.args) \
                and cand0.outcome is not None:
            return outcome_candidate(index, source, cand0.outcome, decision, self.trigger, ref,
                                     query)
        try:
            outcome = self.pdm.evaluate(planner_input, args)
        except ValueError as exc:
            return Candidate(index, source, args=args, query=query, reference_score=ref,
                             error=f"invalid parameters: {exc}")
        except Exception as exc:  # PDM must not take the simulation down through us
            _log.exception("%s: PDM evaluation failed", self.owner)
            return Candidate(index, source, args=args, query=query, reference_score=ref,
                             error=f"PDM evaluation failed: {type(exc).__name__}: {exc}")
        return outcome_candidate(index, source, outcome, decision, self.trigger, ref, query)

    def held(self, planner_input: PlannerInput, decision: TriggerDecision,
             cand0: Candidate) -> HeldChoice | None:
        """The held choice re-scored at this step, or None (no hold, expired, cleared, or now
        worse than PDM's own parameters: the hold is dropped)."""
        if self._held is None:
            return None
        cfg = self.config
        if self._held_steps >= cfg.persist_steps or (cfg.persist == "until_clear"
                                                     and not decision.fired):
            self._held = None
            return None
        self._held_steps += 1
        cand = self.evaluate(planner_input, decision, self._held, 1, None, "held", cand0)
        if not cand.eligible:
            self._held = None
            return None
        return HeldChoice(cand, dict(self._held), self._held_steps)

    def hold(self, chosen: Candidate) -> None:
        """Start holding a call's choice (when the config persists choices). A call that kept
        PDM's parameters holds those, so a stall the search cannot solve is not searched again
        on every step."""
        if self.config.persist == "step":
            return
        self._held = dict(chosen.args) if chosen.source != "pdm" and chosen.args else {}
        self._held_steps = 0
