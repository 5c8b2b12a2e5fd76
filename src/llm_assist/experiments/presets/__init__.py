"""The paper's experiments as named presets (``llm-assist benchmark --config main``).

Each :class:`Preset` is an :class:`~llm_assist.experiments.config.ExperimentConfig` plus how
its table is laid out, and the paper's own numbers for the same table (nuPlan Val14, GPT-3/4),
which reports print beside ours for orientation. See ``docs/experiments.md``.
"""

from __future__ import annotations

from llm_assist.experiments.presets.base import Preset, ReferenceRow, reference_records
from llm_assist.experiments.presets.paper import PRESETS, architecture_preset

__all__ = [
    "PRESETS",
    "Preset",
    "ReferenceRow",
    "architecture_preset",
    "get_preset",
    "preset_names",
    "reference_records",
]


def get_preset(name: str) -> Preset:
    """A preset by name.

    Raises:
        KeyError: Unknown name (the message lists the known ones).
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown experiment preset {name!r}; known: {', '.join(PRESETS)}") from None


def preset_names() -> list[str]:
    """Names of all presets, in definition order."""
    return list(PRESETS)
