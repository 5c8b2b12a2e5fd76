"""Presets that measure the built-in suites against published nuPlan numbers.

``calibration``: PDM-Closed, IDM and log replay on the ``val14`` suite in both challenges,
beside the published Val14 scores (``PUBLISHED``); ``interplan``: the same planners on the
interPlan-style long tail, whose published band is PDM-Closed 42 and IDM 31 (interPlan's
README). ``benchmarks/calibration_table.py`` runs either and prints ours vs published.
Tuning of the suite's behaviours uses seeds < 100; the presets report on seed 100 on.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from llm_assist.experiments.config import ExperimentConfig, PlannerSpec, ScenarioSetSpec, TableSpec
from llm_assist.experiments.presets.base import Preset, ReferenceRow

__all__ = ["CALIBRATION_PRESETS", "PUBLISHED", "PUBLISHED_SCORE", "REPORT_SEED"]

NAN = float("nan")
REPORT_SEED = 100
"""First seed of the reporting split (behaviours are tuned on seeds below it)."""

_PLANNERS = (PlannerSpec("pdm_closed", label="PDM-Closed"),
             PlannerSpec("idm", label="IDM"),
             PlannerSpec("log_replay", label="Log replay"))

PUBLISHED: Mapping[tuple[str, str], tuple[float, ...]] = MappingProxyType({
    # Score, Collisions, TTC, Drivable, Comfort, Progress, Speed limit, Direction (x100).
    # PDM-Closed: the LLM-Assist paper's Table 1; IDM and log replay: PLUTO's Table II as
    # transcribed (per-metric, non-reactive only). NaN: not published.
    ("PDM-Closed", "nonreactive"): (92.51, 98.05, 93.11, 99.55, 95.19, 91.75, 99.83, 99.95),
    ("PDM-Closed", "reactive"): (91.79, 97.91, 93.29, 99.37, 94.65, 89.92, 99.83, 99.95),
    ("IDM", "nonreactive"): (79.31, 90.92, 83.49, 94.04, 94.40, 86.16, 97.33, NAN),
    ("IDM", "reactive"): (77.0, NAN, NAN, NAN, NAN, NAN, NAN, NAN),
    ("Log replay", "nonreactive"): (93.68, 98.76, 94.40, 98.07, 99.27, 98.99, 96.47, NAN),
    ("Log replay", "reactive"): (80.0, NAN, NAN, NAN, NAN, NAN, NAN, NAN),
})
"""Published Val14 per-metric values (x100) per (planner label, mode)."""

PUBLISHED_SCORE: Mapping[tuple[str, str], float] = MappingProxyType({
    # The PDM authors' tuplan_garage README (tier A), the targets of the calibration.
    ("PDM-Closed", "nonreactive"): 93.0, ("PDM-Closed", "reactive"): 92.0,
    ("IDM", "nonreactive"): 76.0, ("IDM", "reactive"): 77.0,
    ("Log replay", "nonreactive"): 94.0, ("Log replay", "reactive"): 80.0,
})
"""Published Val14 CLS per (planner label, mode): the +-3 point targets."""

INTERPLAN_SCORE: Mapping[str, float] = MappingProxyType({"PDM-Closed": 42.0, "IDM": 31.0})
"""interPlan's published scores (its README); our target band is PDM-Closed 35-50, IDM below."""


def _calibration() -> Preset:
    rows = tuple(ReferenceRow(mode, label, vals)  # type: ignore[arg-type]
                 for (label, mode), vals in PUBLISHED.items())
    return Preset(
        name="calibration",
        config=ExperimentConfig(
            name="calibration",
            description="PDM-Closed, IDM and log replay on the Val14-calibrated built-in suite "
                        "(seed 100: the reporting split), both closed-loop challenges.",
            planners=_PLANNERS, modes=("nonreactive", "reactive"),
            scenarios=(ScenarioSetSpec(kind="builtin", suite="val14", seed=REPORT_SEED,
                                       per_type=20),),
            table=TableSpec("Built-in val14 suite vs nuPlan Val14", "Method",
                            baseline="PDM-Closed"),
        ),
        paper_table="Val14 (published: LLM-Assist Table 1, PLUTO Table II, tuplan_garage)",
        reference=rows,
        notes="IDM and log-replay reactive rows are published as aggregates only.",
    )


def _interplan() -> Preset:
    return Preset(
        name="interplan",
        config=ExperimentConfig(
            name="interplan",
            description="PDM-Closed, IDM and log replay on the interPlan-style long tail "
                        "(seed 100), both challenges; extra metrics in each row's details.",
            planners=_PLANNERS, modes=("nonreactive", "reactive"),
            scenarios=(ScenarioSetSpec(kind="builtin", suite="interplan", seed=REPORT_SEED,
                                       per_type=10),),
            table=TableSpec("Built-in interplan suite", "Method", baseline="PDM-Closed"),
        ),
        paper_table="interPlan (published: PDM-Closed 42, IDM 31)",
    )


CALIBRATION_PRESETS: tuple[Preset, ...] = (_calibration(), _interplan())
