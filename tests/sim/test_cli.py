"""``llm-assist simulate`` and ``llm-assist render`` through typer's test runner."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from llm_assist.cli import sim as cli
from llm_assist.planners import registry
from llm_assist.planners.baselines import ConstantVelocityPlanner
from llm_assist.sim.history import load_history
from llm_assist.sim.planner import PlannerInput, Trajectory
from llm_assist.world.files import save_scenario
from tests.sim.scenes import road_scenario


def plain(output: str) -> str:
    """CLI output without line wrapping and box drawing (rich wraps long lines)."""
    return re.sub(r"[\s│╭╮╰╯─]+", "", output)


def app() -> typer.Typer:
    root = typer.Typer()
    cli.register(root)
    return root


class Exploding(ConstantVelocityPlanner):
    name = "exploding_test"

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        if planner_input.iteration == 3 and planner_input.ego_states[-1, 0] < 30.0:
            raise RuntimeError("kaboom")
        return super().compute_planner_trajectory(planner_input)


@pytest.fixture()
def scenario_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "scenarios"
    folder.mkdir()
    save_scenario(road_scenario(ego_x=20.0, ego_y=0.0, ego_speed=5.0, num_iterations=30,
                                vehicles=[("car", 40.0, 0.0, 5.0)], token="first"), folder)
    save_scenario(road_scenario(ego_x=40.0, ego_y=0.0, ego_speed=5.0, num_iterations=30,
                                token="second"), folder)
    (folder / "broken.scn.npz").write_bytes(b"not a scenario")
    return folder


def test_simulate_writes_histories_and_summary(scenario_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(app(), ["simulate", "--planner", "log_replay", "--scenarios",
                                     str(scenario_dir), "--mode", "reactive", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "broken.scn.npz" in plain(res.output)  # the bad file is reported, the rest runs
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "reactive" and len(summary["runs"]) == 2
    assert all(r["ok"] for r in summary["runs"])
    h = load_history(out / "first.hist.npz")
    assert h.num_samples == 29 and h.mode == "reactive" and h.planner_name == "log_replay"


def test_one_failing_scenario_is_recorded_and_the_run_goes_on(scenario_dir: Path,
                                                             tmp_path: Path) -> None:
    registry.register_planner("exploding_test", Exploding, overwrite=True)
    try:
        out = tmp_path / "out"
        res = CliRunner().invoke(app(), ["simulate", "--planner", "exploding_test",
                                         "--scenarios", str(scenario_dir), "--out", str(out)])
    finally:
        registry.PLANNERS.pop("exploding_test")
    assert res.exit_code == 1, res.output  # the others ran, but a failure is not success
    runs = {r["token"]: r for r in json.loads((out / "summary.json").read_text())["runs"]}
    assert not runs["first"]["ok"] and "kaboom" in runs["first"]["error"]
    assert runs["second"]["ok"]
    assert "kaboom" in plain(res.output)
    assert load_history(out / "first.hist.npz").num_samples == 3  # partial history kept


def test_simulate_limit_types_and_bad_arguments(scenario_dir: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "out"
    res = runner.invoke(app(), ["simulate", "--planner", "constant_velocity", "--scenarios",
                                str(scenario_dir), "--limit", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert len(json.loads((out / "summary.json").read_text())["runs"]) == 1
    res = runner.invoke(app(), ["simulate", "--planner", "constant_velocity", "--scenarios",
                                str(scenario_dir), "--types", "no_such_type", "--out", str(out)])
    assert res.exit_code == 1 and "noscenarios" in plain(res.output)
    res = runner.invoke(app(), ["simulate", "--planner", "nope", "--scenarios",
                                str(scenario_dir), "--out", str(out)])
    assert res.exit_code == 2 and "unknownplanner" in plain(res.output)
    res = runner.invoke(app(), ["simulate", "--planner", "idm", "--scenarios", str(scenario_dir),
                                "--mode", "sideways", "--out", str(out)])
    assert res.exit_code == 2 and "unknownsimulationmode" in plain(res.output)
    res = runner.invoke(app(), ["simulate", "--planner", "idm", "-p", "bogus=1", "--scenarios",
                                str(scenario_dir), "--out", str(out)])
    assert res.exit_code == 2 and "rejects" in plain(res.output)
    res = runner.invoke(app(), ["simulate", "--planner", "idm", "--scenarios",
                                str(tmp_path / "missing"), "--out", str(out)])
    assert res.exit_code == 2 and "nosuchfile" in plain(res.output)


def test_render_gif_and_clear_errors(scenario_dir: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "out"
    runner.invoke(app(), ["simulate", "--planner", "idm", "--scenarios", str(scenario_dir),
                          "--out", str(out), "--limit", "1"])
    gif = tmp_path / "run.gif"
    res = runner.invoke(app(), ["render", str(out / "first.hist.npz"), "--out", str(gif),
                                "--every", "4", "--dpi", "40"])
    assert res.exit_code == 0, res.output
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    res = runner.invoke(app(), ["render", str(out / "first.hist.npz"), "--out",
                                str(tmp_path / "x.avi")])
    assert res.exit_code == 2 and "unsupportedanimationformat" in plain(res.output)
    bare = tmp_path / "bare"
    runner.invoke(app(), ["simulate", "--planner", "idm", "--scenarios", str(scenario_dir),
                          "--out", str(bare), "--limit", "1", "--no-embed-scenario"])
    res = runner.invoke(app(), ["render", str(bare / "first.hist.npz"), "--out", str(gif)])
    assert res.exit_code == 2 and "noembeddedscenario" in plain(res.output)


def test_mp4_without_ffmpeg_is_a_clear_error(scenario_dir: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import llm_assist.viz.animate as animate

    monkeypatch.setattr(animate.shutil, "which", lambda _: None)
    out = tmp_path / "out"
    CliRunner().invoke(app(), ["simulate", "--planner", "constant_velocity", "--scenarios",
                               str(scenario_dir), "--out", str(out), "--limit", "1"])
    res = CliRunner().invoke(app(), ["render", str(out / "first.hist.npz"), "--out",
                                     str(tmp_path / "run.mp4")])
    assert res.exit_code == 2 and "needsffmpeg" in plain(res.output)


def test_files_sharing_a_token_are_an_error_naming_them(tmp_path: Path) -> None:
    folder = tmp_path / "dups"
    folder.mkdir()
    for i in range(3):
        save_scenario(road_scenario(ego_x=20.0 + i, ego_y=0.0, ego_speed=5.0, num_iterations=10,
                                    token="same"), folder / f"copy{i}.scn.npz")
    out = tmp_path / "out"
    res = CliRunner().invoke(app(), ["simulate", "--planner", "log_replay", "--scenarios",
                                     str(folder), "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = plain(res.output)
    assert "copy1.scn.npz" in text and "copy2.scn.npz" in text and "copy0.scn.npz" in text
    assert not out.exists()  # nothing was run, nothing overwritten


def test_builtin_limit_builds_only_what_runs_and_spreads_over_types(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from llm_assist.scenarios.builtin import suite

    def no_whole_suite(*_a: object, **_k: object) -> Path:
        raise AssertionError("the whole suite was built to run a few scenarios")

    monkeypatch.setattr(suite, "builtin_suite_dir", no_whole_suite)
    out = tmp_path / "out"
    res = CliRunner().invoke(app(), ["simulate", "--planner", "log_replay", "--scenarios",
                                     "builtin", "--limit", "4", "--out", str(out)])
    assert res.exit_code == 0, res.output
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert len(runs) == 4 and len({r["scenario_type"] for r in runs}) == 4
    assert len(list(out.glob("*.hist.npz"))) == 4


def test_spread_takes_types_round_robin() -> None:
    from llm_assist.experiments.tasks import spread_over_types

    items = [("a", 0), ("a", 1), ("a", 2), ("b", 0), ("b", 1), ("c", 0)]
    assert spread_over_types(items, lambda x: x[0], 4) == [("a", 0), ("b", 0), ("c", 0), ("a", 1)]
    assert spread_over_types(items, lambda x: x[0], None) == items


def test_simulate_runs_a_planner_as_an_experiment_task_does(scenario_dir: Path,
                                                            tmp_path: Path) -> None:
    """The command and the experiments' task code give the same history, sample for sample."""
    import numpy as np

    from llm_assist.experiments import adapters
    from llm_assist.experiments.config import PlannerSpec
    from llm_assist.world.files import load_scenario

    out = tmp_path / "out"
    res = CliRunner().invoke(app(), ["simulate", "--planner", "idm", "--scenarios",
                                     str(scenario_dir / "first.scn.npz"), "--mode", "reactive",
                                     "--out", str(out)])
    assert res.exit_code == 0, res.output
    scenario = load_scenario(scenario_dir / "first.scn.npz")
    history, error = adapters.simulate(scenario, adapters.build_planner(PlannerSpec("idm")),
                                       "reactive")
    assert error is None
    written = load_history(next(out.glob("*.hist.npz")))
    assert np.array_equal(written.ego_states, history.ego_states)
    assert written.num_samples == history.num_samples > 20
