"""Stand-ins for ``run_scenario_task`` that exercise the runners without simulating.

They are module-level functions so worker processes (spawn, Ray) can import them. Behaviour is
chosen by the planner's params: ``sleep_s`` (work time), ``abort_on`` / ``hang_on`` /
``raise_on`` (a scenario token on which the worker calls ``os.abort()``, sleeps forever, or
raises).
"""

from __future__ import annotations

import hashlib
import os
import time

from llm_assist.experiments.execute import error_row
from llm_assist.experiments.rows import METRIC_COLUMNS, RuntimeStats, ScenarioRow
from llm_assist.experiments.tasks import Task


def _unit(*parts: object) -> float:
    """A deterministic number in [0, 1) from its arguments."""
    h = hashlib.sha256("|".join(map(str, parts)).encode()).digest()
    return int.from_bytes(h[:8], "big") / 2**64


def fake_task(task: Task) -> ScenarioRow:
    """A deterministic row computed from the task's identity (no simulation)."""
    p = task.planner.params
    token = task.scenario.token
    if p.get("abort_on") == token:
        os.abort()
    if p.get("hang_on") == token:
        while True:
            time.sleep(1.0)
    if p.get("raise_on") == token:
        raise RuntimeError("boom")  # escapes: the runner must cope with a task function raising
    started = time.time()
    time.sleep(float(p.get("sleep_s", 0.0)))
    quality = float(p.get("quality", 0.8))
    u = _unit(task.planner.name, sorted(p.items()), task.mode, token, task.seed)
    metrics = {m: float(_unit(m, u) < quality + 0.15) for m in METRIC_COLUMNS}
    metrics["ego_progress_along_expert_route"] = min(1.0, quality + 0.2 * u)
    score = min(1.0, quality + 0.3 * (u - 0.5)) * metrics["no_ego_at_fault_collisions"]
    predicted = tuple(min(1.0, score + 0.1 * _unit(i, u)) for i in range(20))
    return ScenarioRow(
        task_id=task.task_id, experiment=task.experiment, planner=task.planner.label,
        planner_name=task.planner.name, planner_params=p, mode=task.mode,
        scenario_set=task.scenario.set_name, scenario_token=token,
        scenario_type=task.scenario.scenario_type, scenario_digest=task.scenario.digest,
        scenario_path=task.scenario.path, seed=task.seed, status="ok", score=score,
        metrics=metrics, runtime=RuntimeStats(num_steps=20, planner_time_total_s=0.02,
                                              planner_time_mean_s=0.001),
        predicted_scores=predicted, wall_time_s=time.time() - started, started_unix=started,
        finished_unix=time.time(), host="test", pid=os.getpid(),
    )


def safe_fake_task(task: Task) -> ScenarioRow:
    """:func:`fake_task`, with exceptions turned into error rows (as ``run_scenario_task``)."""
    try:
        return fake_task(task)
    except RuntimeError as exc:
        return error_row(task, "error", f"{type(exc).__name__}: {exc}")
