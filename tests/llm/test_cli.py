"""``llm-assist llm check`` as the main CLI mounts it."""

from __future__ import annotations

import json

import pytest
import typer
from typer.testing import CliRunner

from llm_assist.cli import llm as llm_cli
from tests.llm.conftest import TEST_THREADS, needs_llama

main = typer.Typer()
main.add_typer(llm_cli.app, name="llm")  # exactly how src/llm_assist/cli.py mounts it
runner = CliRunner()


def test_check_scripted_prints_reply_latency_tokens() -> None:
    result = runner.invoke(main, ["llm", "check", "--backend", "scripted"])
    assert result.exit_code == 0, result.output
    for field in ("latency:", "tokens:", "reply:", "```python"):
        assert field in result.output


def test_check_json_output() -> None:
    result = runner.invoke(main, ["llm", "check", "-b", "scripted", "--grammar", "unc", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["backend"] == "scripted" and "waypoints" in json.loads(doc["text"])


def test_check_reports_typed_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LLM_CHECK_MISSING_KEY", raising=False)
    result = runner.invoke(main, ["llm", "check", "-b", "openai",
                                  "--api-key-env", "LLM_CHECK_MISSING_KEY"])
    assert result.exit_code == 1
    assert "LLM" in result.output and "LLM_CHECK_MISSING_KEY" in result.output
    result = runner.invoke(main, ["llm", "check", "-b", "no-such-preset"])
    assert result.exit_code == 1 and "unknown LLM preset" in result.output


@pytest.mark.llm
@needs_llama
def test_check_embedded_model() -> None:
    result = runner.invoke(main, ["llm", "check", "--max-tokens", "8", "--json",
                                  "--threads", str(TEST_THREADS)])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["model_id"].startswith("SmolLM2") and doc["completion_tokens"] >= 1
