"""``llm-assist simulate`` and ``llm-assist render``.

``simulate`` runs one planner closed loop on a set of scenarios and writes one history file per
scenario (``<token>.hist.npz``, with the scenario embedded) plus ``summary.json`` into ``--out``. A
scenario that fails (planner error, bad trajectory, ...) is recorded with its error and the run
goes on. ``render`` turns a history file into a GIF (or MP4 with ffmpeg).

Planners are built and simulated by the experiments layer's task code (``experiments.adapters``),
so ``simulate`` runs a planner exactly as an experiment does; that layer and the renderer are
imported inside the commands only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import typer

from llm_assist.cli.console import console as make_console
from llm_assist.core.jsonio import to_json_data, write_json
from llm_assist.sim.config import ControllerKind, SimMode

_FILE_FORMAT = "llm-assist-simulation-summary"


def _parse_params(values: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs; values are JSON where they parse, strings otherwise."""
    out: dict[str, Any] = {}
    for item in values:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise typer.BadParameter(f"expected KEY=VALUE, got {item!r}", param_hint="--param")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def _load_scenarios(source: str, types: list[str] | None, per_type: int | None, seed: int,
                    limit: int | None) -> tuple[list[Any], list[str]]:
    """The scenarios to run and a note per file that could not be loaded.

    With ``--limit``, the built-in suite generates only the scenarios that run (in memory);
    without, the whole (sub)suite is generated once into the cache and reused.
    """
    from llm_assist.experiments.tasks import spread_over_types
    from llm_assist.world.files import DuplicateTokenError, load_folder

    notes: list[str] = []
    if source == "builtin":
        try:
            from llm_assist.scenarios.builtin import suite
        except ImportError as exc:
            raise typer.BadParameter(f"the built-in suite is not available ({exc})",
                                     param_hint="--scenarios") from None
        kwargs: dict[str, Any] = {"seed": seed, "types": types}
        if per_type is not None:
            kwargs["per_type"] = per_type
        try:
            if limit is not None:
                plan = suite.suite_plan(per_type if per_type is not None else 20, types)
                return [suite.generate_scenario(t, i, seed)
                        for t, i in spread_over_types(plan, lambda job: job[0], limit)], notes
            folder = suite.builtin_suite_dir(**kwargs)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--types") from None
        report = load_folder(folder)
    else:
        path = Path(source)
        if not path.exists():
            raise typer.BadParameter(f"{source}: no such file or folder (or use 'builtin')",
                                     param_hint="--scenarios")
        report = load_folder(path, types=types)
    duplicates = [str(e) for e in report.errors if isinstance(e, DuplicateTokenError)]
    if duplicates:  # histories are named by token: one would silently replace another
        raise typer.BadParameter("scenario files share tokens:\n  " + "\n  ".join(duplicates),
                                 param_hint="--scenarios")
    notes += [str(e) for e in report.errors]
    return spread_over_types(report.scenarios, lambda s: str(s.scenario_type), limit), notes


def simulate(
    planner: str = typer.Option(..., "--planner", help="Registered planner name."),
    scenarios: str = typer.Option(..., "--scenarios", "-s",
                                  help="Scenario file or folder (*.scn.npz), or 'builtin'."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (created)."),
    mode: str = typer.Option("nonreactive", "--mode", help="reactive | nonreactive."),
    limit: int | None = typer.Option(None, "--limit", min=1,
                                     help="Run at most N scenarios, taken round-robin over "
                                          "the types (built-in: only these are generated)."),
    types: str | None = typer.Option(None, "--types", help="Comma-separated scenario types."),
    per_type: int | None = typer.Option(None, "--per-type", min=1,
                                        help="Built-in suite: scenarios per type (default: the "
                                             "suite's)."),
    seed: int = typer.Option(0, "--seed", help="Built-in suite: generator seed."),
    controller: str = typer.Option("two_stage", "--controller",
                                   help="two_stage (LQR + bicycle) | perfect_tracking."),
    param: list[str] = typer.Option([], "--param", "-p",
                                    help="Planner argument KEY=VALUE (JSON value), repeatable."),
    embed_scenario: bool = typer.Option(True, "--embed-scenario/--no-embed-scenario",
                                        help="Store the scenario in each history file."),
) -> None:
    """Simulate a planner closed loop (nuPlan semantics) and write one history per scenario."""
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from llm_assist.core.heap import freeze_long_lived
    from llm_assist.experiments import adapters
    from llm_assist.experiments.config import ConfigError, PlannerSpec
    from llm_assist.sim.observers import HistoryWriter, ProgressObserver

    console = make_console()
    try:
        sim_mode = SimMode.parse(mode)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--mode") from None
    try:
        ctl = ControllerKind.parse(controller)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--controller") from None
    params = _parse_params(param)
    # The planner is built as an experiment task builds it (registry needs, validation).
    try:
        spec = PlannerSpec(planner, params=params)
        adapters.planner_factory(planner)
    except ConfigError as exc:
        raise typer.BadParameter(str(exc), param_hint="--planner") from None
    try:
        adapters.build_planner(spec)
    except ConfigError as exc:
        raise typer.BadParameter(f"planner {planner!r} rejects {params}: {exc}",
                                 param_hint="--param") from None
    type_list = [t.strip() for t in types.split(",") if t.strip()] if types else None
    todo, notes = _load_scenarios(scenarios, type_list, per_type, seed, limit)
    for note in notes:
        console.print(f"[yellow]skipped file[/] {note}")
    if not todo:
        console.print("[red]no scenarios to simulate[/]")
        raise typer.Exit(1)
    out.mkdir(parents=True, exist_ok=True)
    writer = HistoryWriter(out, embed_scenario=embed_scenario)
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        overall = progress.add_task(f"{planner} / {sim_mode.value}", total=len(todo))
        steps = ProgressObserver(progress)
        for scenario in todo:
            entry: dict[str, Any] = {"token": scenario.token, "scenario_type": scenario.scenario_type}
            try:
                result = adapters.run_closed_loop(scenario, adapters.build_planner(spec),
                                                  sim_mode, controller=ctl,
                                                  observers=[steps, writer])
                entry.update(ok=result.ok, error=result.error,
                             samples=result.history.num_samples,
                             wall_s=round(result.wall_time_s, 3),
                             history=writer.written[-1].name if writer.written else None,
                             timing=result.timing)
            except Exception as exc:  # writing the history failed: record, go on
                entry.update(ok=False, error=f"{type(exc).__name__}: {exc}", samples=0)
            rows.append(entry)
            progress.advance(overall)
            freeze_long_lived()  # after the first scenario: cheap collections from then on
    summary = {
        "format": _FILE_FORMAT, "version": 1, "planner": planner, "params": params,
        "mode": sim_mode.value, "controller": ctl.value, "scenarios": scenarios,
        "wall_s": round(time.perf_counter() - start, 3), "runs": rows,
    }
    write_json(out / "summary.json", to_json_data(summary))
    failed = [r for r in rows if not r["ok"]]
    table = Table(title=f"{planner} · {sim_mode.value} · {len(rows)} scenarios")
    for col in ("scenarios", "completed", "failed", "wall [s]"):
        table.add_column(escape(col), justify="right")  # "[s]" is a unit, not markup
    table.add_row(str(len(rows)), str(len(rows) - len(failed)), str(len(failed)),
                  f"{summary['wall_s']:.1f}")
    console.print(table)
    for r in failed:
        console.print(f"[red]failed[/] {r['token']}: {r['error']}")
    console.print(f"histories and summary.json in {out}")
    if failed:  # recorded and the run went on, but a script must see it
        raise typer.Exit(1)


def render(
    history: Path = typer.Argument(..., exists=True, dir_okay=False, help="A *.hist.npz file."),
    out: Path = typer.Option(..., "--out", "-o", help="Output .gif (or .mp4, needs ffmpeg)."),
    scenario: Path | None = typer.Option(None, "--scenario", exists=True, dir_okay=False,
                                         help="Scenario file, if the history has none embedded."),
    fps: int = typer.Option(10, "--fps", min=1, help="Frames per second (10 = real time)."),
    every: int = typer.Option(1, "--every", min=1, help="Draw every N-th step."),
    dpi: int = typer.Option(100, "--dpi", min=20, help="Resolution."),
    follow: float | None = typer.Option(None, "--follow", min=5.0,
                                        help="Follow the ego with a view of this half-size [m]."),
    labels: bool = typer.Option(False, "--labels", help="Write object tokens."),
) -> None:
    """Replay a simulation history top-down as an animation."""
    from llm_assist.sim.history import HistoryFileError, load_history, load_history_scenario
    from llm_assist.viz.animate import AnimationError, animate_history
    from llm_assist.world.files import ScenarioFileError, load_scenario

    try:
        hist = load_history(history)
        scn = load_scenario(scenario) if scenario is not None else load_history_scenario(history)
    except (HistoryFileError, ScenarioFileError) as exc:
        raise typer.BadParameter(str(exc)) from None
    if scn is None:
        raise typer.BadParameter(f"{history} has no embedded scenario; pass --scenario FILE",
                                 param_hint="--scenario")
    if scn.token != hist.scenario_token:
        raise typer.BadParameter(f"scenario {scn.token!r} does not match the history's "
                                 f"{hist.scenario_token!r}", param_hint="--scenario")
    try:
        path = animate_history(hist, scn, out, fps=fps, step=every, dpi=dpi, follow_m=follow,
                               labels=labels)
    except AnimationError as exc:
        raise typer.BadParameter(str(exc), param_hint="--out") from None
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add ``simulate`` and ``render`` to the root CLI."""
    app.command("simulate")(simulate)
    app.command("render")(render)
