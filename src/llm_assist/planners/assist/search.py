"""Search-assist: the PAR loop with parameter sets from a schedule instead of an LLM (a control).

Same trigger, same query budget, same candidate-0 rule and the same choice as
:class:`~llm_assist.planners.assist.par.LLMAssistPAR`, but each "query" draws a parameter set
from a seeded random sampler over the ranges the LLM may use
(:data:`~llm_assist.planners.assist.params.PAR_SPECS`), or takes the next entry of a fixed
schedule. Comparing PAR against it separates the LLM's reasoning from the gain of simply
trying more parameter sets at the hard steps. Not part of the paper.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from llm_assist.planners.assist.base import AssistPlannerBase, QueryOutcome, derive_seed
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.param_search import ParameterSearch, default_pdm_backend
from llm_assist.planners.assist.params import PAR_SPECS, ParamKind, ParValue
from llm_assist.planners.assist.pdm_view import PDMBackend
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario

__all__ = ["DEFAULT_SCHEDULE", "ParameterSchedule", "SearchAssistPlanner", "random_args"]

DEFAULT_SCHEDULE: tuple[Mapping[str, ParValue], ...] = (
    MappingProxyType({"speed_limit_fraction": (0.1, 0.2, 0.3, 0.4, 0.5)}),
    MappingProxyType({"lateral_offsets": (-2.0, -1.0, 1.0, 2.0)}),
    MappingProxyType({"headway_time": 3.0, "min_gap_to_lead_agent": 3.0, "decel_max": 5.0}),
    MappingProxyType({"lateral_offsets": (-3.0, -1.5, 1.5, 3.0),
                      "speed_limit_fraction": (0.1, 0.3, 0.5)}),
)
"""Slower; wider offsets; more cautious following; wide and slow (cycled by query index)."""


def _uniform(rng: np.random.Generator, name: str, size: int | None = None) -> np.ndarray:
    spec = PAR_SPECS[name]
    lo = spec.lo if spec.lo_inclusive else spec.lo + 0.01 * (spec.hi - spec.lo)
    return np.round(rng.uniform(lo, spec.hi, size), 2)


def random_args(rng: np.random.Generator, include_brake: bool = True) -> dict[str, ParValue]:
    """One parameter set drawn uniformly over the PAR ranges (lists of 1-3 offsets, 1-5
    speed fractions; numbers rounded to 0.01 like an LLM would write them)."""
    out: dict[str, ParValue] = {}
    for name, spec in PAR_SPECS.items():
        if spec.kind == ParamKind.FLAG:
            if include_brake:
                out[name] = bool(rng.random() < 0.5)
        elif name == "lateral_offsets":
            out[name] = tuple(float(v) for v in _uniform(rng, name, int(rng.integers(1, 4))))
        elif name == "speed_limit_fraction":
            vals = np.unique(_uniform(rng, name, int(rng.integers(1, 6))))
            out[name] = tuple(float(v) for v in vals)
        else:
            out[name] = float(_uniform(rng, name))
    return out


class ParameterSchedule:
    """The search strategy: where the control's parameter sets come from.

    Args:
        kind: ``"random"`` (seeded uniform draws over the PAR ranges) or ``"schedule"``
            (``schedule`` cycled by query index).
        seed: The base seed of the random draws.
        include_brake: Whether random draws may set the emergency-brake flag.
        schedule: The fixed parameter sets.
    """

    def __init__(self, kind: str, seed: int, include_brake: bool,
                 schedule: Sequence[Mapping[str, ParValue]] = DEFAULT_SCHEDULE) -> None:
        if not schedule:
            raise ValueError("the search schedule must not be empty")
        self.kind = kind
        self.seed = seed
        self.include_brake = include_brake
        self.schedule = tuple(schedule)

    def draw(self, iteration: int, query: int) -> dict[str, ParValue]:
        """The parameter changes of one query (deterministic in seed, step and query)."""
        if self.kind == "schedule":
            return dict(self.schedule[query % len(self.schedule)])
        rng = np.random.default_rng(derive_seed(self.seed, iteration, query))
        return random_args(rng, self.include_brake)


class SearchAssistPlanner(AssistPlannerBase):
    """The search-assist control: a :class:`ParameterSchedule` (``self.strategy``) proposes,
    the composed :class:`~llm_assist.planners.assist.param_search.ParameterSearch`
    (``self.search``) evaluates and holds, exactly as for PAR.

    Args:
        config: Planner settings (``search``: ``"random"`` or ``"schedule"``; ``seed``).
        pdm: PDM backend (None: a default PDM-Closed).
        schedule: Parameter sets for ``search="schedule"``, cycled by query index.
    """

    name: ClassVar[str] = "search_assist"
    pdm: PDMBackend

    def __init__(self, config: AssistConfig | None = None, pdm: PDMBackend | None = None,
                 schedule: Sequence[Mapping[str, ParValue]] = DEFAULT_SCHEDULE) -> None:
        super().__init__(None, config, pdm if pdm is not None else default_pdm_backend())
        self.search = ParameterSearch(self.pdm, self.config, self.trigger, self.name)
        self.strategy = ParameterSchedule(self.config.search, self.config.seed,
                                          self.config.llm_controls_brake, schedule)

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        """Start a scenario (PDM, trigger, log)."""
        self.search.initialize(initialization, scenario)
        self._start(initialization, scenario)

    def draw(self, iteration: int, query: int) -> dict[str, ParValue]:
        """The parameter changes of one query (:meth:`ParameterSchedule.draw`)."""
        return self.strategy.draw(iteration, query)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        """PDM's trajectory, or the best searched one when triggered."""
        outcome0, decision, cand0 = self.search.step(planner_input)
        self._base_report(outcome0, decision, self.pdm.report())
        held = self.report_held(self.search.held(planner_input, decision, cand0))
        if held is not None:
            return held
        if not decision.fired:
            return outcome0.trajectory

        def propose(q: int, index: int) -> QueryOutcome:
            values = self.strategy.draw(planner_input.iteration, q)
            return QueryOutcome(self.search.evaluate(planner_input, decision, values, index, q,
                                                     "search", cand0))

        chosen = self._run_loop(planner_input, decision, cand0, propose, "")
        self.search.hold(chosen)
        return chosen.trajectory if chosen.trajectory is not None else outcome0.trajectory
