"""``AssistConfig``: every knob of the LLM-Assist planners in one frozen, validated record.

Presets (:data:`PRESETS`):

* ``paper``: the method as published: score-gated invocation only, up to 4 queries with
  feedback, temperature 1.0, the LLM controls the emergency brake, the paper's prompt layout
  and frame, each candidate compared by its own predicted score.
* ``embedded``: ``paper`` sized for the in-process 135M model: the 8 nearest entities, short
  rationales, no score table in the feedback, 2 queries, grammar-constrained replies.
* ``improved``: ``paper`` plus the absolute triggers (stuck with a free route, emergency brake),
  PDM's diagnosis line in the scene text, and the joint comparison of candidates.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

from llm_assist.planners.assist.parsing import ParseLimits, UncLimits
from llm_assist.planners.assist.scene_text import SceneTextConfig
from llm_assist.planners.assist.trigger import TriggerConfig
from llm_assist.planners.assist.waypoints import FitLimits

__all__ = ["PRESETS", "AssistConfig", "AssistConfigError"]

GrammarMode = Literal["paper", "reason_first", "none"]
BaseArgs = Literal["pdm", "paper"]
SearchMode = Literal["random", "schedule"]
Comparison = Literal["own", "joint"]

_NESTED = {
    "scene": SceneTextConfig,
    "trigger": TriggerConfig,
    "unc": UncLimits,
    "fit": FitLimits,
    "parse": ParseLimits,
}


class AssistConfigError(ValueError):
    """An invalid or unknown setting."""


@dataclass(frozen=True, slots=True)
class AssistConfig:
    """Settings of the PAR / UNC / LLM-only / search-assist planners.

    Attributes:
        max_queries: Queries per triggered step (the paper: 4); the loop stops early once a
            candidate clears the thresholds.
        temperature: Sampling temperature (the paper's default 1.0).
        top_p: Nucleus mass.
        seed: Base seed; each query's seed derives from it, the step and the query index.
        max_tokens: Token budget per reply (raised to the grammar's bound when constrained).
        timeout_s: Wall-clock limit per LLM call.
        grammar: Reply constraint where the backend supports grammars (a backend that does
            not is asked again without, once per planner): ``"paper"``: the prompt's own
            output format (:mod:`reply_grammars`); ``"reason_first"``: the LLM package's
            reasoning-first PAR grammar (UNC uses the paper format); ``"none"``.
        max_reason_chars: Longest rationale a grammar allows.
        llm_controls_brake: The LLM's ``emergency_brake`` value decides whether the brake check
            runs for its candidate (the paper's ablation). If False the key is not offered and
            every candidate keeps PDM's own setting.
        base_args: What the LLM's edits apply to and what the prompt lists as defaults:
            ``"pdm"``: PDM's configured parameters; ``"paper"``: the dictionary printed in the
            paper's prompt (``accel_max = 5``, brake off).
        feedback: Feed earlier attempts and their scores back before the next query.
        feedback_table: Include the attempt's predicted-score table in the feedback.
        include_score_table: Put PDM's predicted-score table in the PAR scene text.
        include_diagnosis: Add a line naming PDM's failing sub-scores.
        batch_queries: Ask for all queries in one request (``n = max_queries``, no feedback).
        stop_on_backend_error: Stop querying at this step after a timeout / connection error.
        breaker_failures: Consecutive failed requests (backend faults) after which the planner
            stops asking for ``breaker_cooldown_steps`` steps (0: never; see :mod:`breaker`).
        breaker_cooldown_steps: Steps the open breaker skips the LLM (PDM-Closed drives).
        prompt_path: A user system-prompt file (None: the built-in one).
        log_dir: Write one reasoning JSONL per scenario here (None: only in reports).
        search: Parameter source of the search-assist control.
        comparison: How candidates are compared for the choice: ``"own"`` (the paper): each
            by the predicted score of its own evaluation, where progress is normalised within
            that evaluation (so a crawling parameter set can look perfect); ``"joint"``: all
            candidates' trajectories re-scored in one evaluation beside PDM's proposals.
        scene: Scene-text options.
        trigger: Invocation thresholds.
        unc: UNC waypoint bounds.
        fit: Trajectory-fit plausibility bounds (UNC, LLM-only).
        parse: Parser size limits.
    """

    max_queries: int = 4
    temperature: float = 1.0
    top_p: float = 1.0
    seed: int = 0
    max_tokens: int = 512
    timeout_s: float = 60.0
    grammar: GrammarMode = "paper"
    max_reason_chars: int = 200
    llm_controls_brake: bool = True
    base_args: BaseArgs = "pdm"
    feedback: bool = True
    feedback_table: bool = True
    include_score_table: bool = True
    include_diagnosis: bool = False
    batch_queries: bool = False
    stop_on_backend_error: bool = True
    breaker_failures: int = 3
    breaker_cooldown_steps: int = 150
    prompt_path: str | None = None
    log_dir: str | None = None
    search: SearchMode = "random"
    comparison: Comparison = "own"
    scene: SceneTextConfig = field(default_factory=SceneTextConfig)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    unc: UncLimits = field(default_factory=UncLimits)
    fit: FitLimits = field(default_factory=FitLimits)
    parse: ParseLimits = field(default_factory=ParseLimits)

    def __post_init__(self) -> None:
        if not 1 <= self.max_queries <= 32:
            raise AssistConfigError(f"max_queries must be in [1, 32], got {self.max_queries}")
        if not (math.isfinite(self.temperature) and 0.0 <= self.temperature <= 5.0):
            raise AssistConfigError(f"temperature must be in [0, 5], got {self.temperature}")
        if not (math.isfinite(self.top_p) and 0.0 < self.top_p <= 1.0):
            raise AssistConfigError(f"top_p must be in (0, 1], got {self.top_p}")
        if self.max_tokens < 16:
            raise AssistConfigError(f"max_tokens must be >= 16, got {self.max_tokens}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise AssistConfigError(f"timeout_s must be > 0, got {self.timeout_s}")
        if self.grammar not in ("paper", "reason_first", "none"):
            raise AssistConfigError(f"unknown grammar mode {self.grammar!r}")
        if not 0 <= self.max_reason_chars <= 2000:
            raise AssistConfigError("max_reason_chars must be in [0, 2000]")
        if self.base_args not in ("pdm", "paper"):
            raise AssistConfigError(f"base_args must be 'pdm' or 'paper', got {self.base_args!r}")
        if self.comparison not in ("own", "joint"):
            raise AssistConfigError(f"comparison must be 'own' or 'joint', got {self.comparison!r}")
        if self.search not in ("random", "schedule"):
            raise AssistConfigError(f"search must be 'random' or 'schedule', got {self.search!r}")
        if not 0 <= self.breaker_failures <= 100 or self.breaker_cooldown_steps < 1:
            raise AssistConfigError("need breaker_failures in [0, 100] and "
                                    "breaker_cooldown_steps >= 1")
        for name, cls in _NESTED.items():
            if not isinstance(getattr(self, name), cls):
                raise AssistConfigError(f"{name} must be a {cls.__name__}")

    # ------------------------------------------------------------------------------ building
    @classmethod
    def preset(cls, name: str, **overrides: Any) -> AssistConfig:
        """A named preset with overrides (nested configs accept dicts).

        Raises:
            AssistConfigError: Unknown preset or field, or an invalid value.
        """
        try:
            base = PRESETS[name]
        except KeyError:
            raise AssistConfigError(
                f"unknown assist preset {name!r}; choose one of {sorted(PRESETS)}") from None
        return base.replace(**overrides)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AssistConfig:
        """Build from a mapping, optionally starting from ``data["preset"]``."""
        if not isinstance(data, Mapping):
            raise AssistConfigError(f"expected a mapping, got {type(data).__name__}")
        data = dict(data)
        preset = data.pop("preset", None)
        base = cls() if preset is None else cls.preset(str(preset))
        return base.replace(**data)

    def replace(self, **overrides: Any) -> AssistConfig:
        """A validated copy; nested configs may be given as dicts of their fields."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise AssistConfigError(f"unknown AssistConfig field(s) {unknown}")
        resolved: dict[str, Any] = {}
        for key, value in overrides.items():
            if key in _NESTED and isinstance(value, Mapping):
                sub_cls = _NESTED[key]
                sub_names = {f.name for f in dataclasses.fields(sub_cls)}
                bad = sorted(set(value) - sub_names)
                if bad:
                    raise AssistConfigError(f"unknown {sub_cls.__name__} field(s) {bad}")
                try:
                    value = dataclasses.replace(getattr(self, key), **_tuples(value))
                except (TypeError, ValueError) as exc:
                    raise AssistConfigError(f"{key}: {exc}") from None
            resolved[key] = value
        try:
            return dataclasses.replace(self, **resolved)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, AssistConfigError):
                raise
            raise AssistConfigError(str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested dict (round-trips through :meth:`from_dict`)."""
        return dataclasses.asdict(self)


def _tuples(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


_PAPER = AssistConfig()

PRESETS: Mapping[str, AssistConfig] = MappingProxyType({
    "paper": _PAPER,
    "embedded": _PAPER.replace(
        max_queries=2, max_tokens=256, timeout_s=120.0, max_reason_chars=80,
        feedback_table=False, scene={"max_entities": 8},
    ),
    "improved": _PAPER.replace(
        include_diagnosis=True, comparison="joint",
        trigger={"stuck_speed_mps": 0.3, "stuck_time_s": 3.0, "on_emergency_brake": True},
    ),
})
