"""One result row per (planner, mode, scenario, seed): metric scores plus runtime accounting.

Rows are flat records with a fixed Parquet schema (:data:`SCHEMA`), so one-row part files from
many workers concatenate without schema drift. Everything variable-shaped (metric statistics,
LLM trigger counts) goes into JSON string columns.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

import pyarrow as pa

from llm_assist.core.jsonio import dumps, finite_or_none, to_json_data
from llm_assist.metrics.tables import PAPER_COLUMNS as _METRIC_PAPER_COLUMNS

__all__ = [
    "METRIC_COLUMNS",
    "PAPER_COLUMNS",
    "SCHEMA",
    "STATUSES",
    "RuntimeStats",
    "ScenarioRow",
    "Status",
]

Status: TypeAlias = Literal["ok", "error", "timeout", "crashed"]
STATUSES: tuple[Status, ...] = ("ok", "error", "timeout", "crashed")

METRIC_COLUMNS: tuple[str, ...] = (
    "no_ego_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_is_making_progress",
    "time_to_collision_within_bound",
    "speed_limit_compliance",
    "ego_progress_along_expert_route",
    "ego_is_comfortable",
)
"""The nuPlan closed-loop metrics that enter the scenario score (one column each, in [0, 1])."""

PAPER_COLUMNS: tuple[tuple[str, str], ...] = tuple(
    (title, "score" if metric is None else metric) for title, metric in _METRIC_PAPER_COLUMNS)
"""The paper's table columns (header, row column; shown x100): the one definition in
:data:`llm_assist.metrics.tables.PAPER_COLUMNS`, with the scenario score's row column."""


@dataclass(frozen=True, slots=True)
class RuntimeStats:
    """Where the time of one scenario went, and what the LLM cost.

    Attributes:
        num_steps: Planner calls (simulated samples H).
        planner_time_total_s: Sum of planner wall time [s].
        planner_time_mean_s: Mean planner time per step [s].
        planner_time_p50_s: Median planner time per step [s].
        planner_time_p95_s: 95th percentile planner time per step [s].
        planner_time_max_s: Slowest step [s].
        llm_requests: LLM requests sent (each may ask for several completions).
        llm_steps: Steps on which the LLM was invoked.
        llm_call_rate: ``llm_steps / num_steps``.
        llm_queries_per_call: Mean requests per invoked step.
        llm_failures: Requests whose reply failed (timeout, parse error, out of range, ...).
        llm_time_s: Total LLM latency [s].
        llm_time_per_step_s: ``llm_time_s / num_steps`` [s].
        llm_latency_p50_s: Median latency of one request [s].
        llm_latency_p95_s: 95th percentile latency of one request [s].
        prompt_tokens: Prompt tokens over all requests.
        completion_tokens: Completion tokens over all requests.
        sim_time_s: Wall time of the simulation including the planner [s].
        eval_time_s: Wall time of the metrics [s].
    """

    num_steps: int = 0
    planner_time_total_s: float = 0.0
    planner_time_mean_s: float = 0.0
    planner_time_p50_s: float = 0.0
    planner_time_p95_s: float = 0.0
    planner_time_max_s: float = 0.0
    llm_requests: int = 0
    llm_steps: int = 0
    llm_call_rate: float = 0.0
    llm_queries_per_call: float = 0.0
    llm_failures: int = 0
    llm_time_s: float = 0.0
    llm_time_per_step_s: float = 0.0
    llm_latency_p50_s: float = 0.0
    llm_latency_p95_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    sim_time_s: float = 0.0
    eval_time_s: float = 0.0


_RUNTIME_FIELDS = tuple(f.name for f in dataclasses.fields(RuntimeStats))


@dataclass(frozen=True, slots=True)
class ScenarioRow:
    """The result of one task.

    Attributes:
        task_id: Content id of the task (planner identity, mode, scenario file digest, seed).
        experiment: Experiment name.
        planner: Planner label.
        planner_name: Registry name or import path.
        planner_params: Planner parameters (JSON values).
        mode: ``nonreactive`` or ``reactive``.
        scenario_set: Scenario set name.
        scenario_token: Scenario token.
        scenario_type: Scenario type.
        scenario_digest: sha256 prefix of the scenario file.
        scenario_path: Where the scenario file was when the task ran.
        seed: Run seed (``None`` for deterministic planners).
        status: ``ok``; ``error`` (the planner or simulation failed); ``timeout``; ``crashed``
            (the worker process died).
        error: What went wrong, or ``None``.
        score: nuPlan scenario score in [0, 1] (``None`` unless evaluated).
        metrics: Score of every scored metric (:data:`METRIC_COLUMNS`) in [0, 1].
        runtime: Runtime accounting.
        predicted_scores: PDM's best predicted proposal score per step (empty for planners
            without a PDM scorer); the ROC of the paper's Fig. 2 uses its minimum.
        llm_triggers: How often each invocation trigger fired.
        details: Metric statistics and other JSON-safe extras.
        wall_time_s: Wall time of the whole task [s].
        started_unix: Start time (Unix seconds).
        finished_unix: End time (Unix seconds).
        host: Machine that ran it.
        pid: Worker process id.
    """

    task_id: str
    experiment: str
    planner: str
    planner_name: str
    planner_params: Mapping[str, Any]
    mode: str
    scenario_set: str
    scenario_token: str
    scenario_type: str
    scenario_digest: str
    seed: int | None
    status: Status
    scenario_path: str = ""
    error: str | None = None
    score: float | None = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    runtime: RuntimeStats = RuntimeStats()
    predicted_scores: Sequence[float] = ()
    llm_triggers: Mapping[str, int] = field(default_factory=dict)
    details: Mapping[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    started_unix: float = 0.0
    finished_unix: float = 0.0
    host: str = ""
    pid: int = 0

    @property
    def ok(self) -> bool:
        """Whether the scenario was simulated and evaluated."""
        return self.status == "ok"

    @property
    def min_predicted_score(self) -> float | None:
        """Minimum of :attr:`predicted_scores`, or ``None``."""
        return min(self.predicted_scores) if self.predicted_scores else None

    def to_record(self) -> dict[str, Any]:
        """The flat dict of one Parquet row (see :data:`SCHEMA`)."""
        rec: dict[str, Any] = {
            "task_id": self.task_id,
            "experiment": self.experiment,
            "planner": self.planner,
            "planner_name": self.planner_name,
            "planner_params": dumps(self.planner_params, sort_keys=True),
            "mode": self.mode,
            "scenario_set": self.scenario_set,
            "scenario_token": self.scenario_token,
            "scenario_type": self.scenario_type,
            "scenario_digest": self.scenario_digest,
            "scenario_path": self.scenario_path,
            "seed": self.seed,
            "status": self.status,
            "error": self.error,
            "score": finite_or_none(self.score),
        }
        for m in METRIC_COLUMNS:
            rec[m] = finite_or_none(self.metrics.get(m))
        for f in _RUNTIME_FIELDS:
            rec[f] = getattr(self.runtime, f)
        rec["predicted_scores"] = [float(x) for x in self.predicted_scores]
        rec["min_predicted_score"] = finite_or_none(self.min_predicted_score)
        rec["llm_triggers"] = dumps(to_json_data(dict(self.llm_triggers)), sort_keys=True)
        rec["details"] = dumps(to_json_data(self.details), sort_keys=True)
        rec["wall_time_s"] = self.wall_time_s
        rec["started_unix"] = self.started_unix
        rec["finished_unix"] = self.finished_unix
        rec["host"] = self.host
        rec["pid"] = self.pid
        return rec

    @staticmethod
    def from_record(rec: Mapping[str, Any]) -> ScenarioRow:
        """Inverse of :meth:`to_record`."""
        runtime = RuntimeStats(**{f: rec[f] for f in _RUNTIME_FIELDS})
        metrics = {m: float(rec[m]) for m in METRIC_COLUMNS if rec.get(m) is not None}
        return ScenarioRow(
            task_id=rec["task_id"], experiment=rec["experiment"], planner=rec["planner"],
            planner_name=rec["planner_name"], planner_params=json.loads(rec["planner_params"]),
            mode=rec["mode"], scenario_set=rec["scenario_set"],
            scenario_token=rec["scenario_token"], scenario_type=rec["scenario_type"],
            scenario_digest=rec["scenario_digest"], scenario_path=rec["scenario_path"] or "",
            seed=rec["seed"], status=rec["status"],
            error=rec["error"], score=rec["score"], metrics=metrics, runtime=runtime,
            predicted_scores=tuple(rec["predicted_scores"] or ()),
            llm_triggers=json.loads(rec["llm_triggers"]), details=json.loads(rec["details"]),
            wall_time_s=rec["wall_time_s"], started_unix=rec["started_unix"],
            finished_unix=rec["finished_unix"], host=rec["host"], pid=rec["pid"],
        )


def _schema() -> pa.Schema:
    f64, i64, s = pa.float64(), pa.int64(), pa.string()
    cols: list[pa.Field] = [
        pa.field("task_id", s, nullable=False),
        pa.field("experiment", s),
        pa.field("planner", s),
        pa.field("planner_name", s),
        pa.field("planner_params", s),
        pa.field("mode", s),
        pa.field("scenario_set", s),
        pa.field("scenario_token", s),
        pa.field("scenario_type", s),
        pa.field("scenario_digest", s),
        pa.field("scenario_path", s),
        pa.field("seed", i64),
        pa.field("status", s),
        pa.field("error", s),
        pa.field("score", f64),
    ]
    cols += [pa.field(m, f64) for m in METRIC_COLUMNS]
    for f in dataclasses.fields(RuntimeStats):
        cols.append(pa.field(f.name, i64 if f.type in ("int", int) else f64))
    cols += [
        pa.field("predicted_scores", pa.list_(pa.float32())),
        pa.field("min_predicted_score", f64),
        pa.field("llm_triggers", s),
        pa.field("details", s),
        pa.field("wall_time_s", f64),
        pa.field("started_unix", f64),
        pa.field("finished_unix", f64),
        pa.field("host", s),
        pa.field("pid", i64),
    ]
    return pa.schema(cols, metadata={"format": "llm-assist-results", "version": "1"})


SCHEMA: pa.Schema = _schema()
"""Parquet schema of the results (``format = llm-assist-results``, version 1)."""
