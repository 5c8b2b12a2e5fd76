"""The Ray backend on a local cluster started by the test: same rows as the local pool."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from llm_assist.experiments.config import PlannerSpec
from llm_assist.experiments.runner import run_experiment
from llm_assist.experiments.store import ResultsStore
from tests.experiments.conftest import fake_config
from tests.experiments.fakes import fake_task
from tests.experiments.test_end_to_end import IDM, REPLAY, _config, _metric_view

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    """One local Ray cluster (2 CPUs, loopback) for the module: starting one takes seconds.

    The end-to-end configs name planners by import path, which needs the opt-in; Ray's workers
    take their environment from the cluster, so it is set before the cluster starts."""
    import ray

    from llm_assist.experiments.ray_executor import init_local_ray
    from llm_assist.planners.registry import ALLOW_IMPORT_ENV

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(ALLOW_IMPORT_ENV, "1")
        init_local_ray(ray, num_cpus=2)
        yield ray
        ray.shutdown()


def _view(results: Path) -> dict[str, tuple]:
    rows = ResultsStore.open_existing(results).read_table().to_pylist()
    return {r["task_id"]: (r["status"], r["score"], r["no_ego_at_fault_collisions"],
                           r["min_predicted_score"]) for r in rows}


def test_timeouts_and_crashes_on_ray_match_the_local_pool(ray_cluster: Any, tiny_folder: Path,
                                                          tmp_path: Path) -> None:
    cfg = fake_config(tiny_folder, seeds=(0, 1), planners=(
        PlannerSpec("fake", label="A", params={"quality": 0.7, "abort_on": "tiny-001"}),
        PlannerSpec("fake", label="B", params={"quality": 0.9, "hang_on": "tiny-004"}),
    ), timeout_s=6.0)
    local = run_experiment(cfg, tmp_path / "local", workers=2, progress=False, task_fn=fake_task)
    remote = run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False,
                            task_fn=fake_task)
    assert (local.ok, local.timeouts, local.crashed) == (44, 2, 2)
    assert (remote.ok, remote.timeouts, remote.crashed) == (44, 2, 2)
    assert _view(tmp_path / "local") == _view(tmp_path / "ray")


def test_real_planners_give_identical_metrics_on_ray(ray_cluster: Any, tmp_path: Path) -> None:
    from tests.experiments.conftest import write_tiny_suite

    folder = write_tiny_suite(tmp_path / "suite", 4, num_iterations=30)
    cfg = _config(folder, (PlannerSpec(IDM, label="IDM", seeded=False),
                           PlannerSpec(REPLAY, label="Replay", seeded=False)))
    run_experiment(cfg, tmp_path / "local", workers=2, progress=False)
    run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False)
    a, b = _metric_view(tmp_path / "local"), _metric_view(tmp_path / "ray")
    assert len(a) == 2 * 2 * 4 and a == b  # planners x modes x scenarios
    assert all(v[0] == "ok" for v in a.values())


# ------------------------------------------------------------------------------------ presets
def _main_on_one_builtin_scenario(tmp_path: Path, llm: str, **changes: Any) -> Any:
    """The main-table preset restricted to one built-in scenario where PDM calls for help."""
    from llm_assist.experiments.config import LLMSpec, ScenarioSetSpec
    from llm_assist.experiments.presets import get_preset

    cfg = get_preset("main").config
    return cfg.replace(
        scenarios=(ScenarioSetSpec(kind="builtin", types=("starting_left_turn",), per_type=1),),
        llm=LLMSpec(preset=llm, cache_mode="record", cache_path=str(tmp_path / "cache.sqlite")),
        **changes)


def _scores(results: Path) -> dict[tuple, tuple]:
    from llm_assist.experiments.rows import METRIC_COLUMNS

    rows = ResultsStore.open_existing(results).read_table().to_pylist()
    return {(r["planner"], r["mode"], r["scenario_token"], r["seed"]):
            (r["status"], r["score"], *(r[m] for m in METRIC_COLUMNS), r["llm_requests"],
             r["llm_steps"], r["min_predicted_score"]) for r in rows}


def test_main_table_with_the_scripted_llm_local_vs_ray(ray_cluster: Any, tmp_path: Path,
                                                       builtin_cache: Path) -> None:
    cfg = _main_on_one_builtin_scenario(tmp_path, "scripted", modes=("reactive",))
    local = run_experiment(cfg, tmp_path / "local", workers=2, progress=False,
                           cache_dir=builtin_cache)
    remote = run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False,
                            cache_dir=builtin_cache)
    assert local.total == remote.total == 4 and local.ok == remote.ok == 4
    a, b = _scores(tmp_path / "local"), _scores(tmp_path / "ray")
    assert a == b
    # PDM-Closed asks for help in the reactive run: the LLM planners were invoked.
    assert a[("LLM-Assist PAR", "reactive", "starting_left_turn-0-000", 0)][-3] > 0
    assert a[("PDM-Closed", "reactive", "starting_left_turn-0-000", None)][-1] < 1.0


@pytest.mark.llm
@pytest.mark.timeout(1800)
def test_the_embedded_model_local_vs_ray_through_the_shared_cache(ray_cluster: Any,
                                                                  tmp_path: Path) -> None:
    """PAR with the real in-process model, asked at every step of a short scenario; Ray then
    gets every reply from the cache the local run recorded."""
    from llm_assist.experiments.config import (
        ExperimentConfig,
        LLMSpec,
        PlannerSpec,
        ScenarioSetSpec,
    )
    from tests.experiments.conftest import write_tiny_suite

    folder = write_tiny_suite(tmp_path / "suite", 1, num_iterations=5)  # 4 steps, 4 calls
    cfg = ExperimentConfig(
        "embedded", planners=(PlannerSpec("llm_assist_par", label="PAR", params={
            "config": {"max_queries": 1, "trigger": {"always": True}, "persist": "step",
                       "include_score_table": False, "scene": {"max_entities": 2}}}),),
        modes=("reactive",), scenarios=(ScenarioSetSpec(kind="folder", path=str(folder)),),
        llm=LLMSpec(preset="embedded", cache_mode="record",
                    cache_path=str(tmp_path / "cache.sqlite")), timeout_s=1200.0)
    local = run_experiment(cfg, tmp_path / "local", workers=1, progress=False)
    (row,) = ResultsStore.open_existing(tmp_path / "local").rows()
    assert local.ok == 1, row.error
    assert row.runtime.llm_steps == row.runtime.num_steps == 4
    assert row.runtime.llm_requests == 4 and row.runtime.prompt_tokens > 0
    remote = run_experiment(cfg, tmp_path / "ray", backend="ray", progress=False)
    assert remote.ok == 1
    assert _scores(tmp_path / "local") == _scores(tmp_path / "ray")
