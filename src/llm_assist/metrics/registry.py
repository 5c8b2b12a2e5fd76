"""Metric registry: every metric is a pure function of an evaluation context, looked up by name.

A metric module defines ``compute(ctx) -> MetricResult`` and registers it once with
:func:`register`; registering a name twice is an error. Metrics that need another metric's
result ask the context for it (``ctx.result(name)``), which computes it on demand and caches it,
so the evaluation order of nuPlan's metric engine is implied by the dependencies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from llm_assist.metrics.result import MetricResult

if TYPE_CHECKING:
    from llm_assist.metrics.context import EvaluationContext

MetricFunction = Callable[["EvaluationContext"], MetricResult]


@dataclass(frozen=True, slots=True)
class MetricSpec:
    """A registered metric.

    Attributes:
        name: Unique name (nuPlan's metric name).
        compute: The metric function.
        description: One line for listings and docs.
    """

    name: str
    compute: MetricFunction
    description: str = ""


_REGISTRY: dict[str, MetricSpec] = {}


def register(name: str, compute: MetricFunction, description: str = "") -> MetricSpec:
    """Register a metric; raises ValueError if the name is taken."""
    if not name or not name.isidentifier():
        raise ValueError(f"metric name must be an identifier, got {name!r}")
    if name in _REGISTRY:
        raise ValueError(f"metric {name!r} is already registered")
    spec = MetricSpec(name, compute, description)
    _REGISTRY[name] = spec
    return spec


def get(name: str) -> MetricSpec:
    """A registered metric by name (KeyError listing the known names otherwise)."""
    _ensure_builtins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown metric {name!r}; registered: {sorted(_REGISTRY)}") from None


def names() -> list[str]:
    """All registered metric names, in registration order."""
    _ensure_builtins()
    return list(_REGISTRY)


def _ensure_builtins() -> None:
    # The nuPlan metric modules register themselves on import.
    import llm_assist.metrics.nuplan  # noqa: F401
