"""Planner registry: a name -> factory table and ``make_planner``.

Register a planner class (or any callable returning a ``Planner``) with ``register_planner``; a
planner living in a heavy module can be registered lazily by import path with
``register_lazy("name", "package.module:Factory")``, which imports it on first use.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from llm_assist.planners.baselines import ConstantVelocityPlanner, IDMPlanner, LogReplayPlanner
from llm_assist.sim.planner import Planner

PlannerFactory = Callable[..., Planner]

PLANNERS: dict[str, PlannerFactory] = {}
"""Every registered planner by name."""


def register_planner(name: str, factory: PlannerFactory, *, overwrite: bool = False) -> None:
    """Add a planner factory under ``name``.

    Raises:
        ValueError: if the name is taken (unless ``overwrite``) or empty.
    """
    if not name or not isinstance(name, str):
        raise ValueError("a planner name must be a non-empty string")
    if name in PLANNERS and not overwrite:
        raise ValueError(f"planner {name!r} is already registered")
    PLANNERS[name] = factory


def register_lazy(name: str, target: str, *, overwrite: bool = False) -> None:
    """Register ``module:attribute`` under ``name``, imported when first used."""
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"lazy planner target must be 'module:attribute', got {target!r}")

    def factory(**kwargs: Any) -> Planner:
        made: Planner = getattr(importlib.import_module(module_name), attr)(**kwargs)
        return made

    factory.__doc__ = f"Lazily imported {target}."
    register_planner(name, factory, overwrite=overwrite)


def available_planners() -> list[str]:
    """Registered planner names, sorted."""
    return sorted(PLANNERS)


def make_planner(name: str, **kwargs: Any) -> Planner:
    """A fresh planner by name.

    Raises:
        KeyError: for an unknown name (the message lists the registered ones).
        TypeError: if the factory rejects the keyword arguments.
    """
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise KeyError(f"unknown planner {name!r}; registered: {', '.join(available_planners())}"
                       ) from None
    planner = factory(**kwargs)
    if not isinstance(planner, Planner):
        raise TypeError(f"planner factory {name!r} returned {type(planner).__name__}, not a Planner")
    return planner


register_planner("log_replay", LogReplayPlanner)
register_planner("idm", IDMPlanner)
register_planner("constant_velocity", ConstantVelocityPlanner)

# PDM-Closed (lazy: keeps the registry import light).
register_lazy("pdm_closed", "llm_assist.planners.pdm.factory:make_pdm_closed")

# LLM-Assist planners (lazy: the LLM backends load only when one is built).
register_lazy("llm_assist_par", "llm_assist.planners.assist.factory:make_par")
register_lazy("llm_assist_unc", "llm_assist.planners.assist.factory:make_unc")
register_lazy("llm_only", "llm_assist.planners.assist.factory:make_llm_only")
register_lazy("search_assist", "llm_assist.planners.assist.factory:make_search")
