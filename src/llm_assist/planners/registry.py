"""Planner registry: a name -> factory table and ``make_planner``.

Register a planner class (or any callable returning a ``Planner``) with ``register_planner``; a
planner living in a heavy module can be registered lazily by import path with
``register_lazy("name", "package.module:Factory")``, which imports it on first use. Each entry
says what the planner needs from a run (:class:`PlannerNeeds`: an LLM, a seed and how it is
passed, its config type); the experiment runner, reports and task ids read that instead of
lists of names. Planners registered without needs, of plugins and of import paths declare
nothing: an experiment runs them once per seed and keys their results by the LLM backend (the
safe assumptions), and passes them an ``llm`` or ``seed`` keyword only when their spec asks
(``llm = "<preset>"``, ``seeded = true``).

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
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Literal

from llm_assist.planners.baselines import ConstantVelocityPlanner, IDMPlanner, LogReplayPlanner
from llm_assist.sim.planner import Planner

PlannerFactory = Callable[..., Planner]

SeedRoute = Literal["none", "kwarg", "config"]


@dataclass(frozen=True, slots=True)
class PlannerNeeds:
    """What a planner needs from a run.

    Attributes:
        llm: Its factory takes ``llm`` (a preset name, config or client) and its results depend
            on the LLM backend (task ids then include the backend).
        seed: How a run seed reaches it: ``"none"`` (deterministic: one run per scenario),
            ``"kwarg"`` (a ``seed`` keyword) or ``"config"`` (the ``seed`` field of its
            ``config`` mapping); seeded planners run once per experiment seed.
        config: ``module:Class`` of the settings behind its ``config`` keyword (None: none).
        candidate_rank: Preference as the default candidate of a report's comparison (lower
            first; None: never the default candidate).
        baseline: The default baseline of a report's comparison.
    """

    llm: bool = False
    seed: SeedRoute = "none"
    config: str | None = None
    candidate_rank: int | None = None
    baseline: bool = False

    def __post_init__(self) -> None:
        if self.seed not in ("none", "kwarg", "config"):
            raise ValueError(f"PlannerNeeds.seed must be none, kwarg or config, got {self.seed!r}")
        if self.seed == "config" and self.config is None:
            raise ValueError("PlannerNeeds.seed='config' needs a config type")

    @property
    def seeded(self) -> bool:
        """Whether results depend on the run seed."""
        return self.seed != "none"

    def config_type(self) -> type | None:
        """The config class (imported now), or None."""
        if self.config is None:
            return None
        module_name, _, attr = self.config.partition(":")
        cls: type = getattr(importlib.import_module(module_name), attr)
        return cls


PLANNERS: dict[str, PlannerFactory] = {}
"""Every registered planner by name."""

NEEDS: dict[str, PlannerNeeds] = {}
"""What the registered planners that declare it need (:func:`planner_needs`)."""


def register_planner(name: str, factory: PlannerFactory, *, needs: PlannerNeeds | None = None,
                     overwrite: bool = False) -> None:
    """Add a planner factory under ``name``, with what it needs (None: undeclared).

    Raises:
        ValueError: if the name is taken (unless ``overwrite``) or empty.
    """
    if not name or not isinstance(name, str):
        raise ValueError("a planner name must be a non-empty string")
    if name in PLANNERS and not overwrite:
        raise ValueError(f"planner {name!r} is already registered")
    PLANNERS[name] = factory
    if needs is None:
        NEEDS.pop(name, None)
    else:
        NEEDS[name] = needs


def register_lazy(name: str, target: str, *, needs: PlannerNeeds | None = None,
                  overwrite: bool = False) -> None:
    """Register ``module:attribute`` under ``name``, imported when first used."""
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"lazy planner target must be 'module:attribute', got {target!r}")

    def factory(**kwargs: Any) -> Planner:
        made: Planner = getattr(importlib.import_module(module_name), attr)(**kwargs)
        return made

    factory.__doc__ = f"Lazily imported {target}."
    register_planner(name, factory, needs=needs, overwrite=overwrite)


def planner_needs(name: str) -> PlannerNeeds | None:
    """What the planner called ``name`` needs, or None where nothing is declared (a plugin, an
    import path, a planner registered without needs)."""
    return NEEDS.get(name)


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


register_planner("log_replay", LogReplayPlanner, needs=PlannerNeeds())
register_planner("idm", IDMPlanner,
                 needs=PlannerNeeds(config="llm_assist.planners.baselines:IDMPlannerConfig"))
register_planner("constant_velocity", ConstantVelocityPlanner, needs=PlannerNeeds())

# PDM-Closed (lazy: keeps the registry import light).
register_lazy("pdm_closed", "llm_assist.planners.pdm.factory:make_pdm_closed",
              needs=PlannerNeeds(config="llm_assist.planners.pdm.config:PDMClosedConfig",
                                 baseline=True))

# LLM-Assist planners (lazy: the LLM backends load only when one is built). The seed is a
# field of their AssistConfig; the report compares PAR first, then UNC, search, LLM-only.
_ASSIST_CONFIG = "llm_assist.planners.assist.config:AssistConfig"
register_lazy("llm_assist_par", "llm_assist.planners.assist.factory:make_par",
              needs=PlannerNeeds(llm=True, seed="config", config=_ASSIST_CONFIG,
                                 candidate_rank=0))
register_lazy("llm_assist_unc", "llm_assist.planners.assist.factory:make_unc",
              needs=PlannerNeeds(llm=True, seed="config", config=_ASSIST_CONFIG,
                                 candidate_rank=1))
register_lazy("search_assist", "llm_assist.planners.assist.factory:make_search",
              needs=PlannerNeeds(seed="config", config=_ASSIST_CONFIG, candidate_rank=2))
register_lazy("llm_only", "llm_assist.planners.assist.factory:make_llm_only",
              needs=PlannerNeeds(llm=True, seed="config", config=_ASSIST_CONFIG,
                                 candidate_rank=3))
