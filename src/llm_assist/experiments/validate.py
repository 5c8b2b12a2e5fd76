"""Up-front checks of an experiment: a bad config fails before any scenario is built or run.

The constructor of every planner is the schema of its parameters, so each planner is built once
here (cheaply: LLM clients connect lazily) with the LLM config and seed its tasks will get. All
problems are reported together, each naming the planner or scenario set.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from llm_assist.experiments import adapters
from llm_assist.experiments.config import ConfigError, ExperimentConfig
from llm_assist.experiments.tasks import uses_llm

__all__ = ["validate_experiment"]


def validate_experiment(config: ExperimentConfig, llm_configs: dict[str | None, Any], *,
                        planners: bool = True) -> None:
    """Check planners (names, parameters) and scenario sets (types, suite versions, folders).

    Args:
        config: The experiment.
        llm_configs: The LLM config per planner ``llm`` preset, already resolved (resolving
            them validates the LLM presets and keys).
        planners: Build the planners (``False`` when a substituted task function gives the
            planner specs its own meaning, as in tests).

    Raises:
        ConfigError: Every problem found, one per line.
    """
    problems: list[str] = []
    for spec in config.planners if planners else ():
        llm = llm_configs.get(spec.llm) if uses_llm(spec) else None
        seed = config.seeds[0] if spec.is_seeded and config.seeds else None
        try:
            adapters.build_planner(spec, llm=llm, seed=seed)
        except ConfigError as exc:
            problems.append(str(exc))
        except Exception as exc:  # a plugin's factory may raise anything: still a config error
            problems.append(f"planner {spec.label!r}: {type(exc).__name__}: {exc}")
    for s in config.scenarios:
        try:
            if s.kind == "builtin":
                adapters.builtin_types(s)
                adapters.builtin_version(s)
            elif s.path is None or not Path(s.path).exists():
                raise ConfigError(f"scenario set {s.name!r}: {s.path} does not exist")
        except ConfigError as exc:
            problems.append(str(exc))
    if problems:
        raise ConfigError("invalid experiment config:\n  " + "\n  ".join(problems))
