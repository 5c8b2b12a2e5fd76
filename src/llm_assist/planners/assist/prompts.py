"""System prompts, user messages and multi-query feedback for the LLM-Assist planners.

The built-in system prompts (``prompts/par.txt``, ``prompts/unc.txt``) follow the paper's two
listings section by section: task overview, the changeable parameters with their defaults and
ranges (PAR), the simulation environment, the inputs with the example, the task requirements
with the output formats, and the tips / objective. A user may supply any text file instead
(``AssistConfig.prompt_path``); ``$name`` placeholders are filled when present:

* ``$parameter_docs``: one line per parameter (meaning, unit, default, range);
* ``$defaults_block``: the body of the ``new_args = {...}`` dictionary of defaults;
* ``$frame_note``: one sentence on the frame's orientation (empty for the paper's frame);
* ``$defaults_compact``: one short line per parameter, ``name = default; range`` (the compact
  prompts ``par_compact`` / ``unc_compact`` of the embedded preset, sized for a 135M model on
  two cores: about 230 tokens with the model's tokenizer).

Deviation from the listing: the paper's text says negative lateral offsets move left in one
sentence and right in the next; here positive is left, which matches its own example
(``[2.5]`` for the left lane) and PDM-Closed's convention.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import string
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from llm_assist.planners.assist.params import (
    PAR_KEYS,
    PAR_SPECS,
    ParamKind,
    ParValue,
    format_value,
)

__all__ = [
    "BUILTIN_PROMPTS",
    "PromptError",
    "SystemPrompt",
    "load_prompt_template",
    "par_feedback",
    "par_system_prompt",
    "parameter_docs",
    "prompt_hash",
    "unc_feedback",
    "unc_system_prompt",
]

BUILTIN_PROMPTS = ("par", "unc", "par_compact", "unc_compact")


class PromptError(ValueError):
    """A prompt file is missing or unreadable."""


@dataclass(frozen=True, slots=True)
class SystemPrompt:
    """A rendered system prompt.

    Attributes:
        text: The prompt.
        source: ``"builtin:par"``, ``"builtin:unc"`` or the user file's path.
    """

    text: str
    source: str

    @property
    def sha256(self) -> str:
        """Content hash (logged per call instead of repeating the text)."""
        return prompt_hash(self.text)


def prompt_hash(text: str) -> str:
    """Short sha256 of a prompt text (16 hex digits)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def load_prompt_template(name_or_path: str) -> tuple[str, str]:
    """The text of a built-in prompt (``"par"``, ``"unc"``) or of a user file.

    Returns:
        (template text, source description).

    Raises:
        PromptError: The file does not exist or cannot be read as UTF-8.
    """
    if name_or_path in BUILTIN_PROMPTS:
        res = importlib.resources.files("llm_assist.planners.assist").joinpath(
            f"prompts/{name_or_path}.txt")
        return res.read_text(encoding="utf-8"), f"builtin:{name_or_path}"
    path = Path(name_or_path).expanduser()
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PromptError(f"prompt file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PromptError(f"cannot read prompt file {path}: {exc}") from None
    if not text.strip():
        raise PromptError(f"prompt file {path} is empty")
    return text, str(path)


def _frame_note(frame: str) -> str:
    if frame == "ego_aligned":
        return " The axes are rotated so that the ego vehicle faces the positive x-axis now."
    return ""


def _range_words(name: str) -> str:
    spec = PAR_SPECS[name]
    if spec.kind == ParamKind.FLAG:
        return ""
    lo = format_value(spec.lo, 2)
    hi = format_value(spec.hi, 2)
    low = f"from {lo}" if spec.lo_inclusive else f"above {lo}"
    return f" Allowed values: {low} up to {hi}."


_DOCS: Mapping[str, str] = {
    "lateral_offsets": (
        "lateral_offsets: Offsets of the ego car from the centerline of its current lane, in "
        "meters. Positive values move the ego car to the left and negative values to the right; "
        "for example, an offset of 2.5 moves the ego car toward the lane on its left. The planner "
        "always also tries the centerline itself (offset 0)."),
    "speed_limit_fraction": (
        "speed_limit_fraction: Fractions of the speed limit desired in free traffic. Choose float "
        "values between 0 and 1, where values near 0 mean the slowest speed and 1 the fastest."),
    "fallback_target_velocity": (
        "fallback_target_velocity: The desired speed in free traffic, in meters per second, used "
        "where the lane has no speed limit. The default value is {d}."),
    "min_gap_to_lead_agent": (
        "min_gap_to_lead_agent: Minimum distance to the lead car, in meters. The default value "
        "is {d}."),
    "headway_time": (
        "headway_time: The desired time headway: the minimum time to the lead car, in seconds. "
        "The default value is {d}."),
    "accel_max": (
        "accel_max: Maximum acceleration, in meters per second squared. The default value is "
        "{d}."),
    "decel_max": (
        "decel_max: Maximum deceleration (a positive value), in meters per second squared. The "
        "default value is {d}."),
    "emergency_brake": (
        "emergency_brake: A float that says whether the ego car should brake in an emergency. "
        "The default value is {d}; set it to 1.0 to let the ego car brake in an emergency and to "
        "0.0 to disable the emergency brake."),
}


_DOC_ORDER = ("lateral_offsets", "speed_limit_fraction", "fallback_target_velocity",
              "min_gap_to_lead_agent", "headway_time", "accel_max", "decel_max", "emergency_brake")


def parameter_docs(defaults: Mapping[str, ParValue], keys: Sequence[str] = PAR_KEYS) -> str:
    """One line per parameter (the listing's order): meaning, unit, default and range."""
    lines = []
    for key in (k for k in _DOC_ORDER if k in keys):
        d = defaults.get(key)
        text = _DOCS[key].format(d="None" if d is None else format_value(d, 2))
        lines.append(text + _range_words(key))
    return "\n".join(lines)


def _defaults_block(defaults: Mapping[str, ParValue], keys: Sequence[str]) -> str:
    order = [k for k in PAR_KEYS if k in keys]
    return "\n".join(f'    "{k}": {format_value(defaults[k], 2)},' for k in order
                     if k in defaults)


def _short(value: ParValue) -> str:
    """A value with as few characters as possible (the model spends a token per digit)."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, tuple):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return f"{float(value):g}"


def _defaults_compact(defaults: Mapping[str, ParValue], keys: Sequence[str]) -> str:
    lines = []
    for key in (k for k in _DOC_ORDER if k in keys and k in defaults):
        spec = PAR_SPECS[key]
        rng = "" if spec.kind == ParamKind.FLAG else f"; {spec.lo:g} to {spec.hi:g}"
        unit = f" {spec.unit}" if spec.unit else ""
        lines.append(f"{key} = {_short(defaults[key])}{rng}{unit}")
    return "\n".join(lines)


def par_system_prompt(defaults: Mapping[str, ParValue], *, frame: str = "translated",
                      include_brake: bool = True, template: str = "par") -> SystemPrompt:
    """The PAR system prompt with the defaults that candidates are built from.

    Args:
        defaults: The ``new_args`` base values shown to the LLM (and applied under its edits).
        frame: The scene frame (adds the orientation note for ``"ego_aligned"``).
        include_brake: Whether the LLM controls ``emergency_brake`` (the paper's ablation);
            when False the parameter is left out of the prompt.
        template: ``"par"`` or a path to a user prompt file.
    """
    keys = [k for k in PAR_KEYS if include_brake or k != "emergency_brake"]
    text, source = load_prompt_template(template)
    rendered = string.Template(text).safe_substitute(
        parameter_docs=parameter_docs(defaults, keys),
        defaults_block=_defaults_block(defaults, keys),
        defaults_compact=_defaults_compact(defaults, keys),
        frame_note=_frame_note(frame),
    )
    return SystemPrompt(rendered, source)


def unc_system_prompt(*, frame: str = "translated", template: str = "unc") -> SystemPrompt:
    """The UNC (and LLM-only) system prompt."""
    text, source = load_prompt_template(template)
    return SystemPrompt(string.Template(text).safe_substitute(frame_note=_frame_note(frame)),
                        source)


def par_feedback(attempt: int, outcome: str, *, score: float | None, default_score: float,
                 threshold: float, table: str | None = None) -> str:
    """The user turn after a PAR attempt that did not clear the threshold.

    Args:
        attempt: 1-based number of the attempt.
        outcome: ``"scored"`` or the parse / validation error message.
        score: The attempt's predicted score (None when it failed).
        default_score: The default parameters' score.
        threshold: The score that ends the search.
        table: The predicted-score table of the attempt's proposals.
    """
    if score is None:
        return (f"Attempt {attempt} could not be used: {outcome}. Reply again with a python code "
                "block that sets only valid parameters, then \"Reasoning: ...\".")
    parts = [f"Attempt {attempt}: your parameters reached a predicted score of {score:.2f} "
             f"(default parameters: {default_score:.2f}; needed: {threshold:.2f})."]
    if table:
        parts.append("Predicted scores of the proposals built from your parameters:\n" + table)
    parts.append("Propose different parameters that score higher, in the same format.")
    return "\n".join(parts)


def unc_feedback(attempt: int, outcome: str, *, score: float | None, default_score: float,
                 threshold: float) -> str:
    """The user turn after a UNC attempt that did not clear the threshold."""
    if score is None:
        return (f"Attempt {attempt} could not be used: {outcome}. Reply again in the format "
                "\"Trajectory: [(x, y), (x, y), (x, y), (x, y)]\" then \"Reasoning: ...\".")
    return (f"Attempt {attempt}: your trajectory reached a predicted score of {score:.2f} (the "
            f"rule-based planner: {default_score:.2f}; needed: {threshold:.2f}). Propose a "
            "different, safer trajectory in the same format.")
