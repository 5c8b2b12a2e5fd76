"""End to end with the real simulator, metrics and planners on tiny scenario files.

Planners are named by import path here so these tests do not depend on the registry (which
needs the opt-in ``LLM_ASSIST_ALLOW_IMPORT=1``, set for every test of this file); the registry
names are exercised in ``test_presets_run``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    LLMSpec,
    PlannerSpec,
    ScenarioSetSpec,
    TableSpec,
)
from llm_assist.experiments.execute import run_scenario_task
from llm_assist.experiments.rows import METRIC_COLUMNS
from llm_assist.experiments.runner import plan_tasks, run_experiment
from llm_assist.experiments.store import ResultsStore
from llm_assist.planners.registry import ALLOW_IMPORT_ENV
from tests.experiments.conftest import write_tiny_suite

ROOT = Path(__file__).resolve().parents[2]
IDM = "llm_assist.planners.baselines:IDMPlanner"
CV = "llm_assist.planners.baselines:ConstantVelocityPlanner"
REPLAY = "llm_assist.planners.baselines:LogReplayPlanner"
FAULTY = "tests.experiments.faulty:FaultyPlanner"


@pytest.fixture(scope="module")
def short_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six tiny 3-second scenarios."""
    return write_tiny_suite(tmp_path_factory.mktemp("short"), 6, num_iterations=30)


@pytest.fixture(autouse=True)
def _allow_import_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ALLOW_IMPORT_ENV, "1")


def _config(folder: Path, planners: tuple[PlannerSpec, ...], **kw: object) -> ExperimentConfig:
    return ExperimentConfig(
        "e2e", planners=planners, scenarios=(ScenarioSetSpec(kind="folder", path=str(folder)),),
        llm=LLMSpec(preset="scripted", cache_mode="off"), **kw)  # type: ignore[arg-type]


def _metric_view(results: Path) -> dict[tuple, tuple]:
    rows = ResultsStore.open_existing(results).read_table().to_pylist()
    return {(r["planner"], r["mode"], r["scenario_token"], r["seed"]):
            (r["status"], r["score"], *(r[m] for m in METRIC_COLUMNS), r["num_steps"])
            for r in rows}


def test_one_task_gives_an_evaluated_row_with_runtime_accounting(short_folder: Path,
                                                                 tmp_path: Path) -> None:
    cfg = _config(short_folder, (PlannerSpec(IDM, label="IDM"),), modes=("reactive",))
    store = ResultsStore.create_or_open(tmp_path / "res", cfg)
    task = plan_tasks(cfg, store)[0]
    row = run_scenario_task(task)
    assert row.status == "ok", row.error
    assert row.score is not None and 0.0 <= row.score <= 1.0
    assert set(row.metrics) == set(METRIC_COLUMNS)
    assert row.runtime.num_steps == 29  # 30 iterations -> 29 planned samples, as nuPlan
    assert 0 < row.runtime.planner_time_mean_s <= row.runtime.planner_time_max_s
    assert row.runtime.sim_time_s > 0 and row.runtime.eval_time_s > 0
    assert row.runtime.llm_requests == 0 and row.runtime.llm_call_rate == 0.0
    assert row.details["statistics"]["no_ego_at_fault_collisions"]


def test_a_planner_that_segfaults_aborts_or_hangs_loses_only_that_scenario(
        tmp_path: Path) -> None:
    # 1.2 s scenarios: a healthy run takes well under a second, so the timeout has margin.
    folder = write_tiny_suite(tmp_path / "suite", 6, num_iterations=12)
    planners = (
        PlannerSpec(FAULTY, label="Abort", params={"abort_on": "tiny-001"}),
        PlannerSpec(FAULTY, label="Segv", params={"segv_on": "tiny-002"}),
        PlannerSpec(FAULTY, label="Hang", params={"hang_on": "tiny-004"}),
    )
    cfg = _config(folder, planners, modes=("nonreactive",), timeout_s=8.0,
                  save_histories=True)
    summary = run_experiment(cfg, tmp_path / "res", workers=2, progress=False)
    assert (summary.total, summary.ok, summary.crashed, summary.timeouts) == (18, 15, 2, 1)
    rows = {(r.planner, r.scenario_token): r for r in ResultsStore.open_existing(
        tmp_path / "res").rows()}
    assert "SIGABRT" in (rows[("Abort", "tiny-001")].error or "")
    assert "SIGSEGV" in (rows[("Segv", "tiny-002")].error or "")
    assert rows[("Hang", "tiny-004")].status == "timeout"
    # The healthy runs of the same planners are complete and evaluated.
    assert rows[("Abort", "tiny-000")].status == "ok" and rows[("Hang", "tiny-005")].score is not None
    assert len(list((tmp_path / "res" / "histories").glob("*.hist.npz"))) == 15


def test_bad_planners_are_rejected_before_any_work(short_folder: Path, tmp_path: Path) -> None:
    cfg = _config(short_folder, (PlannerSpec(IDM, label="Bad", params={"no_such": 1}),
                                 PlannerSpec("llm_assist.nowhere:Planner", label="Missing")),
                  modes=("nonreactive",))
    with pytest.raises(ConfigError) as err:
        run_experiment(cfg, tmp_path / "res", workers=1, progress=False)
    assert "'Bad'" in str(err.value) and "no_such" in str(err.value)  # every problem, named
    assert "cannot import" in str(err.value)
    assert not (tmp_path / "res").exists()  # no results folder to clash with the fixed config


def test_a_planner_error_is_an_error_row(short_folder: Path, tmp_path: Path) -> None:
    cfg = _config(short_folder, (PlannerSpec(FAULTY, label="Raises",
                                             params={"raise_on": "tiny-001"}),),
                  modes=("nonreactive",))
    summary = run_experiment(cfg, tmp_path / "res", workers=1, progress=False)
    assert (summary.ok, summary.errors) == (5, 1)
    errors = {r.scenario_token: r.error or "" for r in
              ResultsStore.open_existing(tmp_path / "res").rows()}
    assert "raise_on" in errors["tiny-001"] and errors["tiny-000"] == ""


@pytest.mark.slow
def test_killing_a_real_benchmark_and_rerunning_the_command(tmp_path: Path) -> None:
    folder = write_tiny_suite(tmp_path / "suite", 8, num_iterations=30)
    cfg_file = tmp_path / "exp.toml"
    cfg_file.write_text(f"""
name = "kill-test"
modes = ["nonreactive", "reactive"]
[llm]
preset = "scripted"
cache_mode = "off"
[[planners]]
name = "{IDM}"
label = "IDM"
[[planners]]
name = "{CV}"
label = "CV"
[[scenarios]]
kind = "folder"
path = "{folder}"
""")
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "llm_assist.cli", "benchmark", "--config", str(cfg_file),
           "--out", str(out), "--workers", "2", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "parts").is_dir() and len(list((out / "parts").glob("*.parquet"))) >= 6:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[0].decode()[-3000:]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    store = ResultsStore.open_existing(out)
    before = store.done_ids()
    assert 6 <= len(before) < 32
    time.sleep(1.0)

    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert f"{32 - len(before)} run, {len(before)} already done, 0 failed" in again.stdout
    assert "Closed-Loop Reactive" in again.stdout  # the table in the paper's format
    ids = store.read_table().column("task_id").to_pylist()
    assert len(ids) == 32 == len(set(ids))
    assert set(ids) >= before
    events = store.events()
    start = max(i for i, e in enumerate(events) if e["event"] == "run_start")
    rerun = {e["task_id"] for e in events[start:] if e["event"] == "task_done"}
    assert rerun == set(ids) - before
    compacted = pq.read_table(out / "results.parquet").column("task_id").to_pylist()
    assert sorted(compacted) == sorted(ids)  # compaction after the resume absorbed every part
    assert not list((out / "parts").glob("*.parquet"))


def test_cli_benchmark_then_report(short_folder: Path, tmp_path: Path) -> None:
    import typer

    from llm_assist.cli.experiments import register

    app = typer.Typer()
    register(app)
    runner = CliRunner()
    listed = runner.invoke(app, ["benchmark", "--list"])
    assert listed.exit_code == 0 and "temperature" in listed.stdout
    cfg_file = tmp_path / "exp.toml"
    cfg_file.write_text(f"""
name = "cli"
modes = ["nonreactive"]
[llm]
preset = "scripted"
cache_mode = "off"
[[planners]]
name = "{IDM}"
label = "IDM"
[[planners]]
name = "{CV}"
label = "CV"
[[scenarios]]
kind = "folder"
path = "{short_folder}"
limit = 3
[table]
baseline = "IDM"
""")
    res = runner.invoke(app, ["benchmark", "--config", str(cfg_file), "--out",
                              str(tmp_path / "res"), "--workers", "1", "--no-progress"])
    assert res.exit_code == 0, res.stdout
    assert "Closed-Loop Non-Reactive" in res.stdout and "6 run, 0 already done" in res.stdout
    rep = runner.invoke(app, ["report", str(tmp_path / "res"), "--out", str(tmp_path / "rep"),
                              "--no-animations"])
    assert rep.exit_code == 0, rep.stdout
    assert (tmp_path / "rep" / "report.html").exists()
    bad = runner.invoke(app, ["benchmark", "--config", str(tmp_path / "nope.toml"), "--out",
                              str(tmp_path / "x")])
    assert bad.exit_code == 2 and "cannot read" in bad.output
    other = runner.invoke(app, ["benchmark", "--config", str(cfg_file), "--out",
                                str(tmp_path / "res"), "--seeds", "1,2"])
    assert other.exit_code == 2 and "different configuration" in other.output


def test_table_spec_and_reference_render(short_folder: Path, tmp_path: Path) -> None:
    cfg = _config(short_folder, (PlannerSpec(CV, label="CV"),), modes=("nonreactive",),
                  table=TableSpec("CV only", "Method"))
    run_experiment(cfg, tmp_path / "res", workers=1, progress=False)
    from llm_assist.cli.experiments import print_results

    print_results(tmp_path / "res")
