"""Planner registry: a name -> factory table and ``make_planner``.

Register a planner class (or any callable returning a ``Planner``) with ``register_planner``; a
planner living in a heavy module can be registered lazily by import path with
``register_lazy("name", "package.module:Factory")``, which imports it on first use.

Names coming from configs and the command line are data. They resolve (:func:`resolve_planner`)
to registered planners, to planners of installed plugins (entry points in the group
``llm_assist.planners``: installing the package is the opt-in), or - only with an explicit
opt-in (``allow_import=True``, the CLI's ``--allow-import``, or ``LLM_ASSIST_ALLOW_IMPORT=1``) -
to an import path ``package.module:Factory``, which imports and runs that module's code.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from importlib.metadata import entry_points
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


PLUGIN_GROUP = "llm_assist.planners"
"""Entry-point group of installed planner plugins (``name = "package.module:Factory"``)."""

ALLOW_IMPORT_ENV = "LLM_ASSIST_ALLOW_IMPORT"
"""Set to ``1`` to let planner names be import paths (inherited by worker processes)."""


class ImportNotAllowedError(PermissionError):
    """A planner name is an import path, and loading code from it was not opted into."""


_PLUGIN_NAMES: set[str] = set()
_plugins_loaded = False


def load_plugins() -> list[str]:
    """Register the planners of installed plugins (once); their names, sorted.

    A plugin name that clashes with a registered planner is ignored (built-ins win).
    """
    global _plugins_loaded
    if not _plugins_loaded:
        _plugins_loaded = True
        for ep in entry_points(group=PLUGIN_GROUP):
            if ep.name not in PLANNERS:
                register_lazy(ep.name, ep.value)
                _PLUGIN_NAMES.add(ep.name)
    return sorted(_PLUGIN_NAMES)


def import_allowed(allow_import: bool | None = None) -> bool:
    """Whether import-path planner names may be loaded (the argument, else the environment)."""
    if allow_import is not None:
        return allow_import
    return os.environ.get(ALLOW_IMPORT_ENV, "").strip().lower() in ("1", "true", "yes")


def resolve_planner(name: str, *, allow_import: bool | None = None) -> PlannerFactory:
    """The factory a planner name stands for.

    Args:
        name: A registered or plugin name, or ``package.module:Factory``.
        allow_import: Whether an import path may be loaded (``None``: ``LLM_ASSIST_ALLOW_IMPORT``).

    Raises:
        KeyError: An unknown name (the message lists the known ones).
        ImportNotAllowedError: An import path without the opt-in.
        ImportError: The import path does not import or has no such attribute.
    """
    if name in PLANNERS:
        return PLANNERS[name]
    if ":" not in name and name in load_plugins():
        return PLANNERS[name]
    if ":" not in name:
        raise KeyError(f"unknown planner {name!r}; registered: {', '.join(available_planners())}")
    if not import_allowed(allow_import):
        raise ImportNotAllowedError(
            f"planner {name!r} is an import path: loading code named by a config needs an "
            f"explicit opt-in (--allow-import, or {ALLOW_IMPORT_ENV}=1), or install it as a "
            f"plugin (entry point group {PLUGIN_GROUP!r})")
    module_name, _, attr = name.partition(":")
    try:
        factory: PlannerFactory = getattr(importlib.import_module(module_name), attr)
    except AttributeError as exc:
        raise ImportError(str(exc)) from None
    if not callable(factory):
        raise ImportError(f"{name} is not callable")
    return factory


def available_planners() -> list[str]:
    """Registered planner names (plugins included), sorted."""
    load_plugins()
    return sorted(PLANNERS)


def make_planner(name: str, **kwargs: Any) -> Planner:
    """A fresh planner by name.

    Raises:
        KeyError: for an unknown name (the message lists the registered ones).
        TypeError: if the factory rejects the keyword arguments.
    """
    if name not in PLANNERS and name not in load_plugins():
        raise KeyError(f"unknown planner {name!r}; registered: {', '.join(available_planners())}")
    planner = PLANNERS[name](**kwargs)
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
