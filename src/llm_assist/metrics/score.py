"""The nuPlan scenario score: multipliers times a weighted average.

    score = prod(multiplier scores) * sum(w_m * s_m) / sum(w_m)

over the metrics present with a numeric score; with the closed-loop set:
``collisions * drivable * making_progress * direction * (5 progress + 5 ttc + 4 speed + 2
comfort) / 16``. A scored metric that is neither a multiplier nor weighted gets weight 1 (none in
the closed-loop set); if the weights sum to 0 the weighted part is 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from llm_assist.metrics.config import MetricsConfig
from llm_assist.metrics.result import MetricResult

DEFAULT_WEIGHT = 1.0
"""Weight of a scored metric the configuration does not name (nuPlan's aggregator default)."""


@dataclass(frozen=True, slots=True)
class ScoreParts:
    """The parts of one scenario score.

    Attributes:
        score: The scenario score in [0, 1].
        multipliers: ``{metric: score}`` of the multiplier metrics present.
        weighted: ``{metric: (score, weight)}`` of the weighted metrics present.
    """

    score: float
    multipliers: Mapping[str, float]
    weighted: Mapping[str, tuple[float, float]]

    def to_dict(self) -> dict[str, object]:
        """JSON-safe dict in the layout of the devkit reference files."""
        return {"multipliers": dict(self.multipliers),
                "weighted": {k: {"score": s, "weight": w} for k, (s, w) in self.weighted.items()}}


def scenario_score(results: Mapping[str, MetricResult], config: MetricsConfig) -> ScoreParts:
    """Combine the scored metric results of one scenario."""
    multipliers: dict[str, float] = {}
    weighted: dict[str, tuple[float, float]] = {}
    for name, res in results.items():
        if res.score is None:
            continue
        if name in config.multipliers:
            multipliers[name] = float(res.score)
        else:
            weighted[name] = (float(res.score), float(config.weights.get(name, DEFAULT_WEIGHT)))
    product = 1.0
    for value in multipliers.values():
        product *= value
    total_weight = sum(w for _, w in weighted.values())
    average = (sum(s * w for s, w in weighted.values()) / total_weight) if total_weight else 0.0
    return ScoreParts(product * average, MappingProxyType(multipliers), MappingProxyType(weighted))
