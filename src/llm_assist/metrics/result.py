"""Typed metric results: statistics, time series and one record per metric.

The layout mirrors nuPlan's ``MetricStatistics`` so results can be compared one to one with the
devkit's output: a metric has an ordered list of named statistics (scores index into it), an
optional per-sample time series, an optional score (``None`` for metrics that do not enter the
scenario score) and optional additional sub-results (e.g. ``corners_in_drivable_area``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.jsonio import json_number

FloatArray = npt.NDArray[np.float64]
StatisticValue = bool | int | float


class StatisticType(StrEnum):
    """Kinds of statistics (nuPlan's ``MetricStatisticsType``), with their default unit."""

    MAX = "MAX"
    MIN = "MIN"
    P90 = "P90"
    MEAN = "MEAN"
    VALUE = "VALUE"
    VELOCITY = "VELOCITY"
    BOOLEAN = "BOOLEAN"
    RATIO = "RATIO"
    COUNT = "COUNT"

    @property
    def unit(self) -> str:
        """Default unit string nuPlan attaches to this kind."""
        return _DEFAULT_UNITS.get(self, "")


_DEFAULT_UNITS = {
    StatisticType.BOOLEAN: "boolean",
    StatisticType.RATIO: "ratio",
    StatisticType.COUNT: "count",
    StatisticType.VELOCITY: "meters_per_second",
}


@dataclass(frozen=True, slots=True)
class Statistic:
    """One named statistic of a metric.

    Attributes:
        name: nuPlan's statistic name, e.g. ``"min_time_to_collision"``.
        unit: Unit string, e.g. ``"seconds"``, ``"boolean"``, ``"count"``.
        type: The statistic kind.
        value: bool for BOOLEAN (some nuPlan booleans are floats 0.0 / 1.0), int for COUNT,
            float otherwise (may be +-inf or nan).
    """

    name: str
    unit: str
    type: StatisticType
    value: StatisticValue

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict; non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``."""
        return {"name": self.name, "unit": self.unit, "type": str(self.type),
                "value": json_number(self.value)}


@dataclass(frozen=True, eq=False)
class TimeSeries:
    """One value per history sample.

    Attributes:
        unit: nuPlan's unit string for the series.
        time_us: ``(H,)`` int64 timestamps.
        values: ``(H,)`` float64 values (may contain +-inf).
    """

    unit: str
    time_us: npt.NDArray[np.int64]
    values: FloatArray

    def __post_init__(self) -> None:
        if self.time_us.shape != self.values.shape or self.values.ndim != 1:
            raise ValueError(
                f"time series {self.unit!r}: time_us {self.time_us.shape} and values "
                f"{self.values.shape} must be equal-length 1-D arrays"
            )

    def __len__(self) -> int:
        return len(self.values)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (non-finite values as strings)."""
        return {"unit": self.unit, "time_us": [int(t) for t in self.time_us],
                "values": [json_number(float(v)) for v in self.values]}


@dataclass(frozen=True, eq=False)
class MetricResult:
    """The result of one metric on one scenario.

    Attributes:
        name: Registry name, e.g. ``"time_to_collision_within_bound"``.
        category: nuPlan's category (``"Planning"``, ``"Dynamics"``, ``"Violations"``).
        score: Score in [0, 1], or None for metrics without a score of their own.
        score_unit: nuPlan's ``metric_score_unit`` (``"bool"``, ``"float"`` or None).
        statistics: Ordered statistics (nuPlan's order).
        time_series: Per-sample values, if the metric has them.
        additional: Auxiliary sub-results that share this metric's computation.
    """

    name: str
    category: str
    score: float | None
    score_unit: str | None
    statistics: tuple[Statistic, ...]
    time_series: TimeSeries | None = None
    additional: tuple[MetricResult, ...] = field(default_factory=tuple)

    def statistic(self, name: str) -> Statistic:
        """A statistic by name (KeyError listing the available names otherwise)."""
        for stat in self.statistics:
            if stat.name == name:
                return stat
        raise KeyError(f"{self.name}: no statistic {name!r} (has {[s.name for s in self.statistics]})")

    def statistics_by_name(self) -> dict[str, StatisticValue]:
        """``{statistic name: value}`` in order."""
        return {s.name: s.value for s in self.statistics}

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict in the layout of the devkit reference files."""
        out: dict[str, Any] = {
            "score": None if self.score is None else json_number(self.score),
            "score_unit": self.score_unit,
            "category": self.category,
            "statistics": [s.to_dict() for s in self.statistics],
        }
        if self.time_series is not None:
            out["time_series"] = self.time_series.to_dict()
        if self.additional:
            out["additional"] = [
                {"name": a.name, **{k: v for k, v in a.to_dict().items() if k != "score"}}
                for a in self.additional
            ]
        return out
