"""The paper's tables and ablations (and our controls) as presets.

Planner parameters are the registry factories' keywords (``planners.registry``): PDM-Closed
takes ``sweep`` / ``params`` / ``preset``; the LLM-Assist planners take ``config`` (fields of
``planners.assist.AssistConfig``: ``max_queries``, ``temperature``, ``llm_controls_brake``,
...), built by the ``_par`` / ``_unc`` / ``_search`` helpers below.

Scenarios: the paper runs nuPlan's Val14 (1,114 scenarios of 14 types); the presets run the
built-in procedural suite (14 types x 20 by default) unless a config points at a folder of
converted nuPlan scenarios. Numbers are therefore comparable in their *direction* and rough
size, not digit by digit; the paper's own values are kept in each preset's ``reference``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

from llm_assist.experiments.config import (
    ExperimentConfig,
    LLMSpec,
    Mode,
    PlannerSpec,
    ScenarioSetSpec,
    TableSpec,
)
from llm_assist.experiments.presets.base import Preset, ReferenceRow
from llm_assist.experiments.presets.calibration import CALIBRATION_PRESETS
from llm_assist.experiments.presets.distilled import DISTILLED_PRESET

__all__ = ["PRESETS", "architecture_preset"]

NR: Mode = "nonreactive"
R: Mode = "reactive"
_BOTH: tuple[Mode, ...] = (NR, R)
_DEFAULT_SUITE = (ScenarioSetSpec(kind="builtin", subset="default"),)

# Paper defaults: main results query the LLM up to 4 times per step; ablations once.
_MAIN_QUERIES = 4
_ABLATION_QUERIES = 1


def _pdm(label: str = "PDM-Closed", **params: Any) -> PlannerSpec:
    return PlannerSpec("pdm_closed", label=label, params=params)


def _assist(name: str, label: str, queries: int, llm: str | None, **config: Any) -> PlannerSpec:
    return PlannerSpec(name, label=label, params={"config": {"max_queries": queries, **config}},
                       llm=llm)


def _par(label: str = "LLM-Assist PAR", *, queries: int = _MAIN_QUERIES, llm: str | None = None,
         **config: Any) -> PlannerSpec:
    return _assist("llm_assist_par", label, queries, llm, **config)


def _unc(label: str = "LLM-Assist UNC", *, queries: int = _MAIN_QUERIES, llm: str | None = None,
         **config: Any) -> PlannerSpec:
    return _assist("llm_assist_unc", label, queries, llm, **config)


def _search(label: str = "Search-Assist (control)", *, queries: int = _MAIN_QUERIES,
            **config: Any) -> PlannerSpec:
    return _assist("search_assist", label, queries, None, **config)


def _ref(mode: str, label: str, *values: float) -> ReferenceRow:
    assert len(values) == 8
    return ReferenceRow(mode, label, values)


# ------------------------------------------------------------------------------------ presets
def _main() -> Preset:
    return Preset(
        name="main",
        config=ExperimentConfig(
            name="main",
            description="PDM-Closed vs LLM-Assist UNC vs PAR (up to 4 queries per step), both "
                        "closed-loop challenges; the search-assist control beside PAR.",
            planners=(_pdm(), _unc(), _par(), _search()),
            modes=_BOTH, scenarios=_DEFAULT_SUITE,
            table=TableSpec("LLM-Assist vs PDM-Closed (the paper's Table 1)", "Method",
                            baseline="PDM-Closed"),
        ),
        paper_table="Table tab:nuplan (main results, Val14)",
        reference=(
            _ref(NR, "PDMClosed", 92.51, 98.05, 93.11, 99.55, 95.19, 91.75, 99.83, 99.95),
            _ref(NR, "GPT-3-Assist UNC", 90.11, 96.19, 92.55, 98.91, 93.37, 91.05, 99.83, 99.91),
            _ref(NR, "GPT-3-Assist PAR", 93.05, 98.31, 93.69, 99.54, 95.61, 92.16, 99.83, 99.95),
            _ref(R, "PDMClosed", 91.79, 97.91, 93.29, 99.37, 94.65, 89.92, 99.83, 99.95),
            _ref(R, "GPT-3-Assist UNC", 90.32, 96.82, 93.10, 98.73, 92.92, 89.01, 99.83, 99.86),
            _ref(R, "GPT-3-Assist PAR", 92.20, 98.18, 93.62, 99.64, 94.72, 90.07, 99.83, 99.95),
        ),
        notes="Search-Assist is ours (same trigger and query budget, parameters from a seeded "
              "schedule instead of an LLM): it separates the LLM's reasoning from extra search.",
    )


def _proposals() -> Preset:
    return Preset(
        name="proposals",
        config=ExperimentConfig(
            name="proposals",
            description="PDM-Closed with its 15 proposals vs the 8505-proposal sweep.",
            planners=(_pdm("15"), _pdm("8505", sweep="paper_8505")),
            modes=(NR,), scenarios=_DEFAULT_SUITE,
            table=TableSpec("Number of PDM-Closed proposals (the paper's Table 2)",
                            "# Proposals", baseline="15"),
        ),
        paper_table="Table tab:sweep",
        reference=(
            _ref(NR, "15", 92.51, 98.05, 93.11, 99.55, 95.19, 91.75, 99.83, 99.95),
            _ref(NR, "8505", 77.78, 91.92, 62.89, 98.64, 78.68, 95.60, 99.78, 99.36),
        ),
    )


def _queries() -> Preset:
    return Preset(
        name="queries",
        config=ExperimentConfig(
            name="queries",
            description="LLM queries per step 0 (= PDM-Closed) / 1 / 2 / 4, PAR.",
            planners=(_pdm("0"), _par("1", queries=1), _par("2", queries=2),
                      _par("4", queries=4)),
            modes=_BOTH, scenarios=_DEFAULT_SUITE,
            table=TableSpec("LLM queries per step (the paper's supplementary table)", "Queries",
                            baseline="0"),
        ),
        paper_table="Table tab:num_rec (supplement)",
        reference=(
            _ref(NR, "0", 92.51, 98.05, 93.11, 99.55, 95.19, 91.75, 99.83, 99.95),
            _ref(NR, "1", 92.52, 98.32, 92.92, 99.55, 95.74, 91.16, 99.83, 99.95),
            _ref(NR, "2", 92.82, 98.41, 93.47, 99.27, 95.10, 92.12, 99.83, 99.95),
            _ref(NR, "4", 93.05, 98.31, 93.69, 99.54, 95.61, 92.16, 99.83, 99.95),
            _ref(R, "0", 91.79, 97.91, 93.29, 99.37, 94.65, 89.92, 99.83, 99.95),
            _ref(R, "1", 92.16, 97.96, 94.10, 99.46, 92.82, 90.34, 99.83, 99.91),
            _ref(R, "2", 92.18, 98.00, 93.81, 99.45, 95.36, 90.10, 99.83, 99.95),
            _ref(R, "4", 92.20, 98.18, 93.62, 99.64, 94.72, 90.07, 99.83, 99.95),
        ),
    )


TEMPERATURES = (0.2, 0.6, 1.0, 1.2, 1.4, 1.6, 2.0)


def _temperature() -> Preset:
    return Preset(
        name="temperature",
        config=ExperimentConfig(
            name="temperature",
            description="Sampling temperature of the LLM (PAR, one query per step), reactive.",
            planners=tuple(_par(f"{t:.1f}", queries=_ABLATION_QUERIES, temperature=t)
                           for t in TEMPERATURES),
            modes=(R,), scenarios=_DEFAULT_SUITE, seeds=(0, 1, 2),
            table=TableSpec("LLM temperature (the paper's Table 5)", "Temp", baseline="1.0"),
        ),
        paper_table="Table tab:temp",
        reference=tuple(_ref(R, f"{t:.1f}", *v) for t, v in zip(TEMPERATURES, (
            (91.91, 98.00, 94.28, 99.27, 92.29, 90.31, 99.83, 99.95),
            (92.01, 98.00, 93.90, 99.54, 93.35, 90.16, 99.83, 99.82),
            (92.16, 97.96, 94.10, 99.46, 92.82, 90.34, 99.83, 99.91),
            (92.21, 98.05, 93.82, 99.64, 93.45, 90.20, 99.83, 99.91),
            (92.24, 98.02, 94.01, 99.35, 93.82, 90.71, 99.81, 99.91),
            (92.14, 98.04, 93.72, 99.36, 94.90, 90.11, 99.83, 99.95),
            (92.05, 98.00, 93.63, 99.27, 94.54, 90.19, 99.83, 99.95),
        ), strict=True)),
        notes="The paper's text says the temperature sweep used UNC, its table caption says "
              "PAR; we follow the table.",
    )


def _brake() -> Preset:
    return Preset(
        name="brake",
        config=ExperimentConfig(
            name="brake",
            description="Whether the LLM may control PDM's emergency brake (PAR, one query).",
            planners=(_par("×", queries=_ABLATION_QUERIES, llm_controls_brake=False),
                      _par("✓", queries=_ABLATION_QUERIES, llm_controls_brake=True)),
            modes=(R,), scenarios=_DEFAULT_SUITE,
            table=TableSpec("LLM control over the emergency brake (the paper's Table 4)",
                            "Brake", baseline="×"),
        ),
        paper_table="Table tab:brake",
        reference=(
            _ref(R, "×", 91.85, 97.81, 93.99, 99.36, 92.99, 90.40, 99.83, 99.91),
            _ref(R, "✓", 92.16, 97.96, 94.10, 99.46, 92.82, 90.34, 99.83, 99.91),
        ),
    )


def architecture_preset(backends: Sequence[str] = ("embedded", "scripted")) -> Preset:
    """UNC and PAR (one query) with each of the given LLM presets, reactive.

    Args:
        backends: ``LLMConfig`` preset names (``embedded``, ``openai``, ``vllm``, ...).
    """
    planners = []
    for b in backends:
        planners.append(_unc(f"{b} UNC", queries=_ABLATION_QUERIES, llm=b))
    for b in backends:
        planners.append(_par(f"{b} PAR", queries=_ABLATION_QUERIES, llm=b))
    return Preset(
        name="architecture",
        config=ExperimentConfig(
            name="architecture",
            description="LLM architecture: UNC and PAR with each configured backend, reactive.",
            planners=tuple(planners), modes=(R,), scenarios=_DEFAULT_SUITE,
            table=TableSpec("LLM architecture (the paper's Table 6)", "Architecture"),
        ),
        paper_table="Table tab:gpt3vs4",
        reference=(
            _ref(R, "GPT-3-Assist UNC", 90.32, 96.82, 93.10, 98.73, 92.92, 89.01, 99.83, 99.86),
            _ref(R, "GPT-4-Assist UNC", 90.46, 96.68, 93.19, 98.73, 94.55, 89.32, 99.83, 99.86),
            _ref(R, "GPT-3-Assist PAR", 92.16, 97.96, 94.10, 99.46, 92.82, 90.34, 99.83, 99.91),
            _ref(R, "GPT-4-Assist PAR", 91.11, 97.91, 93.74, 99.36, 95.55, 88.94, 99.83, 99.77),
        ),
        notes="Pass other backends in a config file: planners with llm = \"openai\", ...",
    )


def _llm_only() -> Preset:
    return Preset(
        name="llm_only",
        config=ExperimentConfig(
            name="llm_only",
            description="The LLM as the only planner (UNC prompt every step) vs PAR, on a "
                        "140-scenario subset (10 per type).",
            planners=(PlannerSpec("llm_only", label="LLM only", params={"config": {}}),
                      _par(queries=_ABLATION_QUERIES)),
            modes=_BOTH, scenarios=(ScenarioSetSpec(kind="builtin", per_type=10),),
            table=TableSpec("LLM-only vs LLM-Assist (the paper's Table 3)", "Method",
                            baseline="LLM only"),
        ),
        paper_table="Table tab:nuplan-100 (140-scenario subset)",
        reference=(
            _ref(NR, "GPT-3", 18.08, 63.04, 60.14, 78.26, 57.97, 31.30, 99.93, 98.91),
            _ref(NR, "GPT-3-Assist PAR", 94.80, 100.00, 94.89, 100.00, 97.81, 90.18, 99.86,
                 99.64),
            _ref(R, "GPT-3", 22.33, 75.18, 73.72, 81.02, 56.93, 31.77, 99.96, 100.00),
            _ref(R, "GPT-3-Assist PAR", 92.82, 98.55, 97.10, 99.28, 94.20, 89.15, 99.86, 99.28),
        ),
    )


def _roc() -> Preset:
    return Preset(
        name="roc",
        config=ExperimentConfig(
            name="roc",
            description="PDM-Closed, reactive: its minimum predicted score per scenario vs the "
                        "actual score (the paper's Fig. 2).",
            planners=(_pdm(),), modes=(R,), scenarios=_DEFAULT_SUITE,
            table=TableSpec("PDM-Closed (for the ROC of its predicted scores)", "Method"),
        ),
        paper_table="Figure fig:pdm_classifier",
    )


def _hard() -> Preset:
    return Preset(
        name="hard",
        config=ExperimentConfig(
            name="hard",
            description="The long-tail set where PDM-Closed with default parameters struggles.",
            planners=(_pdm(), _par(), _search()),
            modes=_BOTH, scenarios=(ScenarioSetSpec(kind="builtin", subset="hard"),),
            table=TableSpec("Hard long-tail scenarios (ours)", "Method", baseline="PDM-Closed"),
        ),
        paper_table="(ours: the qualitative cases of the paper's figures)",
    )


def _baselines() -> Preset:
    return Preset(
        name="baselines",
        config=ExperimentConfig(
            name="baselines",
            description="Log replay, IDM and constant velocity: the sanity floor and ceiling.",
            planners=(PlannerSpec("log_replay", label="Log replay"),
                      PlannerSpec("idm", label="IDM"),
                      PlannerSpec("constant_velocity", label="Constant velocity")),
            modes=_BOTH, scenarios=_DEFAULT_SUITE,
            table=TableSpec("Rule-based baselines", "Method", baseline="IDM"),
        ),
        paper_table="(ours: sanity baselines)",
    )


def _smoke() -> Preset:
    return Preset(
        name="smoke",
        config=ExperimentConfig(
            name="smoke",
            description="A few-minute end-to-end check: PDM-Closed and PAR with the scripted "
                        "LLM on three scenarios (one of them from the hard set).",
            planners=(_pdm(), _par()),
            modes=_BOTH, scenarios=(ScenarioSetSpec(
                kind="builtin", subset="all", per_type=1,
                types=("stopping_with_lead", "starting_left_turn", "hard_cones_intruding_lane")),),
            llm=LLMSpec(preset="scripted"),
            table=TableSpec("Smoke test", "Method", baseline="PDM-Closed"),
        ),
        paper_table="(ours: smoke test)",
    )


PRESETS: Mapping[str, Preset] = MappingProxyType({
    p.name: p for p in (_main(), _proposals(), _queries(), _temperature(), _brake(),
                        architecture_preset(), _llm_only(), _roc(), _hard(), _baselines(),
                        _smoke(), *CALIBRATION_PRESETS, DISTILLED_PRESET)
})
"""Every preset by name."""
