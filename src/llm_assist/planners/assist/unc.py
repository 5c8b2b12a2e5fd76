"""LLM-Assist UNC: the LLM proposes the trajectory itself when PDM's proposals score low.

When the trigger fires, the LLM gets the UNC system prompt and the scene text and replies with 4
waypoints (t+2 .. t+8 s, scene frame). They become a smooth 8 s trajectory at 0.1 s
(:func:`~llm_assist.planners.assist.waypoints.waypoints_to_trajectory`), which PDM's scorer
rates as one more proposal beside PDM's own (so progress is normalised jointly). The LLM
trajectory is kept only if it scores at least as well as PDM's best in that joint evaluation;
queries repeat with feedback until one clears the triggers or the budget is spent.
"""

from __future__ import annotations

import logging
from typing import ClassVar

import numpy as np

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.llm.types import ChatMessage, OutputConstraint
from llm_assist.planners.assist.base import AssistPlannerBase, Candidate, QueryOutcome
from llm_assist.planners.assist.clients import ClientPool
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.param_search import default_pdm_backend, outcome_candidate
from llm_assist.planners.assist.pdm_view import PDMBackend, PDMOutcome, ProposalScores
from llm_assist.planners.assist.prompts import SystemPrompt, unc_feedback, unc_system_prompt
from llm_assist.planners.assist.reply_grammars import unc_paper_grammar
from llm_assist.planners.assist.reply_types import UncReply
from llm_assist.planners.assist.reply_unc import parse_unc_reply
from llm_assist.planners.assist.scene_text import SceneFrame
from llm_assist.planners.assist.trigger import TriggerDecision
from llm_assist.planners.assist.waypoints import waypoints_to_trajectory
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["LLMAssistUNC", "fit_reply"]

_log = logging.getLogger(__name__)


def fit_reply(reply: UncReply, frame: SceneFrame, planner_input: PlannerInput,
              config: AssistConfig) -> Trajectory | str:
    """The trajectory of parsed waypoints (or why it is implausible)."""
    wps = frame.to_global(np.asarray(reply.waypoints, dtype=np.float64))
    return waypoints_to_trajectory(planner_input.ego_state, planner_input.now_us, wps,
                                   config.unc.interval_s, config.fit)


class LLMAssistUNC(AssistPlannerBase):
    """LLM-Assist with the unconstrained LLM planner (the paper's LLM-Assist_UNC).

    Args:
        client: LLM client or config (None: the embedded local model).
        config: Planner settings.
        pdm: PDM backend (None: a default PDM-Closed).
        clients: Where a client built from a config comes from (default: the process's pool).
    """

    name: ClassVar[str] = "llm_assist_unc"
    pdm: PDMBackend

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, pdm: PDMBackend | None = None,
                 clients: ClientPool | None = None) -> None:
        super().__init__(client, config, pdm if pdm is not None else default_pdm_backend(),
                         clients)
        self._system: SystemPrompt | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario."""
        self.pdm.initialize(initialization, scenario)
        self._start(initialization, scenario)
        builtin = "unc_compact" if self.config.scene_format == "compact" else "unc"
        self._system = unc_system_prompt(frame=self.config.scene.frame,
                                         template=self.config.prompt_path or builtin)
        self.log.register_prompt(self._system.sha256, self._system.text)

    def constraint(self) -> OutputConstraint | None:
        """The paper-format waypoint grammar (unless grammars are off)."""
        if self.config.grammar == "none":
            return None
        return unc_paper_grammar(self.config.unc.num_waypoints, self.config.max_reason_chars)

    def _score(self, planner_input: PlannerInput, decision: TriggerDecision,
               traj: Trajectory, reply: UncReply, index: int, q: int) -> Candidate:
        try:
            ts = self.pdm.score_trajectory(planner_input, traj)
        except Exception as exc:  # scoring problems are a failed candidate, not a crash
            _log.exception("%s: scoring the LLM trajectory failed", self.name)
            return Candidate(index, "llm", query=q, waypoints=reply.waypoints,
                             error=f"scoring failed: {type(exc).__name__}: {exc}")
        metrics = {k: float(v) for k, v in ts.metrics.items()}
        pseudo = PDMOutcome(traj, ProposalScores(
            np.array([ts.score]), {k: np.array([v]) for k, v in metrics.items()}, ({},), 0))
        return Candidate(index, "llm", traj, float(ts.score), float(ts.pdm_best_score), metrics,
                         self.trigger.clears(decision, pseudo), False, None, reply.waypoints,
                         None, q)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """PDM's trajectory, or the LLM's when triggered and it scores at least as well."""
        outcome0 = self.pdm.plan(planner_input)
        decision = self.trigger.decide(planner_input, outcome0)
        self._base_report(outcome0, decision, self.pdm.report())
        if not decision.fired or self.llm_blocked():
            return outcome0.trajectory
        cfg = self.config
        cand0 = outcome_candidate(0, "pdm", outcome0, decision, self.trigger,
                                  outcome0.scores.best_score)
        text, frame = self.scene_message(planner_input, outcome0)
        assert self._system is not None
        system = self._system
        messages = [ChatMessage.system(system.text), ChatMessage.user(text)]
        pending = [messages[-1]]
        constraint = self.constraint()
        threshold = cfg.trigger.total_below if cfg.trigger.total_below is not None else 1.0

        def propose(q: int, index: int) -> QueryOutcome:
            nonlocal pending
            asked = self._ask_one(messages, planner_input.iteration, q, constraint)
            sent = list(pending)
            if asked.text is None:
                pending = []
                return QueryOutcome(
                    Candidate(index, "llm", query=q, error=asked.error),
                    self._query_record(q, messages, sent, asked, None, index),
                    stop=asked.fatal and cfg.stop_on_backend_error)
            parsed = parse_unc_reply(asked.text, cfg.unc, cfg.parse)
            if not parsed.ok:
                cand = Candidate(index, "llm", query=q, error=f"{parsed.code}: {parsed.message}")
            else:
                fitted = fit_reply(parsed, frame, planner_input, cfg)
                if isinstance(fitted, str):
                    cand = Candidate(index, "llm", query=q, waypoints=parsed.waypoints,
                                     error=fitted)
                else:
                    cand = self._score(planner_input, decision, fitted, parsed, index, q)
            rec = self._query_record(q, messages, sent, asked, parsed.to_dict(), index)
            if cfg.feedback:
                fb = unc_feedback(q + 1, cand.error or "scored", score=cand.score,
                                  default_score=float(cand.reference_score or cand0.score or 0),
                                  threshold=threshold)
                pending = [ChatMessage.assistant(asked.text), ChatMessage.user(fb)]
                messages.extend(pending)
            return QueryOutcome(cand, rec)

        chosen = self._run_loop(planner_input, decision, cand0, propose, system.sha256)
        return chosen.trajectory if chosen.trajectory is not None else outcome0.trajectory
