"""LLM-Assist planners: PDM-Closed assisted by an LLM when its own proposals score low.

* :class:`LLMAssistPAR` (``llm_assist_par``): the LLM sets PDM-Closed's parameters.
* :class:`LLMAssistUNC` (``llm_assist_unc``): the LLM proposes 4 waypoints.
* :class:`LLMOnlyPlanner` (``llm_only``): the LLM plans every step, no PDM (the paper's GPT-3).
* :class:`SearchAssistPlanner` (``search_assist``): PAR's loop with searched parameters.

Settings live in :class:`AssistConfig` (presets ``paper``, ``embedded``, ``improved``).
Replies are parsed by :func:`parse_par_reply` / :func:`parse_unc_reply`, which never execute
anything and never raise. Heavy LLM backends load lazily on the first triggered step. The
registry names map to :func:`make_par`, :func:`make_unc`, :func:`make_llm_only` and
:func:`make_search`; :func:`reasoning_panel` gives ``render`` the text to show per sample.
"""

from __future__ import annotations

from llm_assist.planners.assist.config import PRESETS, AssistConfig, AssistConfigError
from llm_assist.planners.assist.factory import make_llm_only, make_par, make_search, make_unc
from llm_assist.planners.assist.llm_only import LLMOnlyPlanner
from llm_assist.planners.assist.par import LLMAssistPAR
from llm_assist.planners.assist.reasoning_log import (
    reasoning_by_step,
    reasoning_panel,
    reasoning_text,
)
from llm_assist.planners.assist.reply_par import parse_par_reply
from llm_assist.planners.assist.reply_types import (
    ParReply,
    ParseError,
    ParseLimits,
    UncLimits,
    UncReply,
)
from llm_assist.planners.assist.reply_unc import parse_unc_reply
from llm_assist.planners.assist.scene_text import SceneTextConfig, describe_scene, format_scene
from llm_assist.planners.assist.search import SearchAssistPlanner
from llm_assist.planners.assist.trigger import Trigger, TriggerConfig, TriggerDecision
from llm_assist.planners.assist.unc import LLMAssistUNC

__all__ = [
    "PRESETS",
    "AssistConfig",
    "AssistConfigError",
    "LLMAssistPAR",
    "LLMAssistUNC",
    "LLMOnlyPlanner",
    "ParReply",
    "ParseError",
    "ParseLimits",
    "SceneTextConfig",
    "SearchAssistPlanner",
    "Trigger",
    "TriggerConfig",
    "TriggerDecision",
    "UncLimits",
    "UncReply",
    "describe_scene",
    "format_scene",
    "make_llm_only",
    "make_par",
    "make_search",
    "make_unc",
    "parse_par_reply",
    "parse_unc_reply",
    "reasoning_by_step",
    "reasoning_panel",
    "reasoning_text",
]
