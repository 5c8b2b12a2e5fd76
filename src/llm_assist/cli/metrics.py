"""``llm-assist evaluate``: nuPlan closed-loop metrics for saved simulation histories.

Writes per-scenario Parquet / CSV, the paper's summary table (Markdown, Parquet, CSV) and full
per-scenario JSON into ``--out``, and prints the summary as a console table. A history that
cannot be loaded or evaluated is reported and skipped (the others still count, as in nuPlan a
crashed simulation is absent from aggregation).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from pathlib import Path

import typer

from llm_assist.cli.console import console as make_console
from llm_assist.metrics.config import PRESETS
from llm_assist.metrics.context import EvaluationError
from llm_assist.metrics.evaluate import ScenarioEvaluation, evaluate_history
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario

DEFAULT_HISTORY_GLOB = "*.hist*"
"""Files picked from a HISTORIES folder (recursively) unless ``--glob`` says otherwise."""


def _history_loader() -> Callable[[Path], SimulationHistory]:
    module = importlib.import_module("llm_assist.sim.history")
    loader = getattr(module, "load_history", None)
    if loader is None:
        raise typer.BadParameter("this installation cannot read history files "
                                 "(llm_assist.sim.history.load_history is missing)")
    return loader


def history_files(paths: Iterable[Path], pattern: str) -> list[Path]:
    """Files given directly plus files under folders matching ``pattern``, sorted, unique."""
    out: list[Path] = []
    for p in paths:
        found = sorted(x for x in p.rglob(pattern) if x.is_file()) if p.is_dir() else [p]
        out.extend(f for f in found if f not in out)
    return out


def load_scenarios(paths: Iterable[Path]) -> tuple[dict[str, Scenario], list[str]]:
    """Scenarios by token from scenario files / folders, and the problems met."""
    from llm_assist.world import files

    scenarios: dict[str, Scenario] = {}
    problems: list[str] = []
    for p in paths:
        if p.is_dir():
            report = files.load_folder(p)
            loaded = list(report.scenarios)
            problems += [str(e) for e in report.errors]
        else:
            try:
                loaded = [files.load_scenario(p)]
            except (OSError, ValueError) as exc:
                problems.append(f"{p}: {exc}")
                continue
        for s in loaded:
            scenarios[s.token] = s
    return scenarios, problems


def builtin_scenario(token: str) -> Scenario | None:
    """The built-in scenario a token names (``[suite-]type-seed-index``), regenerated, or None."""
    from llm_assist.scenarios.builtin import suite

    for name in suite.SUITES:
        rest = token if name == suite.DEFAULT_SUITE else token.removeprefix(f"{name}-")
        if name != suite.DEFAULT_SUITE and rest == token:
            continue
        stype, _, tail = rest.rpartition("-")
        stype, _, seed = stype.rpartition("-")
        if stype in suite.suite_types(name) and seed.isdigit() and tail.isdigit():
            scenario = suite.generate_scenario(stype, int(tail), int(seed), name)
            return scenario if scenario.token == token else None
    return None


def history_scenario(path: Path, history: SimulationHistory) -> Scenario | None:
    """The scenario a history ran on without ``--scenarios``: embedded in the file (the
    default of ``simulate``), else regenerated from a built-in token."""
    from llm_assist.sim.history import load_history_scenario

    try:
        embedded: Scenario | None = load_history_scenario(path)
    except (OSError, ValueError):
        embedded = None
    if embedded is not None and embedded.token == history.scenario_token:
        return embedded
    return builtin_scenario(history.scenario_token)


def evaluate_files(history_paths: Iterable[Path], scenarios: dict[str, Scenario], preset: str,
                   loader: Callable[[Path], SimulationHistory]) -> tuple[
                       list[ScenarioEvaluation], list[str]]:
    """Load and evaluate every history; returns the evaluations and one line per failure."""
    config = PRESETS[preset]
    done: list[ScenarioEvaluation] = []
    failures: list[str] = []
    for path in history_paths:
        try:
            history = loader(path)
        except (OSError, ValueError, KeyError) as exc:
            failures.append(f"{path}: cannot load history: {exc}")
            continue
        scenario = scenarios.get(history.scenario_token) or history_scenario(path, history)
        if scenario is None:
            failures.append(f"{path}: scenario {history.scenario_token!r} is not embedded, not "
                            "built-in and not in --scenarios")
            continue
        if history.error:
            failures.append(f"{path}: simulation stopped early ({history.error}); not evaluated")
            continue
        try:
            done.append(evaluate_history(history, scenario, config))
        except EvaluationError as exc:
            failures.append(f"{path}: {exc}")
    return done, failures


def evaluate(
    histories: list[Path] = typer.Argument(..., exists=True, help="History files or folders."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (created)."),
    scenarios: list[Path] = typer.Option(
        [], "--scenarios", "-s",
        help="Scenario files (*.scn.npz) or folders the histories were simulated on (default: "
             "the scenario embedded in each history, or the built-in one its token names)."),
    preset: str = typer.Option("closed_loop", "--preset", help=f"One of {', '.join(PRESETS)}."),
    pattern: str = typer.Option(DEFAULT_HISTORY_GLOB, "--glob",
                                help="File pattern for history folders."),
    title: str | None = typer.Option(None, "--title", help="Title of the summary table."),
    details: bool = typer.Option(True, "--details/--no-details",
                                 help="Also write per-scenario JSON with all time series."),
) -> None:
    """Score simulation histories with nuPlan's closed-loop metrics (tables x100)."""

    from llm_assist.metrics.export import write_results
    from llm_assist.metrics.tables import summary_rich_table

    console = make_console()
    if preset not in PRESETS:
        raise typer.BadParameter(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}",
                                 param_hint="--preset")
    missing = [str(p) for p in scenarios if not p.exists() and str(p) != "builtin"]
    if missing:
        raise typer.BadParameter(f"{', '.join(missing)}: no such file or folder",
                                 param_hint="--scenarios")
    scenario_map, problems = load_scenarios(p for p in scenarios if str(p) != "builtin")
    for p in problems:
        console.print(f"[yellow]skipped scenario file[/] {p}")
    paths = history_files(histories, pattern)
    if not paths:
        console.print("[red]no history files found[/]")
        raise typer.Exit(1)
    evaluations, failures = evaluate_files(paths, scenario_map, preset, _history_loader())
    for f in failures:
        console.print(f"[yellow]skipped[/] {f}")
    if not evaluations:
        console.print("[red]nothing could be evaluated[/]")
        raise typer.Exit(1)
    agg, written = write_results(evaluations, out, title=title, details=details)
    console.print(summary_rich_table(agg, title or f"nuPlan closed-loop score ({preset})"))
    console.print(f"{len(evaluations)} evaluated, {len(failures)} skipped; "
                  f"{len(written)} files in {out}")


def register(app: typer.Typer) -> None:
    """Add ``evaluate`` to the root CLI."""
    app.command("evaluate")(evaluate)
