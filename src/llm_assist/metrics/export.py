"""Writing evaluation results: per-scenario Parquet / CSV, the summary table, full JSON."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from llm_assist.core.jsonio import dumps, safe_file_name
from llm_assist.metrics.aggregate import Aggregate, aggregate
from llm_assist.metrics.evaluate import ScenarioEvaluation
from llm_assist.metrics.tables import columns_of, scenario_rows, summary_markdown, summary_rows

SCENARIOS_STEM = "scenarios"
SUMMARY_STEM = "summary"
DETAILS_DIR = "evaluations"


def write_table(rows: Sequence[dict[str, object]], stem: Path) -> list[Path]:
    """Write rows as ``<stem>.parquet`` (pyarrow) and ``<stem>.csv``; returns the paths."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns_of(rows)
    table = pa.table({k: pa.array(v) for k, v in cols.items()})
    parquet = stem.with_suffix(".parquet")
    pq.write_table(table, parquet)
    csv_path = stem.with_suffix(".csv")
    with csv_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(cols))
        for i in range(len(rows)):
            writer.writerow(["" if cols[c][i] is None else cols[c][i] for c in cols])
    return [parquet, csv_path]


def write_results(evaluations: Sequence[ScenarioEvaluation], out_dir: str | Path,
                  *, title: str | None = None, details: bool = True) -> tuple[Aggregate, list[Path]]:
    """Write every output file for a set of evaluations into ``out_dir`` (created).

    Files: ``scenarios.parquet`` / ``.csv`` (one row per scenario, every metric and statistic),
    ``summary.parquet`` / ``.csv`` / ``.md`` (the paper's table, x100, overall and per type) and,
    with ``details``, ``evaluations/<token>.json`` (all statistics and time series).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate(evaluations)
    paths = write_table(scenario_rows(evaluations), out / SCENARIOS_STEM)
    paths += write_table(summary_rows(agg), out / SUMMARY_STEM)
    md = out / f"{SUMMARY_STEM}.md"
    md.write_text(summary_markdown(agg, title))
    paths.append(md)
    if details:
        detail_dir = out / DETAILS_DIR
        detail_dir.mkdir(exist_ok=True)
        for e in evaluations:
            name = safe_file_name(e.scenario_token)
            if len(evaluations) > 1 and any(
                    o is not e and o.scenario_token == e.scenario_token for o in evaluations):
                name = f"{name}.{safe_file_name(e.planner_name)}"
            p = detail_dir / f"{name}.json"
            p.write_text(dumps(e.to_dict(), indent=1))
            paths.append(p)
    return agg, paths
