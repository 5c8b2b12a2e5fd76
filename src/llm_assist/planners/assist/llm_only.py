"""The LLM as the planner (the paper's "GPT-3" baseline): the UNC prompt on every step, no PDM.

Each step the LLM gets the UNC system prompt and the scene text and returns 4 waypoints; the
fitted 8 s trajectory is the plan. With ``max_queries > 1`` an unusable reply is followed by
another query with the error fed back. When no reply is usable, the planner falls back to a
constant-velocity straight line along the current heading (the paper does not say what its
baseline did; the reason is logged).
"""

from __future__ import annotations

from typing import ClassVar

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.llm.types import ChatMessage, OutputConstraint
from llm_assist.planners.assist.base import AssistPlannerBase, Candidate, QueryOutcome
from llm_assist.planners.assist.clients import ClientPool
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.prompts import SystemPrompt, unc_system_prompt
from llm_assist.planners.assist.reply_grammars import unc_paper_grammar
from llm_assist.planners.assist.reply_unc import parse_unc_reply
from llm_assist.planners.assist.scene_text import describe_scene, format_scene
from llm_assist.planners.assist.trigger import Trigger, TriggerConfig
from llm_assist.planners.assist.unc import fit_reply
from llm_assist.planners.assist.waypoints import constant_velocity_trajectory
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["LLMOnlyPlanner"]


class LLMOnlyPlanner(AssistPlannerBase):
    """Waypoints from the LLM at every step; no rule-based planner.

    Args:
        client: LLM client or config (None: the embedded local model).
        config: Planner settings (the trigger is replaced by "always"; default 1 query/step).
        clients: Where a client built from a config comes from (default: the process's pool).
    """

    name: ClassVar[str] = "llm_only"

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, clients: ClientPool | None = None) -> None:
        super().__init__(client, config or AssistConfig(max_queries=1), None, clients)
        self.trigger = Trigger(TriggerConfig(total_below=None, collision_below=None,
                                             drivable_below=None, ttc_below=None,
                                             comfort_below=None, always=True))
        self._system: SystemPrompt | None = None

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario."""
        self._start(initialization, scenario)
        self._system = unc_system_prompt(frame=self.config.scene.frame,
                                         template=self.config.prompt_path or "unc")
        self.log.register_prompt(self._system.sha256, self._system.text)

    def constraint(self) -> OutputConstraint | None:
        """The paper-format waypoint grammar (unless grammars are off)."""
        if self.config.grammar == "none":
            return None
        return unc_paper_grammar(self.config.unc.num_waypoints, self.config.max_reason_chars)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """The LLM's trajectory, or constant velocity when no reply is usable."""
        decision = self.trigger.decide(planner_input, None)
        self._base_report(None, decision, None)
        cfg = self.config
        fallback = constant_velocity_trajectory(planner_input.ego_state, planner_input.now_us,
                                                cfg.fit.horizon_s)
        cand0 = Candidate(0, "fallback", fallback, 0.0, None, {}, False, False,
                          error="constant-velocity fallback")
        if self.llm_blocked():
            return fallback
        desc = describe_scene(planner_input, self.initialization.map,
                              self.initialization.route_roadblock_ids, cfg.scene, self.namer)
        assert self._system is not None
        system = self._system
        messages = [ChatMessage.system(system.text),
                    ChatMessage.user(format_scene(desc, cfg.scene))]
        pending = [messages[-1]]
        constraint = self.constraint()

        def propose(q: int, index: int) -> QueryOutcome:
            nonlocal pending
            asked = self._ask_one(messages, planner_input.iteration, q, constraint)
            sent = list(pending)
            if asked.text is None:
                pending = []
                return QueryOutcome(Candidate(index, "llm", query=q, error=asked.error),
                                    self._query_record(q, messages, sent, asked, None, index),
                                    stop=asked.fatal and cfg.stop_on_backend_error)
            parsed = parse_unc_reply(asked.text, cfg.unc, cfg.parse)
            error: str | None
            if parsed.ok:
                fitted = fit_reply(parsed, desc.frame, planner_input, cfg)
                if isinstance(fitted, str):
                    error = fitted
                    cand = Candidate(index, "llm", query=q, waypoints=parsed.waypoints,
                                     error=error)
                else:
                    error = None
                    cand = Candidate(index, "llm", fitted, 1.0, None, {}, True, False, None,
                                     parsed.waypoints, None, q)
            else:
                error = f"{parsed.code}: {parsed.message}"
                cand = Candidate(index, "llm", query=q, error=error)
            rec = self._query_record(q, messages, sent, asked, parsed.to_dict(), index)
            if error and cfg.feedback:
                pending = [ChatMessage.assistant(asked.text),
                           ChatMessage.user(f"That reply could not be used: {error}. Reply "
                                            "again in the required format.")]
                messages.extend(pending)
            return QueryOutcome(cand, rec)

        chosen = self._run_loop(planner_input, decision, cand0, propose, system.sha256)
        return chosen.trajectory if chosen.trajectory is not None else fallback
