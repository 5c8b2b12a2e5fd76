"""Experiment configs: validation, file loading, presets, fingerprints."""

from __future__ import annotations

from pathlib import Path

import pytest

from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    PlannerSpec,
    ScenarioSetSpec,
    config_from_dict,
    load_config,
)
from llm_assist.experiments.presets import PRESETS, get_preset

TOML = """
name = "par-vs-pdm"
modes = ["nonreactive"]
seeds = [0, 1, 2]
timeout_s = 300

[llm]
preset = "scripted"
cache_mode = "off"

[[planners]]
name = "pdm_closed"
label = "PDM-Closed"

[[planners]]
name = "llm_assist_par"
label = "PAR"
params = { max_queries = 4, temperature = 1.0 }

[[scenarios]]
kind = "builtin"
per_type = 5
types = ["following_lane_with_lead"]

[table]
row_header = "Method"
baseline = "PDM-Closed"
"""


def test_toml_loads_to_the_same_config_as_code(tmp_path: Path) -> None:
    f = tmp_path / "exp.toml"
    f.write_text(TOML)
    cfg = load_config(f)
    assert cfg.name == "par-vs-pdm"
    assert cfg.modes == ("nonreactive",)
    assert cfg.seeds == (0, 1, 2)
    assert cfg.planner("PAR").params == {"max_queries": 4, "temperature": 1.0}
    assert cfg.scenarios[0].types == ("following_lane_with_lead",)
    assert cfg.table.baseline == "PDM-Closed"
    # A round trip through to_dict keeps everything, and so the fingerprint.
    again = config_from_dict(cfg.to_dict())
    assert again == cfg
    assert again.fingerprint() == cfg.fingerprint()


def test_yaml_and_json_load(tmp_path: Path) -> None:
    pytest.importorskip("yaml")
    y = tmp_path / "exp.yaml"
    y.write_text("name: y\nplanners:\n  - name: idm\nmodes: [reactive]\n")
    assert load_config(y).modes == ("reactive",)
    j = tmp_path / "exp.json"
    j.write_text('{"name": "j", "planners": [{"name": "idm"}]}')
    assert load_config(j).planners[0].label == "idm"


@pytest.mark.parametrize(("text", "needle"), [
    ('name = "x"\nplanners = [{name = "idm"}]\nworkerz = 2\n', "unknown key(s) ['workerz']"),
    ('name = "x"\n[[planners]]\nname = "idm"\nparamz = {}\n', "planners[0]: unknown key(s)"),
    ('name = "x"\n[[planners]]\nname = "idm"\n[llm]\npreset = "scripted"\ncolor = 1\n',
     "llm: unknown key(s) ['color']"),
    ('name = "x"\n[[planners]]\nname = "idm"\n[[scenarios]]\nkind = "folder"\n',
     "kind='folder' needs a path"),
    ('name = "x"\nmodes = ["open_loop"]\n[[planners]]\nname = "idm"\n', "modes must be"),
    ('name = "x"\n[[planners]]\nname = "idm"\n[[planners]]\nname = "idm"\n', "labels must be unique"),
    ('name = "x"\ntimeout_s = -1\n[[planners]]\nname = "idm"\n', "timeout_s must be a positive"),
    ('name = "x"\nseeds = [1, 1]\n[[planners]]\nname = "idm"\n', "seeds must not repeat"),
    ('planners = [{name = "idm"}]\n', "needs 'name' and 'planners'"),
    ('name = "x"\nplanners = [{name = "idm"}]\nray_address = "auto"\n', "needs backend='ray'"),
    ('name = "x\n', "syntax error"),
])
def test_bad_files_fail_with_a_clear_message(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(f)
    assert needle in str(err.value)
    assert str(f) in str(err.value)


def test_missing_file_and_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")
    f = tmp_path / "exp.ini"
    f.write_text("x")
    with pytest.raises(ConfigError, match="unknown config format"):
        load_config(f)


def test_base_preset_with_overrides(tmp_path: Path) -> None:
    f = tmp_path / "exp.toml"
    f.write_text('base = "queries"\nname = "q-small"\nmodes = ["reactive"]\n'
                 '[[scenarios]]\nkind = "builtin"\nper_type = 2\n')
    cfg = load_config(f)
    assert cfg.name == "q-small"
    assert [p.label for p in cfg.planners] == ["0", "1", "2", "4"]
    assert cfg.modes == ("reactive",)
    assert cfg.scenarios[0].per_type == 2
    f.write_text('base = "nope"\n')
    with pytest.raises(ConfigError, match="unknown experiment preset"):
        load_config(f)


def test_fingerprint_ignores_execution_settings() -> None:
    cfg = get_preset("main").config
    assert cfg.replace(workers=7, backend="ray", timeout_s=5.0).fingerprint() == cfg.fingerprint()
    assert cfg.replace(seeds=(0, 1)).fingerprint() != cfg.fingerprint()


def test_planner_params_are_json_values_and_seeding_is_inferred() -> None:
    with pytest.raises(ConfigError, match="not a JSON value"):
        PlannerSpec("idm", params={"x": object()})
    with pytest.raises(ConfigError, match="non-finite"):
        PlannerSpec("idm", params={"x": float("nan")})
    assert not PlannerSpec("pdm_closed").is_seeded
    assert PlannerSpec("llm_assist_par").is_seeded
    assert PlannerSpec("pdm_closed", seeded=True).is_seeded
    spec = PlannerSpec("x", params={"a": (1, 2)})
    assert spec.params == {"a": [1, 2]}  # tuples normalised so ids match files


def test_every_preset_is_valid_and_names_a_paper_table() -> None:
    expected = {"main", "proposals", "queries", "temperature", "brake", "architecture",
                "llm_only", "roc", "hard", "baselines", "smoke"}
    assert expected <= set(PRESETS)
    for p in PRESETS.values():
        assert isinstance(p.config, ExperimentConfig)
        assert p.paper_table
        labels = {x.label for x in p.config.planners}
        assert p.config.table.baseline is None or p.config.table.baseline in labels
        for ref in p.reference:
            assert len(ref.values) == 8
    main = PRESETS["main"].config
    assert {p.name for p in main.planners} == {"pdm_closed", "llm_assist_unc", "llm_assist_par",
                                                "search_assist"}
    assert [p.label for p in PRESETS["temperature"].config.planners] == [
        "0.2", "0.6", "1.0", "1.2", "1.4", "1.6", "2.0"]


def test_scenario_set_names_default_and_must_be_unique(tmp_path: Path) -> None:
    assert ScenarioSetSpec().name == "builtin"
    assert ScenarioSetSpec(subset="hard").name == "builtin-hard"
    assert ScenarioSetSpec(kind="folder", path=str(tmp_path)).name == tmp_path.name
    with pytest.raises(ConfigError, match="names must be unique"):
        ExperimentConfig("x", (PlannerSpec("idm"),),
                         scenarios=(ScenarioSetSpec(), ScenarioSetSpec()))


def test_llm_configs_share_the_cache_and_check_keys(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from llm_assist.experiments.config import LLMSpec
    from llm_assist.experiments.runner import llm_configs
    from llm_assist.experiments.store import ResultsStore

    cfg = ExperimentConfig("x", (PlannerSpec("llm_assist_par", label="PAR"),
                                 PlannerSpec("llm_assist_unc", label="GPT", llm="openai"),
                                 PlannerSpec("pdm_closed")),
                           llm=LLMSpec(preset="embedded"))
    store = ResultsStore.create_or_open(tmp_path / "res", cfg)
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(ConfigError, match="OPENAI_API_KEY"):
        llm_configs(cfg, store, workers=2)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-not-a-real-key")
    got = llm_configs(cfg, store, workers=2)
    assert set(got) == {None, "openai"}  # PDM-Closed needs none
    assert got[None].backend == "llamacpp" and got["openai"].backend == "openai"
    assert got[None].cache_path == got["openai"].cache_path == str(store.default_cache_path)
    assert got[None].n_threads is not None and got[None].n_threads >= 1
    replay = cfg.replace(llm=LLMSpec(preset="embedded", cache_mode="replay"))
    monkeypatch.delenv("OPENAI_API_KEY")
    assert llm_configs(replay, store, workers=1)["openai"].cache_mode == "replay"  # no key needed


def test_relative_paths_in_a_file_are_relative_to_the_file(tmp_path: Path) -> None:
    sub = tmp_path / "exp"
    sub.mkdir()
    (sub / "exp.toml").write_text('name = "r"\n[[planners]]\nname = "idm"\n[llm]\n'
                                  'cache_path = "cache/llm.sqlite"\n'
                                  '[[scenarios]]\nkind = "folder"\npath = "../scenarios"\n')
    cfg = load_config(sub / "exp.toml")
    assert cfg.scenarios[0].path == str((tmp_path / "scenarios").resolve())
    assert cfg.llm.cache_path == str((sub / "cache" / "llm.sqlite").resolve())
