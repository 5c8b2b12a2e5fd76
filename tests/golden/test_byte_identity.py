"""Scenario files, histories and stored metric results are byte-identical to the recorded ones."""

from __future__ import annotations

import json

import pytest

from tests.golden.bytes import HASHES, compute


@pytest.mark.slow
def test_outputs_match_recorded_hashes() -> None:
    recorded = json.loads(HASHES.read_text())
    current = compute()
    assert sorted(current) == sorted(recorded)
    differing = [k for k in sorted(recorded) if current[k] != recorded[k]]
    assert not differing, f"outputs changed (re-record only for a deliberate format change): {differing}"
