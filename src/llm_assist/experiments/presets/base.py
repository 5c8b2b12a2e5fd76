"""The preset record: an experiment config, its table layout, and the paper's numbers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from llm_assist.experiments.config import ExperimentConfig
from llm_assist.experiments.rows import PAPER_COLUMNS

__all__ = ["Preset", "ReferenceRow", "reference_records"]


@dataclass(frozen=True, slots=True)
class ReferenceRow:
    """One row of a table as printed in the paper (nuPlan Val14), x100.

    Attributes:
        mode: ``nonreactive`` / ``reactive``.
        label: The paper's row label.
        values: Score, Collisions, TTC, Drivable, Comfort, Progress, Speed Limit, Direction.
    """

    mode: str
    label: str
    values: tuple[float, float, float, float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class Preset:
    """A named experiment.

    Attributes:
        name: Preset name (``--config NAME``).
        config: The experiment.
        paper_table: Which table or figure of the paper it reproduces.
        reference: The paper's rows of that table.
        notes: What differs from the paper's setup.
    """

    name: str
    config: ExperimentConfig
    paper_table: str
    reference: tuple[ReferenceRow, ...] = ()
    notes: str = ""


def reference_records(rows: Sequence[ReferenceRow]) -> list[dict[str, Any]]:
    """The paper's rows as result-like records (values / 100), for the table builder."""
    out = []
    for i, r in enumerate(rows):
        rec: dict[str, Any] = {"planner": r.label, "mode": r.mode, "status": "ok",
                               "scenario_set": "paper", "scenario_token": f"ref-{i}",
                               "seed": None, "scenario_type": "all"}
        for (_, key), v in zip(PAPER_COLUMNS, r.values, strict=True):
            rec[key] = v / 100.0
        out.append(rec)
    return out
