"""PDM-Closed (Dauner et al., CoRL 2023): faithful, parameterisable and vectorised.

The public surface: the planner and its step result, the configuration with its presets, the
LLM parameter record, and the sweep helpers. Stages live in their own modules (``route``,
``observation``, ``idm``, ``proposals``, ``simulation``, ``scorer``, ``brake``).
"""

from __future__ import annotations

from llm_assist.planners.pdm.config import FAITHFUL, FIXED, PRESETS, PDMClosedConfig, PDMQuirks
from llm_assist.planners.pdm.params import PAPER_PROMPT_DEFAULTS, PDMParams
from llm_assist.planners.pdm.planner import PDMClosedPlanner, PDMStepResult, ProposalTable
from llm_assist.planners.pdm.scorer import Scores
from llm_assist.planners.pdm.sweep import PAPER_SWEEP, SweepSpec, evaluate_sweep

__all__ = [
    "FAITHFUL",
    "FIXED",
    "PAPER_PROMPT_DEFAULTS",
    "PAPER_SWEEP",
    "PRESETS",
    "PDMClosedConfig",
    "PDMClosedPlanner",
    "PDMParams",
    "PDMQuirks",
    "PDMStepResult",
    "ProposalTable",
    "Scores",
    "SweepSpec",
    "evaluate_sweep",
]
