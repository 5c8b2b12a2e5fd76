"""Result tables in the paper's format.

Summary tables have the columns Score, Collisions, TTC, Drivable, Comfort, Progress, Speed
Limit, Direction, every value x100 (two decimals in text output), one row for all scenarios and
one per scenario type. Per-scenario rows carry every metric score and every statistic.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

from llm_assist.metrics.aggregate import Aggregate, GroupSummary
from llm_assist.metrics.evaluate import ScenarioEvaluation

if TYPE_CHECKING:
    from rich.table import Table

PAPER_COLUMNS: tuple[tuple[str, str | None], ...] = (
    ("Score", None),
    ("Collisions", "no_ego_at_fault_collisions"),
    ("TTC", "time_to_collision_within_bound"),
    ("Drivable", "drivable_area_compliance"),
    ("Comfort", "ego_is_comfortable"),
    ("Progress", "ego_progress_along_expert_route"),
    ("Speed Limit", "speed_limit_compliance"),
    ("Direction", "driving_direction_compliance"),
)
"""(column title, metric name) of the paper's tables; Score is the scenario score."""
ALL_ROW = "all"
"""Name of the row over all scenarios."""


def _paper_values(group: GroupSummary) -> list[float]:
    out = []
    for _, metric in PAPER_COLUMNS:
        value = group.score if metric is None else group.metric_scores.get(metric, math.nan)
        out.append(100.0 * value)
    return out


def summary_rows(agg: Aggregate) -> list[dict[str, Any]]:
    """Rows ``{"group", "scenarios", <paper columns> x100}``: all scenarios, then each type."""
    groups = [(ALL_ROW, agg.overall), *agg.per_type.items()]
    rows = []
    for name, group in groups:
        row: dict[str, Any] = {"group": name, "scenarios": group.num_scenarios}
        row.update(zip((t for t, _ in PAPER_COLUMNS), _paper_values(group), strict=True))
        rows.append(row)
    return rows


def _fmt(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"


def summary_markdown(agg: Aggregate, title: str | None = None) -> str:
    """The summary as a Markdown table (values x100, two decimals)."""
    head = ["Scenarios", "n", *(t for t, _ in PAPER_COLUMNS)]
    lines = [] if title is None else [f"## {title}", ""]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|")
    for row in summary_rows(agg):
        cells = [str(row["group"]), str(row["scenarios"])]
        cells += [_fmt(row[t]) for t, _ in PAPER_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_rich_table(agg: Aggregate, title: str | None = None) -> Table:
    """The summary as a ``rich`` table for the console."""
    from rich.table import Table

    table = Table(title=title)
    table.add_column("Scenarios")
    table.add_column("n", justify="right")
    for t, _ in PAPER_COLUMNS:
        table.add_column(t, justify="right")
    for i, row in enumerate(summary_rows(agg)):
        cells = [str(row["group"]), str(row["scenarios"])]
        cells += [_fmt(row[t]) for t, _ in PAPER_COLUMNS]
        table.add_row(*cells, style="bold" if i == 0 else None, end_section=i == 0)
    return table


def _number(value: bool | int | float) -> float:
    return float(value)


def scenario_rows(evaluations: Iterable[ScenarioEvaluation]) -> list[dict[str, Any]]:
    """One flat row per scenario: identity, score, ``<metric>`` scores and
    ``<metric>.<statistic>`` values (additional sub-results as ``<metric>.<sub>.<statistic>``);
    every value a float (booleans as 0 / 1), None where a scenario lacks a column."""
    rows: list[dict[str, Any]] = []
    for e in evaluations:
        row: dict[str, Any] = {"scenario_token": e.scenario_token, "scenario_type": e.scenario_type,
                               "planner_name": e.planner_name, "mode": e.mode, "score": e.score}
        for name, res in e.metrics.items():
            row[name] = None if res.score is None else float(res.score)
            for stat in res.statistics:
                row[f"{name}.{stat.name}"] = _number(stat.value)
            for sub in res.additional:
                for stat in sub.statistics:
                    row[f"{name}.{sub.name}.{stat.name}"] = _number(stat.value)
        rows.append(row)
    columns: list[str] = []
    for row in rows:
        columns.extend(c for c in row if c not in columns)
    return [{c: row.get(c) for c in columns} for row in rows]


def columns_of(rows: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    """Rows to a column dict (keys in first-seen order)."""
    names: list[str] = []
    for row in rows:
        names.extend(c for c in row if c not in names)
    return {c: [row.get(c) for row in rows] for c in names}
