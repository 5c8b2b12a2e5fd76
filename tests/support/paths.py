"""Locating the shared reference data (never part of the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def shared_data_dir(*parts: str) -> Path:
    """``../shared/data/<parts>`` relative to the project root, or skip the test with a reason."""
    path = PROJECT_ROOT.parent.joinpath("shared", "data", *parts)
    if not path.exists():
        pytest.skip(f"shared reference data not available ({'/'.join(('shared', 'data', *parts))}"
                    " next to the project root is absent)")
    return path
