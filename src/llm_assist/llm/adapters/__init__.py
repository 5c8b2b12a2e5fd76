"""LoRA adapters shipped with the package (package data) and how configs name them.

``taught`` is SmolLM2-135M-Instruct's adapter distilled from PDM-Closed's closed-loop parameter
search (``llm-assist llm dataset`` then ``llm-assist llm finetune``); its ``manifest.json``
records the data hash, seeds, hyper-parameters, base-model hash and validation scores.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from llm_assist.llm.errors import LLMConfigError

__all__ = ["TAUGHT", "TAUGHT_FILE", "resolve_adapter", "taught_manifest"]

TAUGHT = "taught"
"""The name configs use for the shipped adapter."""

TAUGHT_FILE = "smollm2-135m-par-lora.gguf"


def _package_file(name: str) -> Path:
    return Path(str(resources.files(__name__).joinpath(name)))


def resolve_adapter(adapter: str) -> Path:
    """The file an ``adapter`` setting names.

    Raises:
        LLMConfigError: The file does not exist.
    """
    path = _package_file(TAUGHT_FILE) if adapter == TAUGHT else Path(adapter)
    if not path.is_file():
        raise LLMConfigError(f"LoRA adapter not found: {path}")
    return path


def taught_manifest() -> dict[str, Any]:
    """The shipped adapter's manifest (empty if none is shipped)."""
    path = _package_file("manifest.json")
    if not path.is_file():
        return {}
    data = json.loads(path.read_text(encoding="utf-8"))
    return data if isinstance(data, dict) else {}
