"""The main job (``llm-assist demo``) end to end with the scripted solver, on one stalling type."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from llm_assist.cli import app
from llm_assist.cli import demo as demo_cli


def test_demo_prints_a_line_per_run_and_the_table(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(demo_cli, "DEMO_TYPES", ("hard_stopped_vehicle_blocking_lane",))
    out = tmp_path / "demo"
    res = CliRunner().invoke(app, ["demo", "--llm", "solver", "--out", str(out),
                                   "--workers", "1", "--timeout", "5"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    runs = [ln for ln in lines if ln.startswith("[") and "/3]" in ln]
    assert len(runs) == 3, res.output  # PDM-Closed, PAR and search-assist, one line each
    table = res.output[res.output.index("| Challenge"):]
    assert "LLM-Assist PAR" in table and "Search-assist" in table and "PDM-Closed" in table
    par = next(ln for ln in table.splitlines() if "LLM-Assist PAR" in ln)
    pdm = next(ln for ln in table.splitlines() if "| PDM-Closed" in ln)
    score = lambda ln: float(ln.split("|")[3].split()[0].strip("*"))  # noqa: E731
    assert score(par) > score(pdm)
    assert "3 run, 0 already done, 0 failed" in res.output


def test_demo_seed_and_threads_reach_the_experiment() -> None:
    """``--seed`` picks unseen scenarios for the taught model; ``--threads`` reaches it too."""
    cfg = demo_cli.demo_config(llm="embedded-base", threads=1, seed=101)
    (scenarios,) = cfg.scenarios
    assert scenarios.seed == 101 and scenarios.types == demo_cli.DEMO_TYPES
    assert cfg.llm.preset == "embedded-base" and dict(cfg.llm.overrides) == {"n_threads": 1}
    # The default: the taught model on seeds its training never saw.
    default = demo_cli.demo_config()
    assert default.scenarios[0].seed == 100 and default.llm.preset == "embedded"
    assert not dict(demo_cli.demo_config(llm="openai", threads=2).llm.overrides)
