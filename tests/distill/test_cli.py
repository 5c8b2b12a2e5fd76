"""``llm-assist llm dataset`` / ``finetune``: bad requests are clear errors with exit code 2."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from llm_assist.cli import app as main

runner = CliRunner()


def test_dataset_refuses_evaluation_seeds_and_unknown_groups(tmp_path: Path) -> None:
    out = str(tmp_path / "d.jsonl")
    res = runner.invoke(main, ["llm", "dataset", "--out", out, "--groups", "hard:95-105"])
    assert res.exit_code == 2 and "training seeds 0-99" in res.output
    res = runner.invoke(main, ["llm", "dataset", "--out", out, "--groups", "nuplan:0-1"])
    assert res.exit_code == 2 and "GROUP" in res.output
    res = runner.invoke(main, ["llm", "dataset", "--out", out, "--groups", "hard:0-1",
                               "--types", "no_such_type"])
    assert res.exit_code == 2 and "no scenario type matches" in res.output
    res = runner.invoke(main, ["llm", "dataset", "--out", out, "--ties", "nearest"])
    assert res.exit_code == 2 and "'keep', 'used'" in res.output
    assert not Path(out).exists()


def test_finetune_rejects_a_missing_or_leaking_dataset(tmp_path: Path) -> None:
    res = runner.invoke(main, ["llm", "finetune", "--data", str(tmp_path / "none.jsonl"),
                               "--out", str(tmp_path / "a.gguf")])
    assert res.exit_code == 2 and "dataset not found" in res.output
    leak = tmp_path / "leak.jsonl"
    leak.write_text('{"id": "x#0", "messages": [{"role": "system", "content": "s"}, '
                    '{"role": "user", "content": "u"}], "reply": "r", '
                    '"provenance": {"seed": 123}}\n')
    res = runner.invoke(main, ["llm", "finetune", "--data", str(leak), "--out",
                               str(tmp_path / "a.gguf")])
    assert res.exit_code == 2 and "evaluation seeds [123]" in res.output
    assert not (tmp_path / "a.gguf").exists()
