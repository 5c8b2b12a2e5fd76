"""Pinning a built-in suite's generator version in an experiment, and refusing to resume a
results folder made with another version (it would mix versions in one report)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from llm_assist.experiments.adapters import pin_suite_version
from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    LLMSpec,
    PlannerSpec,
    ScenarioSetSpec,
    config_from_dict,
    load_config,
)
from llm_assist.experiments.runner import RunSummary, run_experiment
from llm_assist.experiments.store import ResultsStore, StoreError
from llm_assist.experiments.tasks import file_digest, resolve_scenario_set, suite_versions
from llm_assist.experiments.validate import validate_experiment
from llm_assist.scenarios.builtin.suite import (
    REPRODUCIBLE_VERSIONS,
    SUITE_VERSIONS,
    generate_scenario,
)
from llm_assist.world.files import save_scenario
from tests.experiments.fakes import fake_task

TYPE = "starting_left_turn"
OLD, NEW = "val14-3", SUITE_VERSIONS["val14"]
KNOWN = ", ".join(REPRODUCIBLE_VERSIONS["val14"])


def _set(version: str | None = None) -> ScenarioSetSpec:
    return ScenarioSetSpec(kind="builtin", suite="val14", types=(TYPE,), per_type=1,
                           suite_version=version)


def _config(version: str | None = None) -> ExperimentConfig:
    return ExperimentConfig(name="pinned", planners=(PlannerSpec("idm", seeded=False),),
                            modes=("nonreactive",), scenarios=(_set(version),),
                            llm=LLMSpec(preset="scripted", cache_mode="off"))


def _run(cfg: ExperimentConfig, out: Path, cache: Path) -> RunSummary:
    return run_experiment(cfg, out, workers=1, progress=False, task_fn=fake_task,
                          cache_dir=cache)


def test_a_pinned_set_generates_that_versions_scenario(builtin_cache: Path,
                                                       tmp_path: Path) -> None:
    assert NEW != OLD
    expected = save_scenario(generate_scenario(TYPE, 0, 0, "val14", version=OLD), tmp_path)
    (ref,) = resolve_scenario_set(_set(OLD), builtin_cache)
    assert ref.digest == file_digest(expected)
    (current,) = resolve_scenario_set(_set(), builtin_cache)
    assert current.digest != ref.digest and current.token == ref.token
    assert suite_versions(_config(OLD)) == {"builtin-val14": OLD}
    assert suite_versions(_config()) == {"builtin-val14": NEW}


def test_a_config_file_pins_the_version(tmp_path: Path) -> None:
    path = tmp_path / "exp.toml"
    path.write_text(f"""
name = "old"
[[planners]]
name = "idm"
[[scenarios]]
suite = "val14"
suite_version = "{OLD}"
""")
    cfg = load_config(path)
    assert cfg.scenarios[0].suite_version == OLD
    assert config_from_dict(cfg.to_dict()) == cfg
    # The pin stays out of the fingerprint: folders from before it resume under the same one.
    assert cfg.fingerprint() == cfg.replace(scenarios=(ScenarioSetSpec(suite="val14"),)
                                            ).fingerprint()


def test_an_unknown_version_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        validate_experiment(_config("val14-9"), {}, planners=False)
    assert "builtin-val14" in str(err.value) and f"choose from {KNOWN}" in str(err.value)
    with pytest.raises(ConfigError, match=f"choose from {KNOWN}"):
        run_experiment(_config("val14-9"), tmp_path / "res", task_fn=fake_task, progress=False)
    assert not (tmp_path / "res").exists()
    with pytest.raises(ConfigError, match="only applies to kind='builtin'"):
        ScenarioSetSpec(kind="folder", path=str(tmp_path), suite_version=OLD)
    with pytest.raises(ConfigError, match="belongs to no built-in scenario set"):
        pin_suite_version((_set(),), "interplan-2")
    assert pin_suite_version((_set(),), OLD) == (_set(OLD),)


def test_resuming_with_another_version_is_refused(builtin_cache: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    first = _run(_config(OLD), out, builtin_cache)
    assert first.ran == 1
    meta = json.loads((out / "experiment.json").read_text())
    assert meta["suite_versions"] == {"builtin-val14": OLD}
    again = _run(_config(OLD), out, builtin_cache)  # the same version resumes
    assert again.ran == 0 and again.skipped == 1
    with pytest.raises(StoreError) as err:
        _run(_config(), out, builtin_cache)
    msg = str(err.value)
    assert f"suite version {OLD}, but this run asks for {NEW}" in msg
    assert f'suite_version = "{OLD}"' in msg
    assert len(ResultsStore.open_existing(out).rows()) == 1


def test_folders_from_before_the_record(builtin_cache: Path, tmp_path: Path) -> None:
    def forget_record(out: Path) -> None:
        meta_path = out / "experiment.json"
        meta = json.loads(meta_path.read_text())
        del meta["suite_versions"]
        meta_path.write_text(json.dumps(meta))

    old, new = tmp_path / "old", tmp_path / "new"
    _run(_config(OLD), old, builtin_cache)
    _run(_config(), new, builtin_cache)
    forget_record(old)
    forget_record(new)
    # The version is read from the scenario files the rows name.
    with pytest.raises(StoreError, match=f"suite version {OLD}, but this run asks for {NEW}"):
        _run(_config(), old, builtin_cache)
    assert _run(_config(OLD), old, builtin_cache).ran == 0
    # A folder of the current version resumes unchanged, and gets the record.
    assert _run(_config(), new, builtin_cache).ran == 0
    assert json.loads((new / "experiment.json").read_text())["suite_versions"] == {
        "builtin-val14": NEW}


def test_cli_benchmark_refuses_another_version(builtin_cache: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from llm_assist.cli.experiments import register

    monkeypatch.setenv("LLM_ASSIST_CACHE", str(builtin_cache))
    cfg_file = tmp_path / "exp.toml"
    cfg_file.write_text(f"""
name = "pinned"
modes = ["nonreactive"]
[llm]
preset = "scripted"
cache_mode = "off"
[[planners]]
name = "idm"
[[scenarios]]
suite = "val14"
types = ["{TYPE}"]
per_type = 1
suite_version = "{OLD}"
""")
    out = tmp_path / "res"
    _run(load_config(cfg_file), out, builtin_cache)
    app = typer.Typer()
    register(app)
    runner = CliRunner()
    unpinned = cfg_file.read_text().replace(f'suite_version = "{OLD}"', "")
    cfg_file.write_text(unpinned)
    res = runner.invoke(app, ["benchmark", "--config", str(cfg_file), "--out", str(out),
                              "--workers", "1", "--no-progress"])
    assert res.exit_code == 2, res.output
    assert OLD in res.output and NEW in res.output and "another --out" in res.output
    bad = runner.invoke(app, ["benchmark", "--config", str(cfg_file), "--out", str(out),
                              "--suite-version", "interplan-2"])
    assert bad.exit_code == 2 and "belongs to no built-in scenario set" in bad.output
