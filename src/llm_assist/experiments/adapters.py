"""The one module that talks to the layers below: scenarios, simulator, metrics, planners, viz.

Everything the experiments package needs from its dependencies goes through these few
functions, so a change in a lower layer's API is a change here only.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llm_assist.experiments.config import ConfigError, PlannerSpec, ScenarioSetSpec
from llm_assist.sim.history import SimulationHistory
from llm_assist.sim.planner import Planner
from llm_assist.world.scenario import Scenario

__all__ = [
    "Evaluation",
    "animate_history",
    "build_planner",
    "builtin_scenario_files",
    "evaluate",
    "load_history",
    "planner_factory",
    "save_history",
    "simulate",
]


# ------------------------------------------------------------------------------------ scenarios
def builtin_scenario_files(spec: ScenarioSetSpec, cache_dir: str | Path | None = None
                           ) -> list[Path]:
    """The files of a built-in (sub)suite, generated into the suite cache on first use.

    Raises:
        ConfigError: Unknown scenario types, or the built-in suite is not available.
    """
    try:
        builtin = importlib.import_module("llm_assist.scenarios.builtin")
    except ModuleNotFoundError as exc:
        raise ConfigError(f"the built-in scenario suite is not available ({exc})") from None
    standard = tuple(getattr(builtin, "SCENARIO_TYPES", ()))
    hard = tuple(getattr(builtin, "HARD_TYPES", ()))
    pool = {"default": standard, "hard": hard, "all": standard + hard}[spec.subset]
    unknown = [t for t in spec.types if t not in standard + hard]
    if unknown:
        raise ConfigError(f"unknown built-in scenario type(s) {unknown}; "
                          f"known: {sorted(standard + hard)}")
    types = tuple(t for t in pool if not spec.types or t in spec.types)
    if not types:
        raise ConfigError(f"no built-in types selected (subset={spec.subset!r}, types={spec.types})")
    kwargs: dict[str, Any] = {"types": types, "seed": spec.seed}
    if spec.per_type is not None:
        kwargs["per_type"] = spec.per_type
    if cache_dir is not None:
        kwargs["cache_dir"] = Path(cache_dir)
    cached = getattr(builtin, "cached_suite_files", None)
    if cached is not None:
        return [Path(p) for p in cached(**_accepted(cached, kwargs))]
    # Fallback: generate in memory and save into a folder keyed by the generation settings.
    from llm_assist.world.files import save_scenarios, scenario_files

    folder = _suite_cache_folder(builtin, kwargs)
    marker = folder / ".complete"
    if not marker.exists():
        suite = builtin.generate_suite(**_accepted(builtin.generate_suite,
                                                   {k: v for k, v in kwargs.items()
                                                    if k != "cache_dir"}))
        tmp = folder.with_name(folder.name + ".tmp")
        save_scenarios(suite, tmp)
        if folder.exists():
            import shutil

            shutil.rmtree(folder)
        tmp.replace(folder)
        marker.touch()
    return scenario_files(folder)


def _suite_cache_folder(builtin: Any, kwargs: Mapping[str, Any]) -> Path:
    import hashlib
    import json

    root = kwargs.get("cache_dir")
    if root is None:
        helper = getattr(builtin, "cache_dir", None) or getattr(builtin, "default_cache_dir", None)
        root = Path(helper()) if callable(helper) else Path.home() / ".cache" / "llm-assist"
    key = json.dumps({k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in kwargs.items() if k != "cache_dir"}, sort_keys=True)
    version = str(getattr(builtin, "SUITE_VERSION", "0"))
    digest = hashlib.sha256((version + key).encode()).hexdigest()[:12]
    return Path(root) / f"suite-{digest}"


def _accepted(fn: Callable[..., Any], kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The subset of ``kwargs`` that ``fn`` accepts (all of them if it takes ``**kwargs``)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return dict(kwargs)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return dict(kwargs)
    return {k: v for k, v in kwargs.items() if k in params}


def load_scenario(path: str) -> Scenario:
    """Load one scenario file."""
    from llm_assist.world.files import load_scenario as _load

    return _load(path)


# ------------------------------------------------------------------------------------ planners
def planner_factory(name: str) -> Callable[..., Planner]:
    """The factory of a registered planner, or of an import path ``module:attribute``.

    Raises:
        ConfigError: Unknown planner name or a bad import path.
    """
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
            factory: Callable[..., Planner] = getattr(module, attr)
            return factory
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"planner {name!r}: cannot import ({exc})") from None
    try:
        registry = importlib.import_module("llm_assist.planners.registry")
    except ModuleNotFoundError as exc:
        raise ConfigError(f"planner registry not available ({exc})") from None
    table = _registry_table(registry)
    if name not in table:
        raise ConfigError(f"unknown planner {name!r}; registered: {sorted(table)}")
    return table[name]


def _registry_table(registry: Any) -> Mapping[str, Callable[..., Planner]]:
    for attr in ("PLANNERS", "REGISTRY", "planners"):
        table = getattr(registry, attr, None)
        if isinstance(table, Mapping):
            return table
    names = getattr(registry, "available_planners", None) or getattr(registry, "names", None)
    get = getattr(registry, "get_factory", None) or getattr(registry, "factory", None)
    if callable(names) and callable(get):
        return {n: get(n) for n in names()}
    raise ConfigError("planner registry exposes no name -> factory table")


def build_planner(spec: PlannerSpec, *, llm: Any = None, seed: int | None = None) -> Planner:
    """Build a fresh planner for one scenario.

    The factory receives ``spec.params``; ``seed`` and the LLM config are passed when the
    factory takes them (as ``seed`` and ``llm`` / ``llm_config``).

    Raises:
        ConfigError: Unknown planner or parameters the factory rejects.
    """
    factory = planner_factory(spec.name)
    kwargs: dict[str, Any] = dict(spec.params)
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        params = {}  # type: ignore[assignment]
    # Only factories that name ``seed`` get one: ``**kwargs`` often forwards to a config.
    if seed is not None and "seed" in params and "seed" not in kwargs:
        kwargs["seed"] = seed
    if llm is not None:
        for key in ("llm", "llm_config"):
            if key in params and key not in kwargs:
                kwargs[key] = llm
                break
    try:
        planner = factory(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"planner {spec.label!r}: bad parameters {sorted(spec.params)} ({exc})"
                          ) from None
    if not isinstance(planner, Planner):
        raise ConfigError(f"planner {spec.label!r}: factory returned {type(planner).__name__}")
    return planner


# ------------------------------------------------------------------------------------ simulate
def simulate(scenario: Scenario, planner: Planner, mode: str) -> tuple[SimulationHistory, str | None]:
    """Run one scenario closed loop: ``(history, error)``; the error says why it stopped early."""
    from llm_assist.sim.simulator import run_simulation

    result = run_simulation(scenario, planner, mode=mode)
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
    """Compute the nuPlan closed-loop metrics of one run."""
    metrics = importlib.import_module("llm_assist.metrics")
    ev = metrics.evaluate_history(history, scenario)
    results = getattr(ev, "metrics", None) or getattr(ev, "results", None) or {}
    if not isinstance(results, Mapping):
        results = {r.name: r for r in results}
    scores: dict[str, float] = {}
    details: dict[str, Any] = {}
    for name, r in results.items():
        score = getattr(r, "score", None)
        if score is not None:
            scores[name] = float(score)
        stats = getattr(r, "statistics_by_name", None)
        if callable(stats):
            details[name] = {k: _json_value(v) for k, v in stats().items()}
    return Evaluation(float(ev.score), scores, {"statistics": details})


def _json_value(v: Any) -> Any:
    if isinstance(v, bool | int | str) or v is None:
        return v
    f = float(v)
    return f if f == f and abs(f) != float("inf") else str(f)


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


def animate_history(history: SimulationHistory, scenario: Scenario, path: str | Path) -> bool:
    """Render a GIF of a run when the viz package provides an animator; False otherwise."""
    try:
        anim = importlib.import_module("llm_assist.viz.animate")
    except ModuleNotFoundError:
        return False
    fn = getattr(anim, "animate_history", None) or getattr(anim, "animate", None)
    if fn is None:
        return False
    fn(history, scenario, path)
    return Path(path).exists()
