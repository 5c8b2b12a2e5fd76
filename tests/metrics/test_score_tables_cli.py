"""Scenario score, aggregation, paper tables, file export, CLI, registry and input errors."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import typer
from typer.testing import CliRunner

from llm_assist.cli.metrics import register
from llm_assist.core.indices import EgoIndex, ObjectType
from llm_assist.metrics import (
    CLOSED_LOOP,
    EvaluationError,
    MetricResult,
    MetricsConfig,
    aggregate,
    evaluate_history,
    registry,
    scenario_score,
)
from llm_assist.metrics.export import write_results
from llm_assist.metrics.tables import PAPER_COLUMNS, scenario_rows, summary_markdown, summary_rows
from llm_assist.world import files
from tests.metrics.scenes import H, actor, ego_motion, evaluate, scene


def _result(name: str, score: float | None) -> MetricResult:
    return MetricResult(name, "Planning", score, None, ())


def test_scenario_score_formula() -> None:
    results = {
        "no_ego_at_fault_collisions": _result("no_ego_at_fault_collisions", 0.5),
        "drivable_area_compliance": _result("drivable_area_compliance", 1.0),
        "ego_is_making_progress": _result("ego_is_making_progress", 1.0),
        "driving_direction_compliance": _result("driving_direction_compliance", 0.5),
        "ego_progress_along_expert_route": _result("ego_progress_along_expert_route", 0.8),
        "time_to_collision_within_bound": _result("time_to_collision_within_bound", 0.0),
        "speed_limit_compliance": _result("speed_limit_compliance", 0.9),
        "ego_is_comfortable": _result("ego_is_comfortable", 1.0),
        "ego_jerk": _result("ego_jerk", None),
    }
    parts = scenario_score(results, CLOSED_LOOP)
    assert parts.score == pytest.approx(0.25 * (5 * 0.8 + 5 * 0.0 + 4 * 0.9 + 2 * 1.0) / 16)
    assert set(parts.multipliers) == set(CLOSED_LOOP.multipliers)
    assert parts.weighted["speed_limit_compliance"] == (0.9, 4.0)
    only_mult = {k: v for k, v in results.items() if k in CLOSED_LOOP.multipliers}
    assert scenario_score(only_mult, CLOSED_LOOP).score == 0.0  # no weights -> 0


def _two_runs() -> list:  # type: ignore[type-arg]
    good = evaluate(ego_motion(H, 10.0, 0.0, 10.0))
    crash_ego = ego_motion(H, 20.0, 0.0, 10.0)
    lead = actor("lead", ObjectType.VEHICLE, 20.0 + 4.049 + 20.0 + 2.3, 0.0, 5.0)
    history, scenario = scene(crash_ego, [lead], token="crash")
    bad = evaluate_history(replace(history, scenario_type="other"), scenario)
    return [good, bad]


def test_aggregate_is_plain_mean_and_per_type() -> None:
    evals = _two_runs()
    agg = aggregate(evals)
    assert agg.overall.num_scenarios == 2
    assert agg.overall.score == pytest.approx((evals[0].score + evals[1].score) / 2)
    assert set(agg.per_type) == {"hand_built", "other"}
    assert agg.per_type["other"].metric_scores["no_ego_at_fault_collisions"] == 0.0
    with pytest.raises(ValueError, match="twice"):
        aggregate([evals[0], evals[0]])


def test_tables_paper_format() -> None:
    agg = aggregate(_two_runs())
    rows = summary_rows(agg)
    assert [r["group"] for r in rows] == ["all", "hand_built", "other"]
    assert list(rows[0])[2:] == [t for t, _ in PAPER_COLUMNS]
    assert rows[0]["Collisions"] == pytest.approx(50.0)
    md = summary_markdown(agg, "T")
    assert "| Score | Collisions | TTC | Drivable | Comfort | Progress | Speed Limit | Direction |" in md
    flat = scenario_rows(_two_runs())
    assert "time_to_collision_within_bound.min_time_to_collision" in flat[0]
    assert "drivable_area_compliance.corners_in_drivable_area.corners_in_drivable_area" in flat[0]
    assert flat[1]["no_ego_at_fault_collisions.max_collision_energy_with_vehicles"] == 2.5
    assert flat[0]["no_ego_at_fault_collisions.max_collision_energy_with_vehicles"] is None


def test_write_results(tmp_path: Path) -> None:
    agg, paths = write_results(_two_runs(), tmp_path / "out", title="demo")
    names = {p.name for p in paths}
    assert {"scenarios.parquet", "scenarios.csv", "summary.parquet", "summary.csv",
            "summary.md"} <= names
    table = pq.read_table(tmp_path / "out" / "scenarios.parquet")
    assert table.num_rows == 2 and "score" in table.column_names
    detail = json.loads((tmp_path / "out" / "evaluations" / "crash.json").read_text())
    assert detail["metrics"]["time_to_collision_within_bound"]["time_series"]["values"][0] == "inf"
    assert agg.overall.num_scenarios == 2


def test_cli_evaluate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """End to end through the CLI, with a stand-in history reader (one history per file)."""
    histories = {}
    scen_dir = tmp_path / "scenarios"
    scen_dir.mkdir()
    for i, speed in enumerate((10.0, 6.0)):
        history, scenario = scene(ego_motion(H, 10.0, 0.0, speed), token=f"run{i}")
        files.save_scenario(scenario, scen_dir)
        path = tmp_path / "hist" / f"run{i}.hist.npz"
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"placeholder")
        histories[path.name] = history
    (tmp_path / "hist" / "broken.hist.npz").write_bytes(b"junk")

    def load(p: Path):  # type: ignore[no-untyped-def]
        if p.name not in histories:
            raise ValueError("not a history file")
        return histories[p.name]

    import llm_assist.sim.history as hist_module
    monkeypatch.setattr(hist_module, "load_history", load, raising=False)
    app = typer.Typer()
    register(app)

    @app.callback()
    def _root() -> None:
        """Root."""

    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["evaluate", str(tmp_path / "hist"), "--out", str(out),
                                   "--scenarios", str(scen_dir), "--no-details"],
                             env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "2 evaluated, 1 skipped" in res.output, res.output
    assert "Collisions" in res.output
    assert (out / "summary.md").exists() and (out / "scenarios.csv").exists()
    res = CliRunner().invoke(app, ["evaluate", str(tmp_path / "hist"), "--out", str(out)])
    assert res.exit_code != 0 and "--scenarios" in res.output


def test_registry_rejects_duplicates_and_unknown() -> None:
    assert "time_to_collision_within_bound" in registry.names()
    with pytest.raises(ValueError, match="already registered"):
        registry.register("ego_jerk", lambda ctx: _result("ego_jerk", None))
    with pytest.raises(KeyError, match="unknown metric"):
        registry.get("no_such_metric")
    history, scenario = scene(ego_motion(H, 10.0, 0.0, 10.0))
    with pytest.raises(KeyError):
        evaluate_history(history, scenario, metrics=("no_such_metric",))


def test_subset_of_metrics_and_dependencies() -> None:
    history, scenario = scene(ego_motion(H, 10.0, 0.0, 10.0))
    ev = evaluate_history(history, scenario, metrics=("ego_is_making_progress",))
    assert list(ev.metrics) == ["ego_is_making_progress"]
    assert ev.score == 0.0  # no weighted metric -> weighted average 0


def test_bad_inputs_raise_evaluation_error() -> None:
    history, scenario = scene(ego_motion(H, 10.0, 0.0, 10.0))
    short = replace(history, time_us=history.time_us[:3], ego_states=history.ego_states[:3])
    with pytest.raises(EvaluationError, match="at least"):
        evaluate_history(short, scenario)
    nan = history.ego_states.copy()
    nan[5, EgoIndex.X] = np.nan
    with pytest.raises(EvaluationError, match="non-finite"):
        evaluate_history(replace(history, ego_states=nan), scenario)
    with pytest.raises(EvaluationError, match="increasing"):
        evaluate_history(replace(history, time_us=history.time_us[::-1].copy()), scenario)
    with pytest.raises(EvaluationError, match="scenario"):
        evaluate_history(replace(history, scenario_token="other"), scenario)


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        MetricsConfig(ttc_time_step_s=0.0)
    with pytest.raises(ValueError):
        MetricsConfig(direction_compliance_m=3.0, direction_violation_m=2.0)
    with pytest.raises(ValueError):
        MetricsConfig(weights={"ego_is_comfortable": -1.0})
    cfg = MetricsConfig(weights={"ego_is_comfortable": 1.0})
    assert cfg.to_dict()["weights"] == {"ego_is_comfortable": 1.0}
    assert json.dumps(CLOSED_LOOP.to_dict())
    assert hash(CLOSED_LOOP) == hash(MetricsConfig()) and MetricsConfig() == CLOSED_LOOP
