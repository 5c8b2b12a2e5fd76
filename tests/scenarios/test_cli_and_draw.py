"""The ``scenarios`` CLI, the drawing helpers and the suite cache."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from llm_assist.cli.scenarios import register
from llm_assist.scenarios import builtin_suite_dir, generate_scenario
from llm_assist.viz import draw_ego, draw_map, draw_objects, draw_path, plot_scenario
from llm_assist.world.files import load_folder, save_scenario
from llm_assist.world.scenario import Observation


@pytest.fixture(scope="module")
def cli() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


def test_list_builtin(cli: typer.Typer) -> None:
    res = CliRunner().invoke(cli, ["scenarios", "list", "--per-type", "20"])
    assert res.exit_code == 0, res.output
    assert "following_lane_with_lead" in res.output and "hard_cones_intruding_lane" in res.output
    assert "14 Val14 types + 6 hard types, 400 scenarios" in res.output


def test_generate_list_show(cli: typer.Typer, tmp_path) -> None:
    out = tmp_path / "suite"
    runner = CliRunner()
    res = runner.invoke(cli, ["scenarios", "generate", "--per-type", "1", "--seed", "2",
                              "--out", str(out), "--types",
                              "following_lane_with_lead,hard_stopped_vehicle_blocking_lane"])
    assert res.exit_code == 0, res.output
    assert "wrote 2 scenarios" in res.output
    assert len(load_folder(out).scenarios) == 2
    res = runner.invoke(cli, ["scenarios", "list", "--scenarios", str(out)])
    assert res.exit_code == 0 and "2 scenarios in" in res.output
    png = tmp_path / "show.png"
    res = runner.invoke(cli, ["scenarios", "show", "following_lane_with_lead-2-000",
                              "--scenarios", str(out), "--out", str(png)])
    assert res.exit_code == 0, res.output
    assert "following_lane_with_lead-2-000" in res.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A file path works too, and so does a built-in token without a folder.
    f = next(out.glob("hard_*.scn.npz"))
    res = runner.invoke(cli, ["scenarios", "show", str(f)])
    assert res.exit_code == 0 and "hard           True" in res.output
    res = runner.invoke(cli, ["scenarios", "show", "hard_stopped_vehicle_blocking_lane-2-000"])
    assert res.exit_code == 0 and "hard_stopped_vehicle_blocking_lane-2-000" in res.output


@pytest.mark.parametrize("args, message", [
    (["scenarios", "show", "no_such_type:1"], "unknown scenario"),
    (["scenarios", "show", "missing.scn.npz"], "no such file"),
    (["scenarios", "generate", "--out", "x", "--types", "bogus"], "unknown scenario type"),
    (["scenarios", "list", "--scenarios", "/nonexistent/folder"], "does not exist"),
])
def test_bad_input_is_a_clear_error(cli: typer.Typer, args: list[str], message: str) -> None:
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output


def test_bad_file_is_reported(cli: typer.Typer, tmp_path) -> None:
    (tmp_path / "bad.scn.npz").write_bytes(b"not a zip")
    res = CliRunner().invoke(cli, ["scenarios", "show", str(tmp_path / "bad.scn.npz")])
    assert res.exit_code == 2 and "bad.scn.npz" in res.output


def test_drawing(tmp_path) -> None:
    s = generate_scenario("starting_left_turn", 0, 0)
    fig = plot_scenario(s, tmp_path / "a.png", iteration=30, labels=True)
    assert (tmp_path / "a.png").stat().st_size > 10_000
    assert fig is not None
    import matplotlib.pyplot as plt

    fig2, ax = plt.subplots()
    draw_map(ax, s.map)
    draw_objects(ax, Observation.empty())
    draw_objects(ax, s.observation(0))
    draw_ego(ax, s.initial_ego_state)
    draw_path(ax, np.zeros((0, 2)))
    draw_path(ax, s.ego_states[:, :2])
    assert ax.get_xlim()[1] > ax.get_xlim()[0]
    plt.close(fig2)


def test_suite_cache_is_reused(tmp_path) -> None:
    kw = dict(per_type=1, seed=0, types=["low_magnitude_speed"], cache_root=tmp_path)
    folder = builtin_suite_dir(**kw)
    files = sorted(folder.glob("*.scn.npz"))
    assert [f.name for f in files] == ["low_magnitude_speed-0-000.scn.npz"]
    stamp = files[0].stat().st_mtime_ns
    assert builtin_suite_dir(**kw) == folder
    assert files[0].stat().st_mtime_ns == stamp  # not regenerated
    # An incomplete folder (a file went missing) is regenerated.
    files[0].unlink()
    assert builtin_suite_dir(**kw) == folder
    assert (folder / "low_magnitude_speed-0-000.scn.npz").exists()
    # A different request gets a different folder.
    assert builtin_suite_dir(per_type=1, seed=1, types=["low_magnitude_speed"],
                             cache_root=tmp_path) != folder
    save_scenario(generate_scenario("low_magnitude_speed", 0, 0), tmp_path / "x")


def test_generate_and_show_an_earlier_suite_version(cli: typer.Typer, tmp_path) -> None:
    from llm_assist.scenarios.builtin.suite import REPRODUCIBLE_VERSIONS

    known = ", ".join(REPRODUCIBLE_VERSIONS["val14"])
    runner = CliRunner()
    res = runner.invoke(cli, ["scenarios", "generate", "--suite", "val14", "--suite-version",
                              "val14-3", "--per-type", "1", "--types", "starting_left_turn",
                              "--out", str(tmp_path / "old")])
    assert res.exit_code == 0 and "val14-3" in res.output, res.output
    (written,) = (tmp_path / "old").glob("*.scn.npz")
    expected = save_scenario(generate_scenario("starting_left_turn", 0, 0, "val14",
                                               version="val14-3"), tmp_path / "ref")
    assert written.read_bytes() == expected.read_bytes()
    assert builtin_suite_dir(per_type=1, types=["starting_left_turn"], suite="val14",
                             version="val14-3", cache_root=tmp_path / "cache").name.startswith(
        "val14-3-")
    res = runner.invoke(cli, ["scenarios", "show", "val14-starting_left_turn-0-000",
                              "--suite-version", "val14-9"])
    assert res.exit_code == 2 and f"choose from {known}" in res.output
    res = runner.invoke(cli, ["scenarios", "generate", "--suite", "val14", "--suite-version",
                              "val14-9", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and f"choose from {known}" in res.output
