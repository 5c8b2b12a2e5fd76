"""Experiments: the benchmark runner, results store, the paper's tables, ROC and reports.

* :class:`ExperimentConfig` (:mod:`.config`): planners x modes x scenario sets x seeds, loaded
  from TOML/YAML or a named preset (:mod:`.presets`: the paper's tables and ablations).
* :func:`run_experiment` (:mod:`.runner`): local process pool or Ray, per-scenario timeout and
  crash isolation, resumable into a :class:`ResultsStore` (:mod:`.store`).
* :func:`run_scenario_task` (:mod:`.execute`): one scenario with one planner, to one
  :class:`ScenarioRow` (metric scores and runtime accounting).
* :mod:`.tables` (the paper's table format with bootstrap intervals), :mod:`.roc` (Fig. 2),
  :func:`write_report` (:mod:`.report`).
"""

from __future__ import annotations

from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    LLMSpec,
    PlannerSpec,
    ScenarioSetSpec,
    TableSpec,
    config_from_dict,
    load_config,
)
from llm_assist.experiments.execute import run_scenario_task
from llm_assist.experiments.presets import PRESETS, Preset, get_preset
from llm_assist.experiments.rows import RuntimeStats, ScenarioRow
from llm_assist.experiments.runner import LocalPool, RayExecutor, RunSummary, run_experiment
from llm_assist.experiments.store import ResultsStore, StoreError
from llm_assist.experiments.tasks import ScenarioRef, Task

__all__ = [
    "PRESETS",
    "ConfigError",
    "ExperimentConfig",
    "LLMSpec",
    "LocalPool",
    "PlannerSpec",
    "Preset",
    "RayExecutor",
    "ResultsStore",
    "RunSummary",
    "RuntimeStats",
    "ScenarioRef",
    "ScenarioRow",
    "ScenarioSetSpec",
    "StoreError",
    "TableSpec",
    "Task",
    "config_from_dict",
    "get_preset",
    "load_config",
    "run_experiment",
    "run_scenario_task",
]
