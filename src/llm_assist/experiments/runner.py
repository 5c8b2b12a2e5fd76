"""Run an experiment: resolve its tasks, skip the finished ones, execute the rest, store rows.

Two executors run tasks one scenario at a time and yield rows as they finish:

* :class:`LocalPool` (default): long-lived worker processes (``spawn``), one task each at a
  time. The parent watches every worker: a task over its timeout has its worker killed and
  becomes a ``timeout`` row; a worker that dies (segfault, ``os.abort``, OOM kill) loses only
  its task, which becomes a ``crashed`` row; a fresh worker takes its place.
* :class:`RayExecutor` (``--backend ray``): one Ray task per scenario on a local cluster or an
  existing one (``--address``); ``ray`` is imported only here. Timeouts cancel the Ray task
  (``force=True`` kills its worker), crashed workers become ``crashed`` rows. The LLM cache is
  shared through its SQLite path, so every node must see that file (a shared file system).

Both call the same :func:`~llm_assist.experiments.execute.run_scenario_task`, so the metrics
are identical for the same seeds and cache.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from llm_assist.experiments.config import ConfigError, ExperimentConfig
from llm_assist.experiments.execute import run_scenario_task
from llm_assist.experiments.local_pool import LocalPool, TaskFn
from llm_assist.experiments.ray_executor import RayExecutor
from llm_assist.experiments.rows import ScenarioRow
from llm_assist.experiments.store import ResultsStore
from llm_assist.experiments.tasks import (
    Task,
    expand_tasks,
    resolve_scenario_set,
    suite_versions,
    uses_llm,
)
from llm_assist.experiments.validate import validate_experiment

__all__ = [
    "LocalPool",
    "RayExecutor",
    "RunSummary",
    "TaskFn",
    "plan_tasks",
    "run_experiment",
]

_COMPACT_EVERY_ROWS = 200
_COMPACT_EVERY_S = 120.0
_SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                      "MKL_NUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}


@dataclass(frozen=True, slots=True)
class RunSummary:
    """What one invocation did.

    Attributes:
        total: Tasks in the experiment.
        skipped: Tasks already in the store (not run again).
        ran: Tasks run now.
        ok: Rows with status ``ok`` among those.
        errors: Rows with status ``error``.
        timeouts: Rows with status ``timeout``.
        crashed: Rows with status ``crashed``.
        wall_time_s: Wall time of this invocation [s].
        out: The results folder.
    """

    total: int
    skipped: int
    ran: int
    ok: int
    errors: int
    timeouts: int
    crashed: int
    wall_time_s: float
    out: str


# ------------------------------------------------------------------------------------ planning
def llm_configs(config: ExperimentConfig, store: ResultsStore, workers: int) -> dict[str | None, Any]:
    """The ``LLMConfig`` per planner ``llm`` preset (``None``: the experiment's), cache included.

    Raises:
        ConfigError: Unknown preset or settings, or a required API key that is not set.
    """
    from llm_assist.llm import LLMConfig, LLMConfigError

    cache_path = config.llm.cache_path or str(store.default_cache_path)
    presets: set[str | None] = {p.llm for p in config.planners if uses_llm(p)}
    out: dict[str | None, Any] = {}
    for preset in presets:
        overrides = dict(config.llm.overrides) if preset is None else {}
        name = preset or config.llm.preset
        try:
            cfg = LLMConfig.preset(name, **overrides, cache_mode=config.llm.cache_mode,
                                   cache_path=None if config.llm.cache_mode == "off"
                                   else cache_path)
        except LLMConfigError as exc:
            raise ConfigError(f"llm: {exc}") from None
        if cfg.backend == "llamacpp" and cfg.n_threads is None:
            # Workers share the cores; llama.cpp's threads would otherwise oversubscribe them.
            cfg = cfg.replace(n_threads=max(1, (os.cpu_count() or 1) // max(1, workers)))
        if cfg.require_key and cfg.cache_mode != "replay" and cfg.api_key_env and not os.environ.get(
            cfg.api_key_env
        ):
            raise ConfigError(f"llm preset {name!r} needs the environment variable "
                              f"{cfg.api_key_env} (or llm.cache_mode = 'replay' with a recorded cache)")
        out[preset] = cfg
    return out


def plan_tasks(config: ExperimentConfig, store: ResultsStore, *, workers: int | None = None,
               cache_dir: str | Path | None = None) -> list[Task]:
    """Every task of the experiment, with paths into the store.

    Raises:
        ConfigError: Bad scenario sets or LLM settings.
    """
    refs = []
    for spec in config.scenarios:
        refs += resolve_scenario_set(spec, cache_dir)
    llm = llm_configs(config, store, workers or config.num_workers)
    return expand_tasks(config, refs, llm_configs=llm, history_dir=store.histories_dir,
                        log_dir=store.logs_dir)


# ------------------------------------------------------------------------------------ driver
class _Progress:
    """A rich progress bar with ETA and a running count of failed tasks."""

    def __init__(self, total: int, enabled: bool, name: str) -> None:
        self.enabled = enabled and total > 0
        self.failed = 0
        self._bar: Any = None
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(SpinnerColumn(), TextColumn("[bold]{task.description}"),
                                 BarColumn(), MofNCompleteColumn(),
                                 TextColumn("[red]{task.fields[failed]} failed"),
                                 TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                 transient=False)
            self._bar.start()
            self._id = self._bar.add_task(name, total=total, failed=0)

    def advance(self, row: ScenarioRow) -> None:
        if row.status != "ok":
            self.failed += 1
        if self._bar is not None:
            self._bar.update(self._id, advance=1, failed=self.failed)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def run_experiment(config: ExperimentConfig, out: str | Path, *, backend: str | None = None,
                   workers: int | None = None, address: str | None = None,
                   progress: bool = True, retry_failed: bool = False,
                   task_fn: TaskFn = run_scenario_task, cache_dir: str | Path | None = None,
                   on_row: Callable[[ScenarioRow], None] | None = None) -> RunSummary:
    """Run (or resume) an experiment into a results folder.

    Args:
        config: The experiment.
        out: Results folder (created; an existing one must hold the same experiment).
        backend: ``local`` or ``ray`` (default: the config's).
        workers: Parallel workers (default: the config's, else the CPU count).
        address: Ray cluster address (default: the config's).
        progress: Show a progress bar.
        retry_failed: Run failed tasks (error, timeout, crashed) again.
        task_fn: The per-task function (tests substitute their own).
        cache_dir: Where built-in scenario suites are cached (default: the suite's cache).
        on_row: Called with every new row after it is stored.

    Raises:
        ConfigError: Invalid scenario sets, planners or LLM settings.
        StoreError: The folder is in use, belongs to another experiment, or holds results of
            another version of a built-in suite.
    """
    t0 = time.monotonic()
    overrides: dict[str, Any] = {}
    if backend is not None:
        overrides["backend"] = backend
    if workers is not None:
        overrides["workers"] = workers
    if address is not None:
        overrides["ray_address"] = address
        overrides.setdefault("backend", "ray")
    if overrides:
        config = config.replace(**overrides)
    # Everything checkable is checked before the results folder exists or a suite is built.
    validate_experiment(config, llm_configs(config, ResultsStore(out), config.num_workers),
                        planners=task_fn is run_scenario_task)
    store = ResultsStore.create_or_open(out, config, suite_versions(config))
    with store.locked():
        store.compact()  # absorb the rows of an interrupted run
        tasks = plan_tasks(config, store, workers=config.num_workers, cache_dir=cache_dir)
        done = store.done_ids(include_errors=not retry_failed)
        todo = [t for t in tasks if t.task_id not in done]
        store.log_event("run_start", backend=config.backend, workers=config.num_workers,
                        total=len(tasks), todo=len(todo), pid=os.getpid())
        executor: LocalPool | RayExecutor
        if config.backend == "ray":
            executor = RayExecutor(config.workers, config.ray_address, task_fn)
        else:
            executor = LocalPool(min(config.num_workers, max(1, len(todo))), task_fn)
        counts = {"ok": 0, "error": 0, "timeout": 0, "crashed": 0}
        bar = _Progress(len(todo), progress, config.name)
        since_compact, last_compact = 0, time.monotonic()
        try:
            for row in executor.run(todo) if todo else iter(()):
                store.write_row(row)
                store.log_event("task_done", task_id=row.task_id, status=row.status,
                                planner=row.planner, mode=row.mode,
                                scenario=row.scenario_token, seed=row.seed,
                                wall_time_s=round(row.wall_time_s, 3))
                counts[row.status] = counts.get(row.status, 0) + 1
                bar.advance(row)
                if on_row is not None:
                    on_row(row)
                since_compact += 1
                if (since_compact >= _COMPACT_EVERY_ROWS
                        or time.monotonic() - last_compact > _COMPACT_EVERY_S):
                    store.compact()
                    since_compact, last_compact = 0, time.monotonic()
        finally:
            bar.close()
            store.compact()
        summary = RunSummary(total=len(tasks), skipped=len(tasks) - len(todo), ran=len(todo),
                             ok=counts["ok"], errors=counts["error"],
                             timeouts=counts["timeout"], crashed=counts["crashed"],
                             wall_time_s=time.monotonic() - t0, out=str(store.root))
        store.log_event("run_end", **{k: v for k, v in
                                      _summary_dict(summary).items() if k != "out"})
        return summary


def _summary_dict(s: RunSummary) -> dict[str, Any]:
    return {f: getattr(s, f) for f in RunSummary.__slots__}
