"""Ours vs published: the calibration table of a built-in suite, from a results folder's rows.

One row per (planner, mode) with our mean of every paper column (x100) and the published
value under it, the distance of our score from the published CLS and whether it is within the
+-3 point target; then PDM-Closed's score per scenario type, and any interPlan extra metrics
(``details["interplan"]`` of a row) beside the nuPlan score.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from llm_assist.experiments.rows import PAPER_COLUMNS, ScenarioRow

__all__ = ["TARGET_POINTS", "calibration_markdown", "mean_columns"]

TARGET_POINTS = 3.0
"""The calibration target: each planner's score within this many points of the published one."""


def _mean(xs: Sequence[float]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


def mean_columns(rows: Sequence[ScenarioRow]) -> dict[str, float]:
    """Mean (x100) of every paper column over the successful rows."""
    ok = [r for r in rows if r.ok and r.score is not None]
    out = {"score": 100 * _mean([float(r.score) for r in ok if r.score is not None])}
    for _, key in PAPER_COLUMNS[1:]:
        out[key] = 100 * _mean([r.metrics[key] for r in ok if key in r.metrics])
    out["n"] = float(len(ok))
    return out


def _fmt(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.1f}"


def _signed(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:+.1f}"


def calibration_markdown(
    rows: Sequence[ScenarioRow],
    published: Mapping[tuple[str, str], Sequence[float]],
    published_score: Mapping[tuple[str, str], float],
    *,
    planners: Sequence[str] = (),
) -> str:
    """The calibration table as Markdown (see the module docstring)."""
    groups: dict[tuple[str, str], list[ScenarioRow]] = defaultdict(list)
    for r in rows:
        groups[(r.planner, r.mode)].append(r)
    order = list(planners) or sorted({p for p, _ in groups})
    heads = [h for h, _ in PAPER_COLUMNS]
    lines = ["| planner | mode | N | " + " | ".join(heads) + " | target | Δ | met |",
             "|---|---|---|" + "---|" * len(heads) + "---|---|---|"]
    for planner in order:
        for mode in ("nonreactive", "reactive"):
            if (planner, mode) not in groups:
                continue
            ours = mean_columns(groups[(planner, mode)])
            vals = [ours[k] for _, k in PAPER_COLUMNS]
            target = published_score.get((planner, mode), math.nan)
            delta = vals[0] - target
            met = "–" if math.isnan(delta) else ("yes" if abs(delta) <= TARGET_POINTS else "no")
            mode_s = "NR" if mode == "nonreactive" else "R"
            lines.append(f"| {planner} | {mode_s} | {int(ours['n'])} | "
                         + " | ".join(_fmt(v) for v in vals)
                         + f" | {_fmt(target)} | {_signed(delta)} | {met} |")
            pub = published.get((planner, mode))
            if pub is not None:
                lines.append(f"| *published* | {mode_s} | | "
                             + " | ".join(_fmt(float(v)) for v in pub) + " | | | |")
    lines += ["", *_per_type(groups, order), *_extra(groups, order)]
    return "\n".join(lines).rstrip() + "\n"


def _per_type(groups: Mapping[tuple[str, str], list[ScenarioRow]], order: Sequence[str]
              ) -> list[str]:
    """Score per scenario type (x100), one column per (planner, mode)."""
    cols = [(p, m) for p in order for m in ("nonreactive", "reactive") if (p, m) in groups]
    types = sorted({r.scenario_type for rs in groups.values() for r in rs})
    if not cols or not types:
        return []
    out = ["| type | " + " | ".join(f"{p} {'NR' if m == 'nonreactive' else 'R'}"
                                     for p, m in cols) + " |",
           "|---|" + "---|" * len(cols)]
    for t in types:
        cells = []
        for key in cols:
            xs = [float(r.score) for r in groups[key] if r.ok and r.scenario_type == t
                  and r.score is not None]
            cells.append(_fmt(100 * _mean(xs)))
        out.append(f"| {t} | " + " | ".join(cells) + " |")
    return [*out, ""]


def _extra(groups: Mapping[tuple[str, str], list[ScenarioRow]], order: Sequence[str]
           ) -> list[str]:
    """Means of the interPlan extra metrics (x100) where rows carry them."""
    names: set[str] = set()
    for rs in groups.values():
        for r in rs:
            extra: Any = r.details.get("interplan") or {}
            names |= set(extra)
    if not names:
        return []
    ordered = sorted(names)
    out = ["| planner | mode | " + " | ".join(ordered) + " |",
           "|---|---|" + "---|" * len(ordered)]
    for planner in order:
        for mode in ("nonreactive", "reactive"):
            rs = [r for r in groups.get((planner, mode), []) if r.ok]
            if not rs:
                continue
            cells = []
            for n in ordered:
                xs = [float(r.details["interplan"][n]) for r in rs
                      if n in (r.details.get("interplan") or {})]
                cells.append(_fmt(100 * _mean(xs)))
            out.append(f"| {planner} | {'NR' if mode == 'nonreactive' else 'R'} | "
                       + " | ".join(cells) + " |")
    return [*out, ""]
