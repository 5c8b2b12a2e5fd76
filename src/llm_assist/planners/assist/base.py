"""Shared machinery of the LLM-Assist planners: client handling, the query loop, the choice.

The loop of a triggered step (paper, Sec. 3 and supplement): candidate 0 is PDM-Closed's own
result; each query asks the LLM (or the search schedule) for a new candidate, which PDM's
scorer rates; the loop ends as soon as a candidate *clears* the triggers (no threshold fires on
it) or the query budget is spent. The choice then takes, among the candidates scoring at least
as well as PDM's default in the same evaluation, a clearing one first, then the highest score,
then the earliest. So the chosen trajectory never scores below PDM's under PDM's scorer, and
with no usable candidate PDM's result stands.

Failure is normal: a timeout, refusal, empty or truncated reply, parse error, out-of-range or
rejected parameter set makes that query a failed candidate with its reason logged; nothing the
LLM does can raise out of ``compute_planner_trajectory``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from llm_assist.core.indices import EgoIndex
from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.llm.errors import (
    LLMConstraintUnsupportedError,
    LLMError,
    LLMReplyError,
    LLMTruncatedError,
)
from llm_assist.llm.types import ChatMessage, Completion, OutputConstraint, SamplingParams
from llm_assist.planners.assist.breaker import CircuitBreaker
from llm_assist.planners.assist.candidates import Candidate, select
from llm_assist.planners.assist.clients import SHARED_CLIENTS, ClientPool, clear_client_cache
from llm_assist.planners.assist.compact import describe_compact, format_compact
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.param_search import HeldChoice
from llm_assist.planners.assist.pdm_view import PDMBackend, PDMOutcome, ProposalScores
from llm_assist.planners.assist.prompts import prompt_hash
from llm_assist.planners.assist.reasoning_log import (
    CallRecord,
    QueryRecord,
    ReasoningLog,
)
from llm_assist.planners.assist.scene_text import (
    EntityNamer,
    ProposalRow,
    SceneFrame,
    describe_scene,
    format_scene,
)
from llm_assist.planners.assist.trigger import Trigger, TriggerDecision
from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["AssistPlannerBase", "Candidate", "clear_client_cache", "derive_seed", "select"]

_log = logging.getLogger(__name__)


def derive_seed(base: int, iteration: int, query: int) -> int:
    """A reproducible per-(step, query) seed in [0, 2**31)."""
    h = hashlib.sha256(f"{base}:{iteration}:{query}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


@dataclass
class QueryOutcome:
    """What one query step produced (internal to the loop)."""

    candidate: Candidate | None = None
    query: QueryRecord | None = None
    stop: bool = False
    llm_time_s: float | None = None  # None: the query's latency (0 for a shared batch request)


@dataclass
class Asked:
    """One reply of a request, or why there is none (``fatal``: stop querying this step).

    ``wall_s`` is the request's wall time, recorded for failed requests too (a timeout costs
    its full timeout).
    """

    text: str | None
    completion: Completion | None
    error: str | None
    fatal: bool
    constrained: bool
    wall_s: float = 0.0


def score_rows(scores: ProposalScores) -> list[ProposalRow]:
    """Predicted-score table rows of a PDM evaluation."""
    return [ProposalRow(float(scores.total[i]), scores.params[i])
            for i in range(scores.num_proposals) if i < len(scores.params)]


def diagnosis(outcome: PDMOutcome) -> str:
    """One line naming the failing sub-scores of PDM's best proposal."""
    m = outcome.scores.best_metrics
    bad = [f"{k}={v:.2f}" for k, v in m.items() if v < 1.0]
    text = (f"best proposal {outcome.scores.best_index} scores "
            f"{outcome.scores.best_score:.2f}")
    text += ("; low sub-scores: " + ", ".join(bad)) if bad else "; no sub-score below 1"
    if outcome.scores.emergency_brake:
        text += "; the emergency brake fired"
    return text


class AssistPlannerBase(Planner):
    """Common base of PAR, UNC, LLM-only and search-assist.

    Args:
        client: An LLM client, an :class:`LLMConfig` to build one from ``clients``, or None
            for the default config (the embedded local model).
        config: Planner settings.
        pdm: The PDM backend the candidates are scored with (None: the planner has no PDM).
        clients: Where clients built from configs come from (default: the process's pool,
            so a local model loads once, not per scenario).
    """

    name = "llm_assist_base"

    def __init__(self, client: LLMClient | LLMConfig | None = None,
                 config: AssistConfig | None = None, pdm: PDMBackend | None = None,
                 clients: ClientPool | None = None) -> None:
        super().__init__()
        self.config = config or AssistConfig()
        self.pdm = pdm
        self.clients = clients if clients is not None else SHARED_CLIENTS
        self._client_spec = client
        self._client: LLMClient | None = client if not isinstance(client, LLMConfig | None) \
            else None
        self._client_error: str | None = None
        self._grammar_supported = True
        self.trigger = Trigger(self.config.trigger, self.config.compact)
        self.namer = EntityNamer()
        self.log = ReasoningLog(self.config.log_dir)
        self._init: PlannerInitialization | None = None
        self._report: dict[str, Any] = {}
        self._scenario_key: str | None = None
        self._scenario_count = 0
        self.breaker = CircuitBreaker(self.config.breaker_failures,
                                      self.config.breaker_cooldown_steps, self.name)
        self.stats = {"steps": 0, "calls": 0, "queries": 0, "llm_time_s": 0.0,
                      "failed_queries": 0, "chosen_llm": 0, "breaker_skips": 0}

    # ------------------------------------------------------------------------ lifecycle
    def set_scenario_key(self, key: str) -> None:
        """Name the next scenario's reasoning log (the runner may call this before initialize)."""
        self._scenario_key = key

    def _start(self, initialization: PlannerInitialization, scenario: Scenario | None) -> None:
        self._init = initialization
        self.trigger.initialize(initialization)
        self.namer.reset()
        self._scenario_count += 1
        key = self._scenario_key or (scenario.token if scenario is not None else None)
        if key is None:
            digest = hashlib.sha256(
                ("|".join(initialization.route_roadblock_ids)
                 + repr(tuple(round(float(v), 3) for v in initialization.mission_goal))).encode()
            ).hexdigest()[:10]
            key = f"{self.name}-{self._scenario_count:04d}-{digest}"
        self._scenario_key = None
        self.log.start(key)
        self._report = {}
        self.stats = dict.fromkeys(self.stats, 0)
        self.stats["llm_time_s"] = 0.0

    @property
    def initialization(self) -> PlannerInitialization:
        """The current scenario's initialization (after ``initialize``)."""
        if self._init is None:
            raise RuntimeError(f"{self.name}: initialize() was not called")
        return self._init

    def report(self) -> dict[str, Any]:
        """JSON-safe details of the last step (``llm_call`` holds the reasoning record)."""
        return self._report

    # ------------------------------------------------------------------------ LLM access
    @property
    def client(self) -> LLMClient | None:
        """The LLM client, built on first use; None (with the reason logged) if unavailable."""
        if self._client is None and self._client_error is None:
            spec = self._client_spec if isinstance(self._client_spec, LLMConfig) else LLMConfig()
            try:
                self._client = self.clients.get(spec)
            except Exception as exc:  # a missing backend must not stop the simulation
                self._client_error = f"{type(exc).__name__}: {exc}"
                _log.warning("%s: LLM backend unavailable, PDM-Closed drives alone: %s",
                             self.name, self._client_error)
        return self._client

    def _sampling(self, iteration: int, query: int,
                  constraint: OutputConstraint | None) -> SamplingParams:
        cfg = self.config
        max_tokens = cfg.max_tokens
        if constraint is not None and constraint.max_output_bytes:
            max_tokens = max(max_tokens, constraint.max_output_bytes)
        return SamplingParams(temperature=cfg.temperature, top_p=cfg.top_p,
                              seed=derive_seed(cfg.seed, iteration, query),
                              max_tokens=max_tokens, timeout_s=cfg.timeout_s)

    def _ask(self, messages: Sequence[ChatMessage], iteration: int, query: int,
             constraint: OutputConstraint | None, n: int = 1) -> list[Asked]:
        """Send one request; every failure becomes an ``Asked`` with an error, never raises."""
        client = self.client
        if client is None:
            return [Asked(None, None, f"backend unavailable: {self._client_error}", True,
                          False) for _ in range(n)]
        if not self._grammar_supported:
            constraint = None
        t0 = time.perf_counter()
        out = self._request(client, messages, iteration, query, constraint, n)
        wall = time.perf_counter() - t0
        for a in out:
            a.wall_s = wall
        self.breaker.record(any(a.fatal for a in out))
        return out

    def report_held(self, held: HeldChoice | None) -> Trajectory | None:
        """Report a held choice of an earlier call; its trajectory, or None without one."""
        if held is None:
            return None
        self._report["held"] = held.to_dict()
        if held.args:
            self._report["chosen_source"] = "held"
        return held.candidate.trajectory

    def scene_message(self, planner_input: PlannerInput, outcome0: PDMOutcome, *,
                      score_table: bool = False) -> tuple[str, SceneFrame]:
        """The user message of a triggered step in the configured scene format, and its frame.

        The compact scene is in the ego frame (x forward, y left, origin at the rear axle);
        the paper's scene in ``config.scene.frame``. ``score_table`` adds PDM's proposal
        scores to the paper's scene (PAR, when ``include_score_table``).
        """
        cfg = self.config
        init = self.initialization
        if cfg.scene_format == "compact":
            ego = planner_input.ego_state
            text = format_compact(describe_compact(planner_input, init.map,
                                                   init.route_roadblock_ids, outcome0,
                                                   cfg.compact))
            origin = (float(ego[EgoIndex.X]), float(ego[EgoIndex.Y]),
                      float(ego[EgoIndex.HEADING]))
            return text, SceneFrame(origin, "ego_aligned")
        desc = describe_scene(planner_input, init.map, init.route_roadblock_ids, cfg.scene,
                              self.namer)
        text = format_scene(desc, cfg.scene, score_rows(outcome0.scores) if score_table else None,
                            diagnosis(outcome0) if cfg.include_diagnosis else None)
        return text, desc.frame

    def llm_blocked(self) -> bool:
        """Whether the circuit breaker is open: this triggered step drives on PDM alone."""
        if self.breaker.allows():
            return False
        self.stats["breaker_skips"] += 1
        self._report["llm_skipped"] = "circuit breaker open"
        return True

    def _request(self, client: LLMClient, messages: Sequence[ChatMessage], iteration: int,
                 query: int, constraint: OutputConstraint | None, n: int) -> list[Asked]:
        for _ in range(2):  # the second pass only after an unsupported constraint
            params = self._sampling(iteration, query, constraint)
            try:
                comps = client.complete(messages, params, constraint, n)
                return [Asked(c.text, c, None, False, constraint is not None) for c in comps]
            except LLMConstraintUnsupportedError:
                self._grammar_supported = False
                constraint = None
                continue
            except LLMTruncatedError as exc:
                # Parse what arrived: a block closed before the cut-off still counts.
                out = [Asked(c.text, c, None, False, constraint is not None)
                       for c in exc.completions]
                return out + [Asked(None, None, "truncated", False, False)
                              for _ in range(n - len(out))]
            except LLMReplyError as exc:
                return [Asked(None, None, f"{type(exc).__name__}: {exc}", False,
                              constraint is not None) for _ in range(n)]
            except LLMError as exc:
                return [Asked(None, None, f"{type(exc).__name__}: {exc}", True,
                              constraint is not None) for _ in range(n)]
            except Exception as exc:  # a backend bug must not stop the simulation either
                _log.exception("%s: LLM client raised unexpectedly", self.name)
                return [Asked(None, None, f"{type(exc).__name__}: {exc}", True, False)
                        for _ in range(n)]
        return [Asked(None, None, "no attempt made", True, False) for _ in range(n)]

    def _ask_one(self, messages: Sequence[ChatMessage], iteration: int, query: int,
                 constraint: OutputConstraint | None) -> Asked:
        """:meth:`_ask` for a single completion."""
        return self._ask(messages, iteration, query, constraint, 1)[0]

    @staticmethod
    def _query_record(index: int, messages: Sequence[ChatMessage], new: Sequence[ChatMessage],
                      asked: Asked, parse: Mapping[str, Any] | None,
                      candidate: int | None) -> QueryRecord:
        full = "\n".join(f"{m.role}:{m.content}" for m in messages)
        c = asked.completion
        return QueryRecord(
            index=index, prompt_hash=prompt_hash(full),
            prompt=tuple(m.to_dict() for m in new), reply=asked.text,
            finish_reason=None if c is None else c.finish_reason,
            latency_s=asked.wall_s if c is None else c.latency_s,
            prompt_tokens=0 if c is None else c.prompt_tokens,
            completion_tokens=0 if c is None else c.completion_tokens,
            model_id="" if c is None else c.model_id, cached=False if c is None else c.cached,
            parse=parse, backend_error=asked.error, candidate=candidate,
            constrained=asked.constrained,
        )

    # ------------------------------------------------------------------------ the loop
    def _run_loop(self, planner_input: PlannerInput, decision: TriggerDecision,
                  cand0: Candidate, propose: Callable[[int, int], QueryOutcome],
                  system_hash: str) -> Candidate:
        """Query until a candidate clears or the budget is spent; choose; log; report."""
        candidates = [cand0]
        queries: list[QueryRecord] = []
        stop_reason = "budget"
        t0 = time.perf_counter()
        llm_time = 0.0
        for q in range(self.config.max_queries):
            out = propose(q, len(candidates))
            if out.query is not None:
                queries.append(out.query)
                llm_time += out.query.latency_s if out.llm_time_s is None else out.llm_time_s
            if out.candidate is not None:
                candidates.append(out.candidate)
                if not out.candidate.ok:
                    self.stats["failed_queries"] += 1
                elif out.candidate.cleared and out.candidate.eligible:
                    stop_reason = "cleared"
                    break
            if out.stop:
                stop_reason = "backend_error"
                break
        if self.config.comparison == "joint" and len(candidates) > 1 and not decision.hazard:
            # A hazard call asks for a slower plan: a joint evaluation would rank it below
            # PDM's on progress alone, so hazard candidates keep their own evaluation.
            candidates = self._joint(planner_input, decision, candidates)
        chosen = candidates[select(candidates)]
        if not queries:  # search-assist: the whole loop (PDM evaluations included)
            llm_time = time.perf_counter() - t0
        record = CallRecord(
            planner=self.name, step=planner_input.iteration, time_us=planner_input.now_us,
            trigger=tuple(decision.to_list()), system_prompt_hash=system_hash,
            queries=tuple(queries), candidates=tuple(c.record() for c in candidates),
            chosen=chosen.index, stop_reason=stop_reason, llm_time_s=llm_time,
            scenario=self.log.scenario,
        )
        self.stats["calls"] += 1
        self.stats["queries"] += len(queries) if queries else len(candidates) - 1
        self.stats["llm_time_s"] += llm_time
        if chosen.source != "pdm":
            self.stats["chosen_llm"] += 1
        self._report["llm_call"] = self.log.add(record)
        self._report["chosen_source"] = chosen.source
        self._report["llm_time_s"] = round(llm_time, 6)
        return chosen

    def _joint(self, planner_input: PlannerInput, decision: TriggerDecision,
               candidates: list[Candidate]) -> list[Candidate]:
        """Re-score every scored candidate's trajectory in one PDM evaluation (common progress
        normalisation); candidates keep their own score as ``own_score``."""
        pdm = self.pdm
        ok = [i for i, c in enumerate(candidates) if c.ok]
        if pdm is None or ok[:1] != [0]:
            return candidates
        trajectories = [t for t in (candidates[i].trajectory for i in ok) if t is not None]
        try:
            joint = pdm.score_trajectories(planner_input, trajectories)
        except Exception:  # fall back to the paper's own-score comparison
            _log.exception("%s: joint scoring failed; comparing own scores", self.name)
            return candidates
        out = list(candidates)
        ref = float(joint[0].score)
        for i, ts in zip(ok, joint, strict=True):
            c = candidates[i]
            assert c.trajectory is not None
            metrics = {k: float(v) for k, v in ts.metrics.items()}
            pseudo = PDMOutcome(c.trajectory, ProposalScores(
                np.array([ts.score]), {k: np.array([v]) for k, v in metrics.items()}, ({},), 0,
                c.emergency_brake))
            out[i] = dataclasses.replace(c, score=float(ts.score), reference_score=ref,
                                         metrics=metrics, own_score=c.score,
                                         cleared=self.trigger.clears(decision, pseudo))
        return out

    def _base_report(self, outcome: PDMOutcome | None, decision: TriggerDecision,
                     pdm_report: Mapping[str, Any] | None) -> None:
        self.stats["steps"] += 1
        self.breaker.tick()
        rep: dict[str, Any] = {
            "trigger": decision.to_list(),
            "llm_called": decision.fired,
            "chosen_source": "pdm",
            "llm_time_s": 0.0,
        }
        if outcome is not None:
            rep["pdm_scores"] = outcome.scores.summary()
        if pdm_report:
            rep["pdm"] = dict(pdm_report)
        self._report = rep

    def summary(self) -> dict[str, Any]:
        """Call rate, queries per call and LLM time per step of the current scenario."""
        s = self.stats
        steps = max(1, int(s["steps"]))
        calls = int(s["calls"])
        return {
            "steps": int(s["steps"]), "calls": calls, "call_rate": calls / steps,
            "queries": int(s["queries"]), "queries_per_call": s["queries"] / calls if calls else 0.0,
            "failed_queries": int(s["failed_queries"]), "chosen_llm": int(s["chosen_llm"]),
            "breaker_skips": int(s["breaker_skips"]),
            "llm_time_s": float(s["llm_time_s"]), "llm_time_per_step_s": s["llm_time_s"] / steps,
        }
