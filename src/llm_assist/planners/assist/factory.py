"""Factories of the LLM-Assist planners for the planner registry (``simulate --planner NAME``).

Every factory takes only plain, serialisable keyword arguments, so run configurations can name
them:

* ``llm``: an LLM preset name (``"embedded"``, ``"scripted"``, ``"openai"``, ``"vllm"``, ...),
  a mapping for :meth:`LLMConfig.from_dict`, an :class:`LLMConfig` or a ready client;
  ``"solver"`` is the scripted solver of :mod:`solver` (tests, demos). Default:
  the ``LLM_ASSIST_LLM`` environment variable, else ``"embedded"`` (the in-process 135M model);
* ``preset``: an :class:`AssistConfig` preset; default ``"embedded"`` with the embedded model
  and the scripted solver, else ``"paper"``;
* ``config``: a mapping of :class:`AssistConfig` overrides (nested ones as dicts);
* ``pdm_preset``: PDM-Closed's configuration preset (``"faithful"`` or ``"fixed"``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from llm_assist.llm.client import LLMClient
from llm_assist.llm.config import LLMConfig
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.llm_only import LLMOnlyPlanner
from llm_assist.planners.assist.par import LLMAssistPAR
from llm_assist.planners.assist.pdm_view import PDMBackend
from llm_assist.planners.assist.search import SearchAssistPlanner
from llm_assist.planners.assist.unc import LLMAssistUNC

__all__ = ["LLM_ENV_VAR", "make_llm_only", "make_par", "make_search", "make_unc", "resolve_llm"]

LLM_ENV_VAR = "LLM_ASSIST_LLM"
"""Environment variable naming the default LLM preset."""

LLMSpec = str | Mapping[str, Any] | LLMConfig | LLMClient | None


def resolve_llm(llm: LLMSpec) -> LLMConfig | LLMClient:
    """The client or config an ``llm`` argument names."""
    if llm is None:
        llm = os.environ.get(LLM_ENV_VAR, "").strip() or "embedded"
    if llm == "solver":
        from llm_assist.planners.assist.solver import solver_client

        return solver_client()
    if isinstance(llm, str):
        return LLMConfig.preset(llm)
    if isinstance(llm, Mapping):
        return LLMConfig.from_dict(llm)
    return llm


def _config(llm: LLMConfig | LLMClient, preset: str | None,
            config: Mapping[str, Any] | AssistConfig | None) -> AssistConfig:
    if isinstance(config, AssistConfig):
        return config
    if preset is None:
        from llm_assist.planners.assist.solver import SOLVER_MODEL_ID

        embedded = (isinstance(llm, LLMConfig) and llm.backend == "llamacpp") or (
            not isinstance(llm, LLMConfig) and llm.model_id == SOLVER_MODEL_ID)
        preset = "embedded" if embedded else "paper"
    return AssistConfig.preset(preset, **dict(config or {}))


def _pdm(pdm_preset: str) -> PDMBackend:
    from llm_assist.planners.assist.pdm_backend import PDMClosedBackend
    from llm_assist.planners.pdm import PRESETS, PDMClosedPlanner

    try:
        cfg = PRESETS[pdm_preset]
    except KeyError:
        raise ValueError(f"unknown PDM preset {pdm_preset!r}; choose from {sorted(PRESETS)}"
                         ) from None
    return PDMClosedBackend(PDMClosedPlanner(cfg))


def make_par(llm: LLMSpec = None, preset: str | None = None,
             config: Mapping[str, Any] | AssistConfig | None = None,
             pdm_preset: str = "faithful") -> LLMAssistPAR:
    """LLM-Assist PAR (``llm_assist_par``)."""
    client = resolve_llm(llm)
    return LLMAssistPAR(client, _config(client, preset, config), _pdm(pdm_preset))


def make_unc(llm: LLMSpec = None, preset: str | None = None,
             config: Mapping[str, Any] | AssistConfig | None = None,
             pdm_preset: str = "faithful") -> LLMAssistUNC:
    """LLM-Assist UNC (``llm_assist_unc``)."""
    client = resolve_llm(llm)
    return LLMAssistUNC(client, _config(client, preset, config), _pdm(pdm_preset))


def make_llm_only(llm: LLMSpec = None, preset: str | None = None,
                  config: Mapping[str, Any] | AssistConfig | None = None) -> LLMOnlyPlanner:
    """The LLM as the planner (``llm_only``); one query per step unless configured."""
    client = resolve_llm(llm)
    overrides = {"max_queries": 1, **dict(config or {})} if not isinstance(
        config, AssistConfig) else config
    return LLMOnlyPlanner(client, _config(client, preset, overrides))


def make_search(preset: str = "paper", config: Mapping[str, Any] | AssistConfig | None = None,
                pdm_preset: str = "faithful") -> SearchAssistPlanner:
    """The search-assist control (``search_assist``)."""
    cfg = config if isinstance(config, AssistConfig) else AssistConfig.preset(
        preset, **dict(config or {}))
    return SearchAssistPlanner(cfg, _pdm(pdm_preset))
