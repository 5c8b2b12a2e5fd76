"""``AssistConfig``: every knob of the LLM-Assist planners in one frozen, validated record.

Presets (:data:`PRESETS`):

* ``paper``: the method as published: score-gated invocation only, up to 4 queries with
  feedback, temperature 1.0, the LLM controls the emergency brake, the paper's prompt layout
  and frame, each candidate compared by its own predicted score.
* ``embedded`` (the default with the in-process model): sized for a 135M model on two cores:
  the compact scene and prompts (:mod:`compact`, at most 600 tokens per query with the model's
  tokenizer), one query per call with a short rationale, the stall triggers beside the score
  gate, PAR choices held until the trigger clears (at most ``persist_steps``), and the
  emergency brake kept under PDM's control (a 135M model should not switch it off).
* ``improved`` (the default with any other backend): ``paper`` plus the absolute triggers
  (stuck with a free route, blocked by a static obstacle, low progress against the free
  route, emergency brake), PDM's diagnosis line, the joint comparison of candidates, and
  persistent PAR choices.

**Persistence** (``persist``). The paper re-plans every step and says nothing about how long a
PAR choice holds; calling the LLM again on every step of a stall is what a two-core machine
cannot afford. ``"step"`` (the ``paper`` preset) uses a choice for its step only; ``"horizon"``
holds it for ``persist_steps`` steps; ``"until_clear"`` holds it while the trigger still fires
on PDM's own proposals, at most ``persist_steps``. A held set is re-scored by PDM every step
and dropped as soon as it scores below PDM's own parameters (then the LLM may be asked again).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

from llm_assist.planners.assist.compact import CompactConfig
from llm_assist.planners.assist.reply_types import ParseLimits, UncLimits
from llm_assist.planners.assist.scene_text import SceneTextConfig
from llm_assist.planners.assist.trigger import TriggerConfig
from llm_assist.planners.assist.waypoints import FitLimits

__all__ = ["PRESETS", "AssistConfig", "AssistConfigError"]

GrammarMode = Literal["paper", "reason_first", "none"]
BaseArgs = Literal["pdm", "paper"]
SearchMode = Literal["random", "schedule"]
Comparison = Literal["own", "joint"]
SceneFormat = Literal["paper", "compact"]
Persist = Literal["step", "horizon", "until_clear"]

_NESTED = {
    "scene": SceneTextConfig,
    "trigger": TriggerConfig,
    "unc": UncLimits,
    "fit": FitLimits,
    "parse": ParseLimits,
    "compact": CompactConfig,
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
            candidates' trajectories re-scored in one evaluation beside PDM's proposals, except
            on calls a hazard trigger made (a bend, a pedestrian at the roadside), which ask
            for a slower plan: those keep their own evaluation.
        scene_format: ``"paper"`` (the listings' scene text and prompts) or ``"compact"``
            (:mod:`compact`: lanes, blocker, manoeuvre, PDM summary; the short prompts).
        persist: How long a chosen PAR parameter set holds (see the module docstring).
        persist_steps: The longest hold [steps].
        scene: Scene-text options.
        trigger: Invocation thresholds.
        unc: UNC waypoint bounds.
        fit: Trajectory-fit plausibility bounds (UNC, LLM-only).
        parse: Parser size limits.
        compact: Compact-scene options.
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
    scene_format: SceneFormat = "paper"
    persist: Persist = "step"
    persist_steps: int = 30
    scene: SceneTextConfig = field(default_factory=SceneTextConfig)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    unc: UncLimits = field(default_factory=UncLimits)
    fit: FitLimits = field(default_factory=FitLimits)
    parse: ParseLimits = field(default_factory=ParseLimits)
    compact: CompactConfig = field(default_factory=CompactConfig)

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
        if self.scene_format not in ("paper", "compact"):
            raise AssistConfigError(f"scene_format must be 'paper' or 'compact', got "
                                    f"{self.scene_format!r}")
        if self.persist not in ("step", "horizon", "until_clear"):
            raise AssistConfigError(f"persist must be step, horizon or until_clear, got "
                                    f"{self.persist!r}")
        if not 1 <= self.persist_steps <= 1000:
            raise AssistConfigError("persist_steps must be in [1, 1000]")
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

_STALLS = {"stuck_speed_mps": 0.3, "stuck_time_s": 3.0, "on_emergency_brake": True,
           "blocked_within_m": 40.0, "progress_ratio_below": 0.3,
           "bend_margin_mps": 1.0, "bend_lat_accel_mps2": 6.0, "roadside_pass_mps": 5.0}

PRESETS: Mapping[str, AssistConfig] = MappingProxyType({
    "paper": _PAPER,
    "embedded": _PAPER.replace(
        max_queries=1, max_tokens=96, timeout_s=30.0, max_reason_chars=60,
        llm_controls_brake=False,
        feedback_table=False, include_score_table=False, scene_format="compact",
        comparison="joint",
        persist="until_clear", trigger=_STALLS,
    ),
    "improved": _PAPER.replace(
        include_diagnosis=True, comparison="joint", persist="until_clear", trigger=_STALLS,
    ),
})
