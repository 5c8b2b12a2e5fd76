"""One scenario labelled closed loop: every menu item simulated to the end and scored.

A candidate is PAR with the embedded preset whose "LLM" always answers that item's reply, so
the candidate is exactly what the deployed planner does if the model gives that answer at every
trigger (the same triggers, persistence and PDM selection). The rollout before the first
trigger is PDM-Closed's own, so a scenario where ``keep`` never triggers has no queries and is
labelled with one simulation. The label is the item with the best nuPlan score (ties: the
earliest menu item, see :mod:`menu`), unless it beats ``keep`` by less than :data:`MIN_GAIN`;
its rollout's prompts become the training rows, each
answered with that item's reply. Under the ``used`` tie rule (:data:`TIE_RULES`) a ``keep``
label goes instead to the change that drove as well as ``keep`` and whose proposals PDM's
scorer chose on the most steps, so "PDM is right" is said with a change PDM itself uses.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from llm_assist.distill.menu import MENU, MenuItem, reply_for
from llm_assist.llm.scripted import ScriptedClient
from llm_assist.llm.types import LLMRequest
from llm_assist.metrics.evaluate import evaluate_history
from llm_assist.planners.assist.factory import make_par
from llm_assist.planners.reports import parse_step_report
from llm_assist.scenarios.builtin.suite import generate_scenario
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario

__all__ = ["MIN_GAIN", "TIE_RULES", "CandidateResult", "LabelJob", "Prompt", "ScenarioLabel",
           "choose", "label_scenario"]

TIE_TOLERANCE = 1e-9
"""Scores closer than this count as equal (the earlier menu item wins)."""

MIN_GAIN = 0.0
"""How much a change must beat PDM's own parameters (``keep``) to be the label (the shipped
adapter's data: 0). Closed-loop scores of similar runs differ by a few thousandths for reasons
no prompt shows (a later trigger, a slightly different gap): 17 of 190 training labels are such
changes, ``--min-gain 0.02`` turns them into ``keep``."""

TIE_RULES = ("keep", "used")
"""Who wins when ``keep`` is the label: ``keep`` itself (the issue's rule: ties go to PDM's
defaults), or ``used``: among the changes that score at least as well as ``keep``, the one
whose proposals drove the most steps (earliest menu item on equal counts; ``keep`` if no such
change drove a step). A tied change is, by the label's own test, as good closed loop as
``keep``; the reply is then a non-empty block that PDM's scorer takes up."""


@dataclass(frozen=True, slots=True)
class LabelJob:
    """One scenario to label: a built-in scenario and a simulation mode."""

    suite: str
    scenario_type: str
    seed: int
    index: int
    mode: str = "nonreactive"

    @property
    def key(self) -> str:
        """Stable identity (resuming skips jobs whose key is already in the file)."""
        return f"{self.suite}/{self.scenario_type}/{self.seed}/{self.index}/{self.mode}"


@dataclass(frozen=True, slots=True)
class Prompt:
    """One query of a rollout: its step and the exact messages the model would see."""

    step: int
    system: str
    user: str


@dataclass(frozen=True, slots=True)
class CandidateResult:
    """One menu item's closed-loop outcome.

    Attributes:
        name: Menu item.
        score: nuPlan scenario score of the whole run.
        metrics: Per-metric scores (None where a metric does not apply).
        queries: Steps at which the planner asked.
        llm_steps: Steps whose driven trajectory came from the item's parameters.
        cpu_s: CPU seconds of the rollout and its metrics.
    """

    name: str
    score: float
    metrics: dict[str, float | None]
    queries: int
    llm_steps: int
    cpu_s: float


@dataclass(frozen=True, slots=True)
class ScenarioLabel:
    """A labelled scenario: every candidate's result, the label and its rollout's prompts."""

    job: LabelJob
    token: str
    candidates: tuple[CandidateResult, ...]
    best: str
    prompts: tuple[Prompt, ...] = field(default=())

    @property
    def triggered(self) -> bool:
        """Whether the planner asked at all (else every candidate is PDM-Closed)."""
        return bool(self.prompts)


def _recording_client(item: MenuItem, seen: list[LLMRequest]) -> ScriptedClient:
    def answer(request: LLMRequest) -> str:
        seen.append(request)
        return reply_for(item, request.last_user_message)

    return ScriptedClient(default=answer, model_id=f"menu:{item.name}")


def _scenario(job: LabelJob) -> Scenario:
    return generate_scenario(job.scenario_type, index=job.index, seed=job.seed, suite=job.suite)


def _rollout(job: LabelJob, item: MenuItem, scenario: Scenario
             ) -> tuple[CandidateResult, list[Prompt]]:
    t0 = time.process_time()
    seen: list[LLMRequest] = []
    planner = make_par(_recording_client(item, seen), preset="embedded")
    result = run_simulation(scenario, planner, mode=job.mode)
    evaluation = evaluate_history(result.history, scenario)
    reports = result.history.planner_reports
    llm_steps = sum(1 for r in reports if isinstance(r, dict)
                    and r.get("chosen_source") in ("llm", "held"))
    # One query per call (the embedded preset): the n-th request is the n-th step with a call
    # record (held steps are "llm_called" too, without a request).
    asked = [i for i, r in enumerate(reports)
             if isinstance(r, Mapping) and parse_step_report(r).call is not None]
    prompts = []
    for n, request in enumerate(seen):
        system = next(m.content for m in request.messages if m.role == "system")
        step = asked[n] if n < len(asked) else -1
        prompts.append(Prompt(step, system, request.last_user_message))
    metrics = {k: (None if m.score is None else float(m.score))
               for k, m in evaluation.metrics.items()}
    res = CandidateResult(item.name, float(evaluation.score), metrics, len(seen), llm_steps,
                          time.process_time() - t0)
    return res, prompts


def choose(results: Sequence[CandidateResult], min_gain: float = MIN_GAIN,
           ties: str = "keep") -> CandidateResult:
    """The label among candidates (``keep`` first): the best score, the earliest on ties, and
    ``keep`` unless the best beats it by more than ``min_gain``; then the tie rule ``ties``
    (:data:`TIE_RULES`).

    Raises:
        ValueError: Unknown tie rule.
    """
    if ties not in TIE_RULES:
        raise ValueError(f"unknown tie rule {ties!r}; choose from {list(TIE_RULES)}")
    keep = results[0]
    best = keep
    for res in results[1:]:
        if res.score > best.score + TIE_TOLERANCE:
            best = res
    if best.score > keep.score + min_gain:
        return best
    if ties == "used":
        used = [r for r in results[1:]
                if r.llm_steps > 0 and r.score >= keep.score - TIE_TOLERANCE]
        if used:
            return max(used, key=lambda r: r.llm_steps)  # max keeps the earliest of equals
    return keep


def label_scenario(job: LabelJob, menu: Sequence[MenuItem] = MENU,
                   min_gain: float = MIN_GAIN, ties: str = "keep") -> ScenarioLabel:
    """Simulate every menu item on ``job``'s scenario and choose the label."""
    scenario = _scenario(job)  # simulations never modify it: one for every candidate
    first, prompts0 = _rollout(job, menu[0], scenario)
    results = [first]
    prompts_of = {menu[0].name: prompts0}
    if prompts0:  # no query: every candidate drives PDM-Closed's own run
        for item in menu[1:]:
            res, prompts = _rollout(job, item, scenario)
            results.append(res)
            prompts_of[item.name] = prompts
    best = choose(results, min_gain, ties)
    return ScenarioLabel(job, scenario.token, tuple(results), best.name, tuple(prompts_of[best.name]))
