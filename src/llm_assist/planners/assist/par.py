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
from typing import ClassVar

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.llm.grammars import par_reply_grammar
from llm_assist.llm.types import ChatMessage, OutputConstraint
from llm_assist.planners.assist.base import (
    Asked,
    AssistPlannerBase,
    Candidate,
    QueryOutcome,
    score_rows,
)
from llm_assist.planners.assist.clients import ClientPool
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.param_search import (
    ParameterSearch,
    canonical_args,
    default_pdm_backend,
)
from llm_assist.planners.assist.pdm_view import PDMBackend, PDMOutcome
from llm_assist.planners.assist.prompts import SystemPrompt, par_feedback, par_system_prompt
from llm_assist.planners.assist.reply_grammars import par_paper_grammar
from llm_assist.planners.assist.reply_par import parse_par_reply
from llm_assist.planners.assist.scene_text import format_score_table
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["LLMAssistPAR", "canonical_args"]

_log = logging.getLogger(__name__)


class LLMAssistPAR(AssistPlannerBase):
    """LLM-Assist with the parameterised LLM planner (the paper's LLM-Assist_PAR).

    The parameter sets come from the LLM; evaluating them against PDM and holding the choice
    is the composed :class:`~llm_assist.planners.assist.param_search.ParameterSearch`
    (``self.search``), the same part the search-assist control uses.

    Args:
        client: LLM client or config (None: the embedded local model).
        config: Planner settings (:data:`~llm_assist.planners.assist.config.PRESETS`).
        pdm: PDM backend (None: a default PDM-Closed).
        clients: Where a client built from a config comes from (default: the process's pool).
    """

    name: ClassVar[str] = "llm_assist_par"
    pdm: PDMBackend

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, pdm: PDMBackend | None = None,
                 clients: ClientPool | None = None) -> None:
        super().__init__(client, config, pdm if pdm is not None else default_pdm_backend(),
                         clients)
        self.search = ParameterSearch(self.pdm, self.config, self.trigger, self.name)
        self._system: SystemPrompt | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario; renders the system prompt from the base dictionary."""
        self.search.initialize(initialization, scenario)
        self._start(initialization, scenario)
        cfg = self.config
        builtin = "par_compact" if cfg.scene_format == "compact" else "par"
        self._system = par_system_prompt(
            self.search.base, frame=cfg.scene.frame, include_brake=cfg.llm_controls_brake,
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
        outcome0, decision, cand0 = self.search.step(planner_input)
        self._base_report(outcome0, decision, self.pdm.report())
        held = self.report_held(self.search.held(planner_input, decision, cand0))
        if held is not None:
            return held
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
                cand = self.search.evaluate(planner_input, decision, parsed.values, index, q,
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
        self.search.hold(chosen)
        return chosen.trajectory if chosen.trajectory is not None else outcome0.trajectory

    def scene_text(self, planner_input: PlannerInput, outcome0: PDMOutcome) -> str:
        """The user message of a triggered step in the configured scene format."""
        return self.scene_message(planner_input, outcome0,
                                  score_table=self.config.include_score_table)[0]
