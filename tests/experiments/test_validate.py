"""Hostile and careless experiment configs: rejected up front, loudly, with a non-zero exit."""

from __future__ import annotations

import dataclasses
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from llm_assist.experiments import adapters
from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    LLMSpec,
    PlannerSpec,
    ScenarioSetSpec,
)
from llm_assist.experiments.presets import PRESETS
from llm_assist.experiments.runner import llm_configs, run_experiment
from llm_assist.experiments.store import ResultsStore
from llm_assist.experiments.validate import validate_experiment
from llm_assist.planners import registry
from llm_assist.planners.baselines import IDMPlanner
from tests.experiments.conftest import write_tiny_suite

FAULTY = "tests.experiments.faulty:FaultyPlanner"


@pytest.fixture(autouse=True)
def _no_opt_in(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(registry.ALLOW_IMPORT_ENV, raising=False)


@pytest.fixture()
def no_suite_building(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: object, **_k: object) -> list[Path]:
        raise AssertionError("a scenario suite was built before the config was validated")

    monkeypatch.setattr(adapters, "builtin_scenario_files", refuse)


def _builtin(*planners: PlannerSpec, llm: str = "scripted") -> ExperimentConfig:
    return ExperimentConfig("hostile", planners=planners, modes=("nonreactive",),
                            scenarios=(ScenarioSetSpec(kind="builtin", per_type=1),),
                            llm=LLMSpec(preset=llm, cache_mode="off"))


def _rejected(cfg: ExperimentConfig, out: Path) -> str:
    with pytest.raises(ConfigError) as err:
        run_experiment(cfg, out, workers=1, progress=False)
    assert not out.exists(), "a results folder was created for an invalid config"
    return str(err.value)


@pytest.mark.usefixtures("no_suite_building")
def test_unknown_planner_name_is_rejected_before_any_work(tmp_path: Path) -> None:
    msg = _rejected(_builtin(PlannerSpec("pdm_closd", label="typo")), tmp_path / "res")
    assert "unknown planner 'pdm_closd'" in msg and "pdm_closed" in msg


@pytest.mark.usefixtures("no_suite_building")
def test_invalid_pdm_and_assist_parameters_are_rejected(tmp_path: Path) -> None:
    cfg = _builtin(PlannerSpec("pdm_closed", label="PDM", params={"params": {"accel_max": -3}}),
                   PlannerSpec("pdm_closed", label="PDM2", params={"no_such_arg": 1}),
                   PlannerSpec("llm_assist_par", label="PAR",
                               params={"config": {"max_querys": 2}}),
                   PlannerSpec("idm", label="IDM"))
    msg = _rejected(cfg, tmp_path / "res")
    assert "'PDM'" in msg and "accel_max" in msg
    assert "'PDM2'" in msg and "no_such_arg" in msg
    assert "'PAR'" in msg and "max_querys" in msg
    assert "'IDM'" not in msg  # the valid planner is not blamed


@pytest.mark.usefixtures("no_suite_building")
def test_unknown_llm_preset_and_scenario_type_are_rejected(tmp_path: Path) -> None:
    assert "llm" in _rejected(_builtin(PlannerSpec("llm_assist_par"), llm="gpt-17"),
                              tmp_path / "a")
    cfg = _builtin(PlannerSpec("idm")).replace(
        scenarios=(ScenarioSetSpec(kind="builtin", types=("flying_car",)),))
    assert "flying_car" in _rejected(cfg, tmp_path / "b")
    cfg = _builtin(PlannerSpec("idm")).replace(
        scenarios=(ScenarioSetSpec(kind="folder", path=str(tmp_path / "nowhere")),))
    assert "does not exist" in _rejected(cfg, tmp_path / "c")


@pytest.mark.usefixtures("no_suite_building")
def test_an_import_path_in_a_config_runs_no_code_without_opt_in(tmp_path: Path) -> None:
    sentinel = tmp_path / "pwned"
    cfg = _builtin(PlannerSpec("os:system", params={"command": f"touch {sentinel}"}))
    msg = _rejected(cfg, tmp_path / "res")
    assert "--allow-import" in msg and "entry point" in msg
    assert not sentinel.exists()
    with pytest.raises(registry.ImportNotAllowedError):
        registry.resolve_planner("llm_assist.planners.baselines:IDMPlanner")


def test_import_paths_with_the_opt_in(monkeypatch: pytest.MonkeyPatch) -> None:
    factory = registry.resolve_planner("llm_assist.planners.baselines:IDMPlanner",
                                       allow_import=True)
    assert factory is IDMPlanner
    monkeypatch.setenv(registry.ALLOW_IMPORT_ENV, "1")
    assert registry.resolve_planner("llm_assist.planners.baselines:IDMPlanner") is IDMPlanner
    with pytest.raises(ImportError):
        registry.resolve_planner("llm_assist.planners.baselines:NoSuchPlanner")


def test_installed_plugins_register_by_entry_point(monkeypatch: pytest.MonkeyPatch) -> None:
    eps = [EntryPoint("plugin_idm_test", "llm_assist.planners.baselines:IDMPlanner",
                      registry.PLUGIN_GROUP),
           EntryPoint("idm", "os:system", registry.PLUGIN_GROUP)]  # cannot shadow a built-in
    monkeypatch.setattr(registry, "entry_points", lambda group: eps)
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    monkeypatch.setattr(registry, "_PLUGIN_NAMES", set())
    try:
        assert isinstance(registry.make_planner("plugin_idm_test"), IDMPlanner)
        assert registry.resolve_planner("idm") is IDMPlanner
        assert "plugin_idm_test" in registry.available_planners()
        assert adapters.planner_factory("plugin_idm_test") is not None  # no opt-in needed
    finally:
        registry.PLANNERS.pop("plugin_idm_test", None)


def test_every_preset_passes_validation(tmp_path: Path) -> None:
    for preset in PRESETS.values():
        cfg = preset.config.replace(llm=LLMSpec(preset="scripted", cache_mode="off"))
        cfg = cfg.replace(planners=tuple(
            dataclasses.replace(p, llm=None) for p in cfg.planners))  # no API keys here
        validate_experiment(cfg, llm_configs(cfg, ResultsStore(tmp_path / preset.name), 1))


def _cli() -> typer.Typer:
    from llm_assist.cli.experiments import register

    app = typer.Typer()
    register(app)
    return app


def _toml(path: Path, planner: str, params: str, folder: Path) -> Path:
    path.write_text(f"""
name = "exit-codes"
modes = ["nonreactive"]
[llm]
preset = "scripted"
cache_mode = "off"
[[planners]]
name = "{planner}"
params = {params}
[[scenarios]]
kind = "folder"
path = "{folder}"
""")
    return path


def test_cli_exits_non_zero_when_a_task_fails_and_on_a_hostile_config(tmp_path: Path) -> None:
    folder = write_tiny_suite(tmp_path / "suite", 3, num_iterations=12)
    runner = CliRunner()
    cfg = _toml(tmp_path / "faulty.toml", FAULTY, '{ raise_on = "tiny-001" }', folder)
    args = ["benchmark", "--config", str(cfg), "--workers", "1", "--no-progress"]
    res = runner.invoke(_cli(), [*args, "--out", str(tmp_path / "r1")])
    assert res.exit_code == 2 and "--allow-import" in res.output  # no opt-in: refused
    res = runner.invoke(_cli(), [*args, "--out", str(tmp_path / "r2"), "--allow-import"])
    assert res.exit_code == 1, res.output
    assert "3 run, 0 already done, 1 failed" in res.output and "task(s) failed" in res.output
    sentinel = tmp_path / "pwned"
    cfg = _toml(tmp_path / "os.toml", "os:system", f'{{ command = "touch {sentinel}" }}', folder)
    res = runner.invoke(_cli(), ["benchmark", "--config", str(cfg), "--out", str(tmp_path / "r3")])
    assert res.exit_code == 2 and "import path" in res.output
    assert not sentinel.exists() and not (tmp_path / "r3").exists()


def test_a_scenario_set_with_shared_tokens_names_the_files(tmp_path: Path) -> None:
    from llm_assist.experiments.tasks import resolve_scenario_set
    from llm_assist.world.files import load_scenario, save_scenario

    folder = write_tiny_suite(tmp_path / "suite", 2)
    save_scenario(load_scenario(folder / "tiny-000.scn.npz"), folder / "again.scn.npz")
    with pytest.raises(ConfigError, match=r"'tiny-000' in .*again\.scn\.npz.*tiny-000\.scn\.npz"):
        resolve_scenario_set(ScenarioSetSpec(kind="folder", path=str(folder)))
