"""The ``assist`` CLI commands (mounted on a fresh root app)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from llm_assist.cli.assist import register


def _app() -> typer.Typer:
    root = typer.Typer()

    @root.callback()
    def main() -> None:  # a root with a callback keeps "assist" as a sub-command
        """Test root."""

    register(root)
    return root


def test_prompt_commands() -> None:
    r = CliRunner().invoke(_app(), ["assist", "prompt", "par", "--base-args", "paper"])
    assert r.exit_code == 0, r.output
    assert '"accel_max": 5.0,' in r.output and "# Tips for Good Proposal" in r.output
    r = CliRunner().invoke(_app(), ["assist", "prompt", "par"])
    assert r.exit_code == 0 and '"accel_max": 1.5,' in r.output
    r = CliRunner().invoke(_app(), ["assist", "prompt", "unc", "--frame", "ego_aligned"])
    assert r.exit_code == 0 and "faces the positive x-axis" in r.output
    r = CliRunner().invoke(_app(), ["assist", "prompt", "xyz"])
    assert r.exit_code != 0
    r = CliRunner().invoke(_app(), ["assist", "prompt", "unc", "--prompt-file", "/nope.txt"])
    assert r.exit_code == 2 and "not found" in r.output


def test_parse_command(tmp_path: Path) -> None:
    f = tmp_path / "reply.txt"
    f.write_text("```python\naccel_max = 2\n```\nReasoning: ok")
    r = CliRunner().invoke(_app(), ["assist", "parse", "par", str(f)])
    assert r.exit_code == 0 and json.loads(r.output)["values"] == {"accel_max": 2.0}
    r = CliRunner().invoke(_app(), ["assist", "parse", "unc", "-"], input="Trajectory: [(1, 2)]")
    assert r.exit_code == 1 and json.loads(r.output)["code"] == "bad_length"
    r = CliRunner().invoke(_app(), ["assist", "parse", "par", str(tmp_path / "missing")])
    assert r.exit_code == 2
