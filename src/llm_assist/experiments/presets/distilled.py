"""``distilled``: what teaching the embedded model bought, on seeds the training never saw.

PDM-Closed; the best fixed parameter set (one PDM-Closed configuration for every scenario,
chosen on training seeds: a config change, no LLM); search-assist with the same query budget;
PAR with the raw SmolLM2 (``embedded-base``) and with the taught adapter (``embedded``). The
hard types and the Val14 types, both challenges, seeds from 100. The menu oracle (the best
label per scenario, the upper bound) needs every candidate simulated per scenario and is added
by ``benchmarks/distilled_table.py``, which also prints per-type paired differences.
"""

from __future__ import annotations

from llm_assist.experiments.config import ExperimentConfig, PlannerSpec, ScenarioSetSpec, TableSpec
from llm_assist.experiments.presets.base import Preset

__all__ = ["BEST_FIXED_SET", "DISTILLED_PRESET", "EVAL_SEED"]

EVAL_SEED = 100
"""First evaluation seed (labels and the fixed-set choice use seeds below it)."""

BEST_FIXED_SET = "wide_offsets"
"""The PDM preset of the best fixed set on the training seeds (``benchmarks/distilled_table.py
--stage select`` measures every candidate; see docs/llm_assist.md)."""


def _distilled() -> Preset:
    par = {"preset": "embedded"}
    return Preset(
        name="distilled",
        config=ExperimentConfig(
            name="distilled",
            description="PDM-Closed, the best fixed set, search-assist, PAR with the raw and the "
                        "taught embedded model, on unseen seeds (hard + Val14 types).",
            planners=(
                PlannerSpec("pdm_closed", label="PDM-Closed"),
                PlannerSpec("pdm_closed", label="PDM-Closed, best fixed set",
                            params={"preset": BEST_FIXED_SET}),
                PlannerSpec("search_assist", label="Search-assist",
                            params={"preset": "embedded"}),
                PlannerSpec("llm_assist_par", label="PAR, base model", params=par,
                            llm="embedded-base"),
                PlannerSpec("llm_assist_par", label="PAR, taught model", params=par,
                            llm="embedded"),
                PlannerSpec("llm_assist_par", label="PAR, taught model, best fixed set",
                            params={**par, "pdm_preset": BEST_FIXED_SET}, llm="embedded"),
            ),
            modes=("nonreactive", "reactive"),
            scenarios=(
                ScenarioSetSpec(kind="builtin", subset="hard", seed=EVAL_SEED, per_type=4),
                ScenarioSetSpec(kind="builtin", suite="val14", seed=EVAL_SEED, per_type=1),
            ),
            table=TableSpec("Teaching the embedded model (unseen seeds)", "Method",
                            baseline="PDM-Closed"),
        ),
        paper_table="none (the paper reports no small-model results)",
    )


DISTILLED_PRESET = _distilled()
