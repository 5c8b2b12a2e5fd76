"""Output a newcomer reads: help texts keep their square brackets, piped tables stay whole."""

from __future__ import annotations

import re

import pytest
from rich.table import Table
from typer.testing import CliRunner

from llm_assist.cli import app
from llm_assist.cli.console import console, item_progress


def _help(*args: str) -> str:
    res = CliRunner().invoke(app, [*args, "--help"])
    assert res.exit_code == 0, res.output
    return " ".join(res.output.split())  # undo line wrapping


def test_help_texts_keep_square_brackets_and_every_option_has_help() -> None:
    assert "half-size [m]" in _help("render")
    assert "length [s]" in _help("scenarios", "import")
    assert "timeout [s]" in _help("benchmark")
    bench = _help("benchmark")
    assert re.search(r"--progress / --no-progress \S.*progress bar", bench), bench
    assert re.search(r"--animations / --no-animations \S.*GIF", _help("report"))


def test_piped_tables_keep_whole_headers_and_numbers() -> None:
    table = Table(title="wide")
    names = [f"Long column header number {i}" for i in range(8)]
    for name in names:
        table.add_column(name)
    table.add_row(*[f"{100 * i:.2f}" for i in range(8)])
    out = console()  # pytest's captured stdout is not a terminal
    assert not out.is_terminal
    with out.capture() as cap:
        out.print(table)
    text = cap.get()
    assert all(n in text for n in names) and "700.00" in text and "…" not in text


def test_item_progress_prints_a_line_per_item_when_piped(
        capsys: pytest.CaptureFixture[str]) -> None:
    with item_progress(3, "generating") as done:
        for name in ("a", "b", "c"):
            done(name)
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["generating 1/3 a", "generating 2/3 b", "generating 3/3 c"]


def test_scenario_picture_is_cropped_with_legend_per_class_and_scale_bar() -> None:
    import matplotlib.pyplot as plt
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.viz.draw import plot_scenario

    s = generate_scenario("hard_cones_intruding_lane", 0, 0)
    fig = plot_scenario(s)
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert legend is not None
    names = {t.get_text() for t in legend.get_texts()}
    assert {"ego", "vehicle", "static object"} <= names
    assert any(isinstance(a, AnchoredSizeBar) for a in ax.artists)
    assert ax.collections and any(c.get_offsets().shape[0] >= 5 for c in ax.collections
                                  if hasattr(c, "get_offsets"))  # the cones' markers
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert (y1 - y0) < 0.5 * (x1 - x0)  # cropped to the road, not a square of empty map
    plt.close(fig)
