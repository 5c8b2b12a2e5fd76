"""``llm-assist scenarios``: list, generate and show scenarios (built-in or from files)."""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path as FsPath
from typing import Annotated

import numpy as np
import typer

from llm_assist.core.indices import EgoIndex, ObjectType
from llm_assist.world.files import ScenarioFileError, load_folder, load_scenario, scenario_files
from llm_assist.world.scenario import Scenario

app = typer.Typer(
    name="scenarios",
    help="List, generate and inspect scenarios (the built-in suite or scenario files).",
    no_args_is_help=True,
    add_completion=False,
)

BUILTIN = "builtin"


def register(root: typer.Typer) -> None:
    """Mount the ``scenarios`` sub-app (with ``import`` from the importers) on the root CLI."""
    from llm_assist.cli.importers import register_import

    if not any(c.name == "import" for c in app.registered_commands):
        register_import(app)
    root.add_typer(app, name="scenarios")


def _fail(message: str, code: int = 2) -> typer.Exit:
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    return typer.Exit(code)


def _split_types(types: str | None) -> list[str] | None:
    if not types:
        return None
    return [t.strip() for t in types.split(",") if t.strip()]


@app.command("list")
def list_cmd(
    scenarios: Annotated[str, typer.Option("--scenarios", "-s",
                                           help="A folder of scenario files, or 'builtin'.")] = BUILTIN,
    per_type: Annotated[int, typer.Option(help="Built-in: scenarios per type.", min=0)] = 20,
    hard_per_type: Annotated[int | None, typer.Option(help="Built-in: per hard type.", min=0)] = None,
    suite: Annotated[str, typer.Option(help="Built-in suite: easy, val14 or interplan.")] = "easy",
) -> None:
    """List the built-in types (with counts) or the scenario files of a folder."""
    from llm_assist.scenarios.builtin import types as gen_types
    from llm_assist.scenarios.builtin.suite import HARD_TYPES, SCENARIO_TYPES

    if scenarios == BUILTIN and suite != "easy":
        _list_suite(suite, per_type)
        return
    if scenarios == BUILTIN:
        n_hard = per_type if hard_per_type is None else hard_per_type
        typer.echo(f"{'type':56s} {'count':>5s}  description")
        total = 0
        for name in (*SCENARIO_TYPES, *HARD_TYPES):
            n = n_hard if name in HARD_TYPES else per_type
            total += n
            doc = " ".join((gen_types.GENERATORS[name].__doc__ or "").split())
            doc = doc.split(". ")[0].rstrip(".")
            tag = " [hard]" if name in HARD_TYPES else ""
            typer.echo(f"{name:56s} {n:5d}  {doc}{tag}")
        typer.echo(f"{len(SCENARIO_TYPES)} Val14 types + {len(HARD_TYPES)} hard types, "
                   f"{total} scenarios")
        return
    folder = FsPath(scenarios)
    if not folder.exists():
        raise _fail(f"{folder} does not exist (give a folder of *.scn.npz files or 'builtin')")
    report = load_folder(folder)
    counts = Counter(s.scenario_type for s in report.scenarios)
    for s in sorted(report.scenarios, key=lambda x: (x.scenario_type, x.token)):
        typer.echo(f"{s.token:60s} {s.scenario_type:50s} {s.tracks.num_tracks:4d} tracks")
    typer.echo("")
    for name, n in sorted(counts.items()):
        typer.echo(f"{name:56s} {n:5d}")
    typer.echo(f"{len(report.scenarios)} scenarios in {folder}")
    for err in report.errors:
        typer.secho(f"bad file: {err}", err=True, fg=typer.colors.YELLOW)
    if report.errors:
        raise typer.Exit(1)


def _list_suite(suite: str, per_type: int) -> None:
    from llm_assist.scenarios.builtin.suite import suite_generators, suite_types

    try:
        names = suite_types(suite)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    gens = suite_generators(suite)
    typer.echo(f"{'type':56s} {'count':>5s}  description")
    for name in names:
        doc = " ".join((gens[name].__doc__ or "").split()).split(". ")[0].rstrip(".")
        typer.echo(f"{name:56s} {per_type:5d}  {doc}")
    typer.echo(f"suite {suite}: {len(names)} types, {len(names) * per_type} scenarios")


@app.command("generate")
def generate_cmd(
    out: Annotated[FsPath, typer.Option("--out", "-o", help="Folder to write *.scn.npz into.")],
    per_type: Annotated[int, typer.Option(help="Scenarios per Val14 type.", min=0)] = 20,
    seed: Annotated[int, typer.Option(help="Suite seed.", min=0)] = 0,
    types: Annotated[str | None, typer.Option(help="Comma-separated types (default: all).")] = None,
    hard: Annotated[bool, typer.Option("--hard/--no-hard", help="Include the hard set.")] = True,
    hard_per_type: Annotated[int | None, typer.Option(help="Scenarios per hard type.", min=0)] = None,
    workers: Annotated[int | None, typer.Option(
        help="Worker processes (default: one per CPU, at most 8).", min=1)] = None,
    suite: Annotated[str, typer.Option(
        help="easy (the original generator), val14 (calibrated to nuPlan) or interplan.")
    ] = "easy",
    suite_version: Annotated[str | None, typer.Option(
        "--suite-version", help="An earlier, still reproducible version of the suite's "
        "generator (e.g. val14-3; default: the current one).")] = None,
) -> None:
    """Generate the built-in suite into a folder (deterministic per seed and version)."""
    from llm_assist.cli.console import item_progress
    from llm_assist.scenarios.builtin.suite import (
        GenerationError,
        resolve_version,
        suite_plan,
        write_suite,
    )

    wanted = _split_types(types)
    try:
        plan = suite_plan(per_type, wanted, hard, hard_per_type, suite)
        version = resolve_version(suite, suite_version)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    if out.exists() and not out.is_dir():
        raise _fail(f"{out} exists and is not a folder")
    n_workers = workers or min(os.cpu_count() or 1, 8)
    t0 = time.perf_counter()
    try:
        with item_progress(len(plan), "generating") as done:
            paths = write_suite(out, per_type, seed, wanted, hard, hard_per_type, n_workers,
                                suite, on_written=lambda p: done(p.name), version=version)
    except (GenerationError, OSError) as exc:
        raise _fail(str(exc), 1) from None
    dt = time.perf_counter() - t0
    typer.echo(f"wrote {len(paths)} scenarios ({len({t for t, _ in plan})} types, {version}) "
               f"to {out} "
               f"in {dt:.1f} s ({dt / max(len(paths), 1):.3f} s per scenario, {n_workers} workers)")


def _resolve(ident: str, scenarios: str, seed: int | None, suite: str = "easy",
             version: str | None = None) -> Scenario:
    """A scenario from a file path, a token in a folder, or a built-in token / ``type[:index]``
    (built-in: generated at ``version`` of its suite, default the current one)."""
    from llm_assist.scenarios.builtin.suite import generate_scenario

    path = FsPath(ident)
    if path.suffix == ".npz" or path.is_file():
        if not path.is_file():
            raise _fail(f"no such file: {path}")
        try:
            return load_scenario(path)
        except ScenarioFileError as exc:
            raise _fail(str(exc)) from None
    if scenarios != BUILTIN:
        folder = FsPath(scenarios)
        if not folder.is_dir():
            raise _fail(f"{folder} is not a folder")
        for f in scenario_files(folder):
            if f.name.startswith(ident):
                try:
                    s = load_scenario(f)
                except ScenarioFileError as exc:
                    raise _fail(str(exc)) from None
                if s.token == ident:
                    return s
        raise _fail(f"no scenario with token {ident!r} in {folder}")
    # Built-in: "[<suite>-]<type>-<seed>-<index>" or "<type>[:index]" (with --suite).
    from llm_assist.scenarios.builtin.suite import SUITES, suite_types

    if suite not in SUITES:
        raise _fail(f"unknown built-in suite {suite!r}; choose from {', '.join(SUITES)}")
    for other in SUITES[1:]:
        if ident.startswith(f"{other}-"):
            suite, ident = other, ident[len(other) + 1:]
    known = suite_types(suite)
    name, index, s_seed = ident, 0, 0 if seed is None else seed
    if ":" in ident:
        name, _, idx = ident.partition(":")
        index = _int(idx, ident)
    elif ident not in known:
        parts = ident.rsplit("-", 2)
        if len(parts) == 3 and parts[0] in known:
            name, s_seed, index = parts[0], _int(parts[1], ident), _int(parts[2], ident)
    if name not in known:
        raise _fail(f"unknown scenario {ident!r}: give a file, a built-in token such as "
                    f"'following_lane_with_lead-0-003' or 'TYPE:INDEX' (suite {suite} types: "
                    f"{', '.join(known)})")
    try:
        return generate_scenario(name, index, s_seed, suite, version)
    except ValueError as exc:  # a version of another suite
        raise _fail(str(exc)) from None


def _int(text: str, ident: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise _fail(f"cannot read an index / seed from {ident!r}") from None
    if value < 0:
        raise _fail(f"negative index / seed in {ident!r}")
    return value


def summary(s: Scenario) -> str:
    """A short multi-line description of a scenario."""
    v = s.expert_iterations[:, EgoIndex.VELOCITY_X]
    ay = np.abs(s.expert_iterations[:, EgoIndex.ACCELERATION_Y])
    kinds = Counter(ObjectType(int(t)).name.lower() for t in s.tracks.types)
    lanes = sum(not lane.is_connector for lane in s.map.lanes.values())
    conns = len(s.map.lanes) - lanes
    lines = [
        f"token          {s.token}",
        f"type           {s.scenario_type}",
        f"log / map      {s.log_name} / {s.map.name} ({lanes} lanes, {conns} connectors, "
        f"{len(s.map.traffic_light_connectors)} signalised)",
        f"duration       {s.num_iterations * s.dt_s:.1f} s ({s.num_iterations} iterations, "
        f"{s.num_history} history samples)",
        f"expert speed   {v.min():.1f} .. {v.max():.1f} m/s (mean {v.mean():.1f}), "
        f"max |lateral accel| {ay.max():.2f} m/s^2",
        f"route          {' -> '.join(s.route_roadblock_ids)}",
        f"tracks         {s.tracks.num_tracks} ("
        + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) + ")",
    ]
    desc = s.metadata.get("description")
    if desc:
        lines.append(f"description    {desc}")
    if "hard" in s.metadata:
        lines.append(f"hard           {bool(s.metadata['hard'])}")
    return "\n".join(lines)


@app.command("show")
def show_cmd(
    ident: Annotated[str, typer.Argument(
        metavar="ID|FILE", help="A scenario file, a token, or a built-in 'TYPE:INDEX'.")],
    scenarios: Annotated[str, typer.Option("--scenarios", "-s",
                                           help="Folder to look the token up in, or 'builtin'.")] = BUILTIN,
    out: Annotated[FsPath | None, typer.Option("--out", "-o", help="Draw it into this PNG.")] = None,
    iteration: Annotated[int, typer.Option(help="Iteration to draw.")] = 0,
    seed: Annotated[int | None, typer.Option(help="Built-in seed for 'TYPE:INDEX'.", min=0)] = None,
    suite: Annotated[str, typer.Option(help="Built-in suite for 'TYPE:INDEX'.")] = "easy",
    suite_version: Annotated[str | None, typer.Option(
        "--suite-version", help="Built-in: an earlier version of the suite's generator "
        "(e.g. val14-3).")] = None,
) -> None:
    """Print a scenario summary; with --out, draw it top-down."""
    s = _resolve(ident, scenarios, seed, suite, suite_version)
    typer.echo(summary(s))
    if out is not None:
        if not -s.num_history <= iteration < s.num_iterations:
            raise _fail(f"--iteration must be in [{-s.num_history}, {s.num_iterations - 1}]")
        from llm_assist.viz.draw import plot_scenario

        plot_scenario(s, out, iteration)
        typer.echo(f"drawing        {out}")


@app.command("select")
def select_cmd(
    run_dir: Annotated[FsPath, typer.Argument(metavar="RUN_DIR",
                                              help="A results folder of `llm-assist benchmark`.")],
    hardest: Annotated[int, typer.Option("--hardest", min=1,
                                         help="How many of the lowest-scoring scenarios.")],
    planner: Annotated[str, typer.Option("--planner", help="Planner label or registry name.")],
    out: Annotated[FsPath, typer.Option("--out", "-o", help="Folder to copy them into.")],
    mode: Annotated[str | None, typer.Option(
        help="Only this challenge (nonreactive / reactive); default: the mean of both.")] = None,
    scenarios: Annotated[FsPath | None, typer.Option(
        "--scenarios", "-s", help="Where the scenario files are now, if they moved.")] = None,
) -> None:
    """Build a Test14-hard-style subset: the N scenarios a planner scored lowest on in a run."""
    from llm_assist.experiments.select import SelectionError, write_selection
    from llm_assist.experiments.select import hardest as pick
    from llm_assist.experiments.store import ResultsStore, StoreError

    if mode is not None and mode not in ("nonreactive", "reactive"):
        raise _fail(f"--mode must be nonreactive or reactive, got {mode!r}")
    try:
        rows = ResultsStore.open_existing(run_dir).rows()
        chosen = pick(rows, planner, hardest, mode=mode)
        files = write_selection(chosen, out, scenarios=scenarios, planner=planner,
                                run=str(run_dir))
    except (SelectionError, StoreError) as exc:
        raise _fail(str(exc)) from None
    for c in chosen:
        typer.echo(f"{c.score * 100:6.1f}  {c.token}")
    typer.echo(f"wrote {len(files)} scenarios (the {planner} hardest of {run_dir}) to {out}")
