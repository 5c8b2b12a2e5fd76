"""`scenarios select --hardest`, the calibration table and the suite field of scenario sets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llm_assist.cli import app
from llm_assist.experiments.calibration import calibration_markdown
from llm_assist.experiments.config import BUILTIN_SUITES, ConfigError, ScenarioSetSpec
from llm_assist.experiments.presets import get_preset
from llm_assist.experiments.presets.calibration import PUBLISHED, PUBLISHED_SCORE
from llm_assist.experiments.rows import METRIC_COLUMNS, ScenarioRow
from llm_assist.experiments.runner import run_experiment
from llm_assist.experiments.select import SELECTION_FILE, SelectionError, hardest
from llm_assist.scenarios import SUITES
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import safe_fake_task


def _row(token: str, planner: str, mode: str, score: float | None, status: str = "ok",
         stype: str = "t") -> ScenarioRow:
    metrics = {m: 1.0 for m in METRIC_COLUMNS} if score is not None else {}
    return ScenarioRow(task_id=f"{token}-{planner}-{mode}", experiment="x", planner=planner,
                       planner_name=planner.lower(), planner_params={}, mode=mode,
                       scenario_set="s", scenario_token=token, scenario_type=stype,
                       scenario_digest="d", seed=None, status=status,  # type: ignore[arg-type]
                       score=score, metrics=metrics)


def test_hardest_ranks_by_mean_score_and_counts_failures_as_zero() -> None:
    rows = [_row("a", "P", "nonreactive", 0.9), _row("a", "P", "reactive", 0.1),
            _row("b", "P", "nonreactive", 0.4), _row("b", "P", "reactive", 0.4),
            _row("c", "P", "nonreactive", None, "error"), _row("c", "P", "reactive", 0.9),
            _row("d", "P", "nonreactive", 1.0), _row("a", "Q", "nonreactive", 0.0)]
    picked = hardest(rows, "P", 2)
    assert [p.token for p in picked] == ["b", "c"]
    assert picked[0].score == pytest.approx(0.4) and picked[1].score == pytest.approx(0.45)
    assert [p.token for p in hardest(rows, "p", 1, mode="reactive")] == ["a"]  # registry name
    with pytest.raises(SelectionError, match="no rows of planner 'Z'"):
        hardest(rows, "Z", 1)
    with pytest.raises(SelectionError, match="at least 1"):
        hardest(rows, "P", 0)


def test_select_cli_copies_the_hardest_files(tiny_folder: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    run_experiment(fake_config(tiny_folder), run, workers=1, progress=False,
                   task_fn=safe_fake_task)
    out = tmp_path / "hard"
    res = CliRunner().invoke(app, ["scenarios", "select", str(run), "--hardest", "3",
                                   "--planner", "Base", "--out", str(out)])
    assert res.exit_code == 0, res.output
    listing = json.loads((out / SELECTION_FILE).read_text())
    assert listing["count"] == 3 and len(list(out.glob("*.scn.npz"))) == 3
    scores = [s["score"] for s in listing["scenarios"]]
    assert scores == sorted(scores)
    bad = CliRunner().invoke(app, ["scenarios", "select", str(run), "--hardest", "3",
                                   "--planner", "Nope", "--out", str(out)])
    assert bad.exit_code == 2 and "no rows of planner" in bad.output
    missing = CliRunner().invoke(app, ["scenarios", "select", str(tmp_path / "none"),
                                       "--hardest", "1", "--planner", "Base", "--out", str(out)])
    assert missing.exit_code == 2 and "not a results folder" in missing.output


def test_calibration_table_marks_targets() -> None:
    rows = [_row(f"s{i}", "PDM-Closed", "nonreactive", 0.92, stype=f"t{i % 2}")
            for i in range(4)]
    rows += [_row(f"s{i}", "IDM", "nonreactive", 0.5) for i in range(4)]
    md = calibration_markdown(rows, PUBLISHED, PUBLISHED_SCORE, planners=["PDM-Closed", "IDM"])
    lines = md.splitlines()
    pdm = next(line for line in lines if line.startswith("| PDM-Closed | NR"))
    assert "| 92.0 |" in pdm and pdm.rstrip().endswith("| -1.0 | yes |")
    idm = next(line for line in lines if line.startswith("| IDM | NR"))
    assert idm.rstrip().endswith("| -26.0 | no |")
    assert any(line.startswith("| *published* | NR | | 92.5") for line in lines)
    assert any(line.startswith("| t0 |") for line in lines)


def test_suite_field_validates_and_keeps_old_identities() -> None:
    assert BUILTIN_SUITES == SUITES
    easy = ScenarioSetSpec(kind="builtin")
    assert "suite" not in easy.identity() and easy.name == "builtin"
    cal = ScenarioSetSpec(kind="builtin", suite="val14")
    assert cal.identity()["suite"] == "val14" and cal.name == "builtin-val14"
    with pytest.raises(ConfigError, match="suite must be one of"):
        ScenarioSetSpec(kind="builtin", suite="nuplan")
    with pytest.raises(ConfigError, match="only applies to kind='builtin'"):
        ScenarioSetSpec(kind="folder", path=".", suite="val14")
    for name in ("calibration", "interplan"):
        cfg = get_preset(name).config
        assert cfg.scenarios[0].seed >= 100  # reported on the held-out seeds
        assert [p.label for p in cfg.planners] == ["PDM-Closed", "IDM", "Log replay"]
