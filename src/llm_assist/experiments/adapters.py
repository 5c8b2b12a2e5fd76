"""The one module that talks to the layers below: scenarios, simulator, metrics, planners, viz.

Everything the experiments package needs from its dependencies goes through these few
functions, so a change in a lower layer's API is a change here only.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from llm_assist.core.jsonio import json_number
from llm_assist.experiments.config import ConfigError, PlannerSpec, ScenarioSetSpec
from llm_assist.sim.history import SimulationHistory
from llm_assist.sim.planner import Planner
from llm_assist.world.scenario import Scenario

if TYPE_CHECKING:
    from llm_assist.sim.config import ControllerKind, SimMode
    from llm_assist.sim.observers import SimObserver
    from llm_assist.sim.simulator import SimulationResult

__all__ = [
    "Evaluation",
    "animate_history",
    "build_planner",
    "builtin_scenario_files",
    "builtin_types",
    "builtin_version",
    "evaluate",
    "load_history",
    "pin_suite_version",
    "planner_factory",
    "run_closed_loop",
    "save_history",
    "simulate",
]


# ------------------------------------------------------------------------------------ scenarios
def builtin_types(spec: ScenarioSetSpec) -> list[str]:
    """The built-in scenario types a set selects (cheap: nothing is generated).

    Raises:
        ConfigError: Unknown types, or none selected.
    """
    from llm_assist.scenarios.builtin import suite

    if spec.suite == "easy":
        standard, hard = tuple(suite.SCENARIO_TYPES), tuple(suite.HARD_TYPES)
        pool = {"default": standard, "hard": hard, "all": standard + hard}[spec.subset]
        known = standard + hard
    else:
        if spec.subset == "hard":
            raise ConfigError(f"suite {spec.suite!r} has no hard subset (it is a suite of its "
                              "own: use subset 'default')")
        pool = known = tuple(suite.suite_types(spec.suite))
    unknown = [t for t in spec.types if t not in known]
    if unknown:
        raise ConfigError(f"unknown built-in scenario type(s) {unknown} in suite "
                          f"{spec.suite!r}; known: {sorted(known)}")
    types = [t for t in pool if not spec.types or t in spec.types]
    if not types:
        raise ConfigError(f"no built-in types selected (subset={spec.subset!r}, "
                          f"types={list(spec.types)})")
    return types


def builtin_version(spec: ScenarioSetSpec) -> str:
    """The generator version a built-in set generates: its ``suite_version``, else the suite's
    current one.

    Raises:
        ConfigError: A version the suite cannot reproduce (the message lists those it can).
    """
    from llm_assist.scenarios.builtin import suite

    try:
        return suite.resolve_version(spec.suite, spec.suite_version)
    except ValueError as exc:
        raise ConfigError(f"scenario set {spec.name!r}: {exc}") from None


def pin_suite_version(sets: Sequence[ScenarioSetSpec], version: str
                      ) -> tuple[ScenarioSetSpec, ...]:
    """The sets with ``version`` pinned on every built-in set whose suite can reproduce it
    (versions name their suite, so ``val14-3`` pins the ``val14`` sets only).

    Raises:
        ConfigError: No built-in set's suite has that version.
    """
    import dataclasses

    from llm_assist.scenarios.builtin import suite

    builtin = [s for s in sets if s.kind == "builtin"]
    hit = [s.kind == "builtin" and version in suite.REPRODUCIBLE_VERSIONS[s.suite] for s in sets]
    if not any(hit):
        known = sorted({v for s in builtin for v in suite.REPRODUCIBLE_VERSIONS[s.suite]})
        raise ConfigError(f"suite version {version!r} belongs to no built-in scenario set of "
                          f"this experiment; their versions: {', '.join(known) or 'none'}")
    return tuple(dataclasses.replace(s, suite_version=version) if h else s
                 for s, h in zip(sets, hit, strict=True))


def builtin_scenario_files(spec: ScenarioSetSpec, cache_dir: str | Path | None = None
                           ) -> list[Path]:
    """The files of a built-in (sub)suite, generated into the suite cache on first use.

    Args:
        spec: The set (``suite``, ``suite_version``, ``subset``, ``types``, ``per_type``,
            ``seed``).
        cache_dir: Cache root (default: the suite's, ``$LLM_ASSIST_CACHE`` or
            ``~/.cache/llm-assist``).

    Raises:
        ConfigError: Unknown scenario types or suite version.
    """
    from llm_assist.scenarios.builtin import suite
    from llm_assist.world.files import scenario_files

    kwargs: dict[str, Any] = {"types": builtin_types(spec), "seed": spec.seed,
                              "workers": max(1, os.cpu_count() or 1),
                              "version": builtin_version(spec)}
    if spec.suite != "easy":
        kwargs["suite"] = spec.suite
    if spec.per_type is not None:
        kwargs["per_type"] = spec.per_type
    if cache_dir is not None:
        kwargs["cache_root"] = cache_dir
    try:
        folder = suite.builtin_suite_dir(**kwargs)
    except ValueError as exc:
        raise ConfigError(f"built-in suite: {exc}") from None
    return list(scenario_files(folder))


def load_scenario(path: str) -> Scenario:
    """Load one scenario file."""
    from llm_assist.world.files import load_scenario as _load

    return _load(path)


# ------------------------------------------------------------------------------------ planners
def planner_factory(name: str) -> Callable[..., Planner]:
    """The factory of a registered or plugin planner, or of an opted-into import path.

    Raises:
        ConfigError: Unknown planner name, an import path without the opt-in, or one that does
            not import.
    """
    from llm_assist.planners.registry import ImportNotAllowedError, resolve_planner

    try:
        return resolve_planner(name)
    except KeyError as exc:
        raise ConfigError(f"{exc.args[0]} (or an import path package.module:Factory with "
                          "--allow-import)") from None
    except ImportNotAllowedError as exc:
        raise ConfigError(str(exc)) from None
    except ImportError as exc:
        raise ConfigError(f"planner {name!r}: cannot import ({exc})") from None


def planner_kwargs(spec: PlannerSpec, *, llm: Any = None, seed: int | None = None
                   ) -> dict[str, Any]:
    """The factory keyword arguments of one task: the spec's params plus seed and LLM.

    The planner registry's :class:`~llm_assist.planners.registry.PlannerNeeds` say where they
    go: the seed as a ``seed`` keyword or into the ``config`` mapping, the LLM as ``llm``. A
    planner that declares nothing (a plugin, an import path) gets ``seed`` only when its spec
    says ``seeded = true`` and ``llm`` only when its spec names an LLM preset. Values in the
    spec's params win.
    """
    from llm_assist.planners.registry import planner_needs

    needs = planner_needs(spec.name)
    kwargs: dict[str, Any] = dict(spec.params)
    if needs is None:
        wants_seed, wants_llm = spec.seeded is True, spec.llm is not None
    else:
        wants_seed, wants_llm = needs.seed == "kwarg", needs.llm
        if needs.seed == "config":
            config = dict(kwargs.get("config") or {})
            if seed is not None:
                config.setdefault("seed", seed)
            kwargs["config"] = config
    if seed is not None and wants_seed:
        kwargs.setdefault("seed", seed)
    if llm is not None and wants_llm:
        kwargs.setdefault("llm", llm)
    return kwargs


def build_planner(spec: PlannerSpec, *, llm: Any = None, seed: int | None = None) -> Planner:
    """Build a fresh planner for one scenario (see :func:`planner_kwargs`).

    Raises:
        ConfigError: Unknown planner or parameters the factory rejects.
    """
    factory = planner_factory(spec.name)
    kwargs = planner_kwargs(spec, llm=llm, seed=seed)
    try:
        planner = factory(**kwargs)
    except (TypeError, ValueError) as exc:  # the factories' way of rejecting parameters
        raise ConfigError(f"planner {spec.label!r}: bad parameters {sorted(spec.params)}: "
                          f"{exc}") from None
    if not isinstance(planner, Planner):
        raise ConfigError(f"planner {spec.label!r}: factory returned {type(planner).__name__}")
    return planner


# ------------------------------------------------------------------------------------ simulate
def run_closed_loop(scenario: Scenario, planner: Planner, mode: SimMode | str, *,
                    controller: ControllerKind | str = "two_stage",
                    observers: Sequence[SimObserver] = ()) -> SimulationResult:
    """Run one scenario closed loop in a challenge mode (the ``simulate`` command's path too).

    Args:
        scenario: The scenario.
        planner: A fresh planner.
        mode: ``"nonreactive"`` / ``"reactive"``.
        controller: ``two_stage`` (LQR + bicycle, the challenge's) or ``perfect_tracking``.
        observers: Extra callbacks (progress, history writers).

    Raises:
        ConfigError: Unknown mode or controller.
    """
    from dataclasses import replace

    from llm_assist.sim.config import ControllerKind, preset
    from llm_assist.sim.simulator import run_simulation

    try:
        config = preset(mode)
        kind = (controller if isinstance(controller, ControllerKind)
                else ControllerKind.parse(controller))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if kind != config.controller:
        config = replace(config, controller=kind)
    return run_simulation(scenario, planner, config=config, observers=observers)


def simulate(scenario: Scenario, planner: Planner, mode: str) -> tuple[SimulationHistory, str | None]:
    """Run one scenario closed loop: ``(history, error)``; the error says why it stopped early."""
    result = run_closed_loop(scenario, planner, mode)
    return result.history, result.error


# ------------------------------------------------------------------------------------ evaluate
@dataclass(frozen=True, slots=True)
class Evaluation:
    """What the experiments keep of one scenario's metrics.

    Attributes:
        score: Scenario score in [0, 1].
        metric_scores: Score of every scored metric by name.
        details: Statistics of every metric, JSON-safe.
    """

    score: float
    metric_scores: Mapping[str, float]
    details: Mapping[str, Any] = field(default_factory=dict)


def evaluate(history: SimulationHistory, scenario: Scenario) -> Evaluation:
    """Compute the nuPlan closed-loop metrics of one run (every metric's statistics kept)."""
    from llm_assist.metrics import evaluate_history

    ev = evaluate_history(history, scenario)
    scores: dict[str, float] = {}
    details: dict[str, Any] = {}
    for name, r in ev.metrics.items():
        if r.score is not None:
            scores[name] = float(r.score)
        details[name] = {k: v if v is None or isinstance(v, str) else json_number(v)
                         for k, v in r.statistics_by_name().items()}
    extra: dict[str, Any] = {"statistics": details, "score_parts": ev.parts.to_dict()}
    if scenario.metadata.get("interplan"):
        from llm_assist.metrics.interplan import interplan_metrics

        collision_free = scores.get("no_ego_at_fault_collisions", 1.0) == 1.0
        extra["interplan"] = interplan_metrics(scenario, history.ego_states, collision_free)
    return Evaluation(float(ev.score), scores, extra)


# ------------------------------------------------------------------------------------ histories
def save_history(history: SimulationHistory, path: str | Path, scenario: Scenario | None = None
                 ) -> Path:
    """Save a history (with its scenario, so it can be rendered on its own)."""
    from llm_assist.sim.history import save_history as _save

    return Path(_save(history, path, scenario=scenario))


def load_history(path: str | Path) -> SimulationHistory:
    """Load a saved history."""
    from llm_assist.sim.history import load_history as _load

    return _load(path)


def animate_history(history: SimulationHistory, scenario: Scenario, path: str | Path, *,
                    step: int = 3, dpi: int = 60) -> bool:
    """Render a small GIF of a run (every ``step``-th sample, in real time); False if the viz
    package is not available."""
    try:
        from llm_assist.viz.animate import animate_history as _animate
    except ImportError:
        return False
    _animate(history, scenario, path, fps=max(1, round(10 / step)), step=step, dpi=dpi)
    return Path(path).exists()
