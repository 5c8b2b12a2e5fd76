"""LLM-Assist PAR: the LLM sets PDM-Closed's parameters when PDM's own proposals score low.

Every step PDM-Closed plans with its configured parameters (so its state evolves exactly as
PDM-Closed alone). When the trigger fires, the LLM gets the PAR system prompt and the scene
text with PDM's predicted-score table, and replies with a python block of parameter changes.
Each reply is parsed safely, merged into the base dictionary, and PDM re-plans the same step
with it (without advancing); its best predicted score is the candidate's score. Up to
``max_queries`` queries, each seeing the earlier attempts and their scores, until a candidate
clears the triggers; the choice follows :func:`~llm_assist.planners.assist.base.select`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any, ClassVar

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.llm.grammars import par_reply_grammar
from llm_assist.llm.types import ChatMessage, OutputConstraint
from llm_assist.planners.assist.base import (
    Asked,
    AssistPlannerBase,
    Candidate,
    QueryOutcome,
    diagnosis,
    score_rows,
)
from llm_assist.planners.assist.compact import describe_compact, format_compact
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.params import IDM_KEYS, PAPER_DEFAULTS, ParValue
from llm_assist.planners.assist.parsing import parse_par_reply
from llm_assist.planners.assist.pdm_view import PDMBackend, PDMOutcome
from llm_assist.planners.assist.prompts import SystemPrompt, par_feedback, par_system_prompt
from llm_assist.planners.assist.reply_grammars import par_paper_grammar
from llm_assist.planners.assist.scene_text import describe_scene, format_scene, format_score_table
from llm_assist.planners.assist.trigger import TriggerDecision
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["LLMAssistPAR", "canonical_args", "default_pdm_backend"]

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
                      planner: AssistPlannerBase, reference: float | None,
                      query: int | None = None) -> Candidate:
    """A scored candidate from a PDM evaluation."""
    s = outcome.scores
    return Candidate(index, source, outcome.trajectory, s.best_score, reference, s.best_metrics,
                     planner.trigger.clears(decision, outcome), s.emergency_brake,
                     dict(outcome.args), None, outcome, query)


class ParameterSearchMixin(AssistPlannerBase):
    """PDM composition and candidate evaluation shared by PAR and the search-assist control."""

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, pdm: PDMBackend | None = None) -> None:
        super().__init__(client, config)
        self.pdm = pdm if pdm is not None else default_pdm_backend()
        self._base_args: dict[str, ParValue] = {}
        self._held: dict[str, ParValue] | None = None
        self._held_steps = 0

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario (PDM, trigger, names, log)."""
        self.pdm.initialize(initialization, scenario)
        self._start(initialization, scenario)
        self._base_args = self.base_args()
        self._held, self._held_steps = None, 0

    def base_args(self) -> dict[str, ParValue]:
        """The dictionary the LLM's edits apply to (and the prompt lists as defaults)."""
        pdm_args = dict(self.pdm.default_args)
        if self.config.base_args == "paper":
            args = dict(PAPER_DEFAULTS)
        else:
            args = pdm_args
        if not self.config.llm_controls_brake:
            args["emergency_brake"] = pdm_args.get("emergency_brake", True)
        return args

    def evaluate_args(self, planner_input: PlannerInput, decision: TriggerDecision,
                      values: Mapping[str, ParValue], index: int, query: int | None,
                      source: str, cand0: Candidate) -> Candidate:
        """Merge ``values`` into the base dictionary and let PDM score it (never raises)."""
        args = dict(self._base_args)
        args.update(values)
        if not self.config.llm_controls_brake:
            args["emergency_brake"] = self._base_args.get("emergency_brake", True)
        ref = cand0.score
        if cand0.args is not None and canonical_args(args) == canonical_args(cand0.args) \
                and cand0.outcome is not None:
            return outcome_candidate(index, source, cand0.outcome, decision, self, ref, query)
        try:
            outcome = self.pdm.evaluate(planner_input, args)
        except ValueError as exc:
            return Candidate(index, source, args=args, query=query, reference_score=ref,
                             error=f"invalid parameters: {exc}")
        except Exception as exc:  # PDM must not take the simulation down through us
            _log.exception("%s: PDM evaluation failed", self.name)
            return Candidate(index, source, args=args, query=query, reference_score=ref,
                             error=f"PDM evaluation failed: {type(exc).__name__}: {exc}")
        return outcome_candidate(index, source, outcome, decision, self, ref, query)

    def held_candidate(self, planner_input: PlannerInput, decision: TriggerDecision,
                       cand0: Candidate) -> Candidate | None:
        """The held PAR choice re-scored at this step, or None (no hold, expired, cleared, or
        now worse than PDM's own parameters: the hold is dropped)."""
        if self._held is None:
            return None
        cfg = self.config
        if self._held_steps >= cfg.persist_steps or (cfg.persist == "until_clear"
                                                     and not decision.fired):
            self._held = None
            return None
        self._held_steps += 1
        cand = self.evaluate_args(planner_input, decision, self._held, 1, None, "held", cand0)
        if not cand.eligible:
            self._held = None
            return None
        self._report["held"] = {"args": {k: list(v) if isinstance(v, tuple) else v
                                         for k, v in self._held.items()},
                                "step": self._held_steps, "score": cand.score}
        if self._held:
            self._report["chosen_source"] = "held"
        return cand

    def hold(self, chosen: Candidate) -> None:
        """Start holding a call's choice (when the config persists choices). A call that kept
        PDM's parameters holds those, so a stall the LLM cannot solve is not asked about on
        every step."""
        if self.config.persist == "step":
            return
        self._held = dict(chosen.args) if chosen.source != "pdm" and chosen.args else {}
        self._held_steps = 0

    def pdm_step(self, planner_input: PlannerInput) -> tuple[PDMOutcome, TriggerDecision,
                                                              Candidate]:
        """PDM's own step, the trigger decision and candidate 0."""
        outcome = self.pdm.plan(planner_input)
        decision = self.trigger.decide(planner_input, outcome)
        self._base_report(outcome, decision, self.pdm.report())
        cand0 = outcome_candidate(0, "pdm", outcome, decision, self, outcome.scores.best_score)
        return outcome, decision, cand0


class LLMAssistPAR(ParameterSearchMixin):
    """LLM-Assist with the parameterised LLM planner (the paper's LLM-Assist_PAR).

    Args:
        client: LLM client or config (None: the embedded local model).
        config: Planner settings (:data:`~llm_assist.planners.assist.config.PRESETS`).
        pdm: PDM backend (None: a default PDM-Closed).
    """

    name: ClassVar[str] = "llm_assist_par"

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, pdm: PDMBackend | None = None) -> None:
        super().__init__(client, config, pdm)
        self._system: SystemPrompt | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario; renders the system prompt from the base dictionary."""
        super().initialize(initialization, scenario)
        cfg = self.config
        builtin = "par_compact" if cfg.scene_format == "compact" else "par"
        self._system = par_system_prompt(
            self._base_args, frame=cfg.scene.frame, include_brake=cfg.llm_controls_brake,
            template=cfg.prompt_path or builtin)
        self.log.register_prompt(self._system.sha256, self._system.text)

    @property
    def system_prompt(self) -> SystemPrompt:
        """The rendered system prompt (after ``initialize``)."""
        if self._system is None:
            raise RuntimeError(f"{self.name}: initialize() was not called")
        return self._system

    def constraint(self) -> OutputConstraint | None:
        """The reply grammar of the configured mode."""
        cfg = self.config
        if cfg.grammar == "none":
            return None
        if cfg.grammar == "reason_first":
            return par_reply_grammar(max_reason_chars=cfg.max_reason_chars)
        return par_paper_grammar(cfg.max_reason_chars, include_brake=cfg.llm_controls_brake)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """PDM's trajectory, or the best LLM-parameterised one when triggered."""
        outcome0, decision, cand0 = self.pdm_step(planner_input)
        held = self.held_candidate(planner_input, decision, cand0)
        if held is not None and held.trajectory is not None:
            return held.trajectory
        if not decision.fired or self.llm_blocked():
            return outcome0.trajectory
        cfg = self.config
        text = self.scene_text(planner_input, outcome0)
        system = self.system_prompt
        messages: list[ChatMessage] = [ChatMessage.system(system.text), ChatMessage.user(text)]
        pending: list[ChatMessage] = [messages[-1]]
        constraint = self.constraint()
        batch: list[Asked] = []
        threshold = cfg.trigger.total_below if cfg.trigger.total_below is not None else 1.0

        def propose(q: int, index: int) -> QueryOutcome:
            nonlocal pending
            if cfg.batch_queries:
                if q == 0:
                    batch.extend(self._ask(messages, planner_input.iteration, 0, constraint,
                                           n=cfg.max_queries))
                asked = batch[q]
            else:
                asked = self._ask_one(messages, planner_input.iteration, q, constraint)
            sent = list(pending)
            if asked.text is None:
                cand = Candidate(index, "llm", query=q, reference_score=cand0.score,
                                 error=asked.error)
                rec = self._query_record(q, messages, sent, asked, None, index)
                pending = []
                return QueryOutcome(cand, rec, stop=asked.fatal and cfg.stop_on_backend_error,
                                    llm_time_s=0.0 if cfg.batch_queries and q else None)
            parsed = parse_par_reply(asked.text, cfg.parse)
            if parsed.ok:
                cand = self.evaluate_args(planner_input, decision, parsed.values, index, q,
                                          "llm", cand0)
            else:
                cand = Candidate(index, "llm", query=q, reference_score=cand0.score,
                                 error=f"{parsed.code}: {parsed.message}")
            rec = self._query_record(q, messages, sent, asked, parsed.to_dict(), index)
            if cfg.feedback and not cfg.batch_queries:
                table = None
                if cand.outcome is not None and cfg.feedback_table:
                    table = format_score_table(score_rows(cand.outcome.scores),
                                               cfg.scene.decimals)
                fb = par_feedback(q + 1, cand.error or "scored", score=cand.score,
                                  default_score=float(cand0.score or 0.0), threshold=threshold,
                                  table=table)
                pending = [ChatMessage.assistant(asked.text), ChatMessage.user(fb)]
                messages.extend(pending)
            return QueryOutcome(cand, rec, llm_time_s=0.0 if cfg.batch_queries and q else None)

        chosen = self._run_loop(planner_input, decision, cand0, propose, system.sha256)
        self.hold(chosen)
        return chosen.trajectory if chosen.trajectory is not None else outcome0.trajectory

    def scene_text(self, planner_input: PlannerInput, outcome0: PDMOutcome) -> str:
        """The user message of a triggered step in the configured scene format."""
        cfg = self.config
        init = self.initialization
        if cfg.scene_format == "compact":
            return format_compact(describe_compact(planner_input, init.map,
                                                   init.route_roadblock_ids, outcome0,
                                                   cfg.compact))
        desc = describe_scene(planner_input, init.map, init.route_roadblock_ids, cfg.scene,
                              self.namer)
        return format_scene(desc, cfg.scene,
                            score_rows(outcome0.scores) if cfg.include_score_table else None,
                            diagnosis(outcome0) if cfg.include_diagnosis else None)
