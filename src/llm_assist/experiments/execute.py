"""``run_scenario_task``: build the planner, simulate, evaluate, account — one task, one row.

This is the seam between the experiments layer and everything below it; the runners (local
pool, Ray) only ever call this function. It never raises for a failing planner, scenario or
metric: the failure becomes an ``error`` row. (Timeouts and crashed workers are the runner's
job, since they can only be seen from outside the process.)
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from typing import Any

from llm_assist.core.heap import freeze_long_lived
from llm_assist.core.jsonio import to_json_data, write_jsonl
from llm_assist.experiments import accounting, adapters
from llm_assist.experiments.config import ConfigError
from llm_assist.experiments.rows import RuntimeStats, ScenarioRow, Status
from llm_assist.experiments.tasks import Task

__all__ = ["error_row", "run_scenario_task"]

_MAX_ERROR_CHARS = 4000


def error_row(task: Task, status: Status, error: str, *, started_unix: float | None = None,
              wall_time_s: float = 0.0, host: str = "", pid: int = 0) -> ScenarioRow:
    """A row for a task that produced no evaluation."""
    now = time.time()
    return ScenarioRow(
        task_id=task.task_id, experiment=task.experiment, planner=task.planner.label,
        planner_name=task.planner.name, planner_params=task.planner.params, mode=task.mode,
        scenario_set=task.scenario.set_name, scenario_token=task.scenario.token,
        scenario_type=task.scenario.scenario_type, scenario_digest=task.scenario.digest,
        scenario_path=task.scenario.path, seed=task.seed, status=status,
        error=error[-_MAX_ERROR_CHARS:],
        wall_time_s=wall_time_s, started_unix=started_unix if started_unix else now - wall_time_s,
        finished_unix=now, host=host or socket.gethostname(), pid=pid or os.getpid(),
    )


def run_scenario_task(task: Task) -> ScenarioRow:
    """Run one task to a result row (an ``error`` row if anything below fails).

    After a process's first task its long-lived objects are frozen out of the garbage
    collector's scans (:func:`~llm_assist.core.heap.freeze_long_lived`).
    """
    try:
        return _run_scenario_task(task)
    finally:
        freeze_long_lived()


def _run_scenario_task(task: Task) -> ScenarioRow:
    started = time.time()
    t0 = time.perf_counter()
    host, pid = socket.gethostname(), os.getpid()
    stage = "loading the scenario"
    try:
        scenario = adapters.load_scenario(task.scenario.path)
        stage = "building the planner"
        planner = adapters.build_planner(task.planner, llm=task.llm, seed=task.seed)
        stage = "simulating"
        t_sim = time.perf_counter()
        history, sim_error = adapters.simulate(scenario, planner, task.mode)
        sim_time = time.perf_counter() - t_sim
        reports = list(history.planner_reports)
        if task.log_path is not None:
            _write_log(task, history.time_us, reports, sim_error)
        if task.history_path is not None:
            stage = "saving the history"
            adapters.save_history(history, task.history_path, scenario)
        runtime = accounting.runtime_stats(history.planner_runtime_s, reports,
                                           sim_time_s=sim_time)
        common: dict[str, Any] = {
            "predicted_scores": tuple(accounting.predicted_scores(reports)),
            "llm_triggers": accounting.triggers(reports),
        }
        if sim_error is not None:
            return _row(task, "error", f"simulation stopped: {sim_error}", runtime, started,
                        t0, host, pid, **common)
        stage = "evaluating"
        t_ev = time.perf_counter()
        try:
            ev = adapters.evaluate(history, scenario)
        except Exception as exc:  # keep the run's accounting; only the metrics are missing
            return _row(task, "error", f"evaluating: {type(exc).__name__}: {exc}", runtime,
                        started, t0, host, pid, **common)
        eval_time = time.perf_counter() - t_ev
        runtime = _with(runtime, eval_time_s=eval_time)
        return _row(task, "ok", None, runtime, started, t0, host, pid, score=ev.score,
                    metrics=ev.metric_scores, details=dict(ev.details), **common)
    except Exception as exc:
        # Configuration mistakes speak for themselves; anything else keeps its traceback.
        tb = "" if isinstance(exc, ConfigError) else "\n" + traceback.format_exc(limit=8)
        return error_row(task, "error", f"{stage}: {type(exc).__name__}: {exc}{tb}",
                         started_unix=started, wall_time_s=time.perf_counter() - t0,
                         host=host, pid=pid)


def _with(rt: RuntimeStats, **changes: Any) -> RuntimeStats:
    import dataclasses

    return dataclasses.replace(rt, **changes)


def _row(task: Task, status: Status, error: str | None, runtime: RuntimeStats, started: float,
         t0: float, host: str, pid: int, **fields: Any) -> ScenarioRow:
    return ScenarioRow(
        task_id=task.task_id, experiment=task.experiment, planner=task.planner.label,
        planner_name=task.planner.name, planner_params=task.planner.params, mode=task.mode,
        scenario_set=task.scenario.set_name, scenario_token=task.scenario.token,
        scenario_type=task.scenario.scenario_type, scenario_digest=task.scenario.digest,
        scenario_path=task.scenario.path, seed=task.seed, status=status, error=error,
        runtime=runtime,
        wall_time_s=time.perf_counter() - t0, started_unix=started, finished_unix=time.time(),
        host=host, pid=pid, **fields,
    )


def _write_log(task: Task, time_us: Any, reports: list[Any], error: str | None) -> None:
    """The task's JSONL log: one line per LLM request (nothing if the planner made none)."""
    assert task.log_path is not None
    entries = list(accounting.llm_log_entries(reports, list(time_us)))
    if not entries and error is None:
        return
    header = {"task_id": task.task_id, "planner": task.planner.label, "mode": task.mode,
              "scenario_token": task.scenario.token, "seed": task.seed, "error": error}
    write_jsonl(task.log_path, [to_json_data({"header": header}), *map(to_json_data, entries)])
