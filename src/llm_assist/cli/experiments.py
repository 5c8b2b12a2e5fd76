"""CLI: ``llm-assist benchmark`` (run / resume an experiment) and ``llm-assist report``."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from llm_assist.cli.console import console as make_console

if TYPE_CHECKING:
    from llm_assist.experiments.config import ExperimentConfig
    from llm_assist.experiments.runner import RunSummary

__all__ = ["register"]


def _fail(message: str, code: int = 2) -> typer.Exit:
    make_console(stderr=True).print(f"[bold red]error:[/] {message}", highlight=False)
    return typer.Exit(code)


def _resolve_config(spec: str) -> ExperimentConfig:
    """The config a ``--config`` value names: a preset or a file."""
    from llm_assist.experiments.config import load_config
    from llm_assist.experiments.presets import PRESETS

    if spec in PRESETS:
        return PRESETS[spec].config
    p = Path(spec)
    if p.suffix.lower() in (".toml", ".yaml", ".yml", ".json") or p.exists():
        return load_config(p)
    raise typer.BadParameter(f"{spec!r} is neither a config file nor a preset "
                             f"({', '.join(PRESETS)})", param_hint="--config")


def _print_presets() -> None:
    from rich.table import Table

    from llm_assist.experiments.presets import PRESETS

    t = Table(title="Experiment presets (--config NAME)")
    for col in ("Name", "Reproduces", "Planners", "Modes", "What"):
        t.add_column(col)
    for p in PRESETS.values():
        c = p.config
        t.add_row(p.name, p.paper_table, ", ".join(x.label for x in c.planners),
                  ", ".join(c.modes), c.description)
    make_console().print(t)


@contextlib.contextmanager
def _import_opt_in(allowed: bool) -> Iterator[None]:
    """``--allow-import``: set the opt-in for this run (inherited by the worker processes)."""
    from llm_assist.planners.registry import ALLOW_IMPORT_ENV

    before = os.environ.get(ALLOW_IMPORT_ENV)
    if allowed:
        os.environ[ALLOW_IMPORT_ENV] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ALLOW_IMPORT_ENV, None)
        else:
            os.environ[ALLOW_IMPORT_ENV] = before


def _run(config: str, out: Path, *, backend: str | None, address: str | None,
         workers: int | None, llm: str | None, seeds: str | None, per_type: int | None,
         limit: int | None, timeout: float | None, retry_failed: bool, progress: bool,
         llm_settings: dict[str, Any] | None = None, suite_version: str | None = None
         ) -> RunSummary:
    """Resolve the config and its command-line overrides, then run it."""
    from llm_assist.experiments.config import ConfigError, LLMSpec
    from llm_assist.experiments.runner import run_experiment
    from llm_assist.experiments.store import StoreError

    try:
        cfg = _resolve_config(config)
        changes: dict[str, Any] = {}
        if llm is not None or llm_settings:
            base = {} if llm is not None else dict(cfg.llm.overrides)
            changes["llm"] = LLMSpec(preset=llm or cfg.llm.preset,
                                     overrides={**base, **(llm_settings or {})},
                                     cache_mode=cfg.llm.cache_mode, cache_path=cfg.llm.cache_path)
        if seeds is not None:
            try:
                changes["seeds"] = tuple(int(s) for s in seeds.split(",") if s.strip())
            except ValueError:
                raise ConfigError(f"--seeds must be integers separated by commas, got {seeds!r}"
                                  ) from None
        if per_type is not None or limit is not None:
            import dataclasses

            sets = []
            for s in cfg.scenarios:
                kw: dict[str, Any] = {}
                if per_type is not None:
                    kw["per_type"] = per_type
                if limit is not None:
                    kw["limit"] = limit
                sets.append(dataclasses.replace(s, **kw))
            changes["scenarios"] = tuple(sets)
        if suite_version is not None:
            from llm_assist.experiments.adapters import pin_suite_version

            changes["scenarios"] = pin_suite_version(changes.get("scenarios", cfg.scenarios),
                                                     suite_version)
        if timeout is not None:
            changes["timeout_s"] = timeout
        if changes:
            cfg = cfg.replace(**changes)
        return run_experiment(cfg, out, backend=backend, workers=workers, address=address,
                              progress=progress, retry_failed=retry_failed)
    except (ConfigError, StoreError) as exc:
        raise _fail(str(exc)) from None
    except KeyboardInterrupt:
        raise _fail(f"interrupted; run the same command again to resume ({out})", 130) from None


def benchmark(
    out: Annotated[Path | None, typer.Option("--out", help="Results folder (created; re-run "
                                             "the same command to resume).")] = None,
    config: Annotated[str | None, typer.Option("--config", "-c", help="Config file (.toml, "
                                               ".yaml, .json) or preset name.")] = None,
    backend: Annotated[str | None, typer.Option(help="local (process pool) or ray.")] = None,
    address: Annotated[str | None, typer.Option(help="Address of an existing Ray cluster.")
                       ] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel workers "
                                                "(default: CPU count).")] = None,
    llm: Annotated[str | None, typer.Option(help="LLM preset for the LLM planners "
                                            "(embedded, scripted, openai, ...).")] = None,
    llm_threads: Annotated[int | None, typer.Option(min=1, help="llama.cpp threads of the "
                                                    "embedded model.")] = None,
    llm_batch: Annotated[int | None, typer.Option(min=1, help="llama.cpp prompt batch "
                                                  "[tokens].")] = None,
    llm_ctx: Annotated[int | None, typer.Option(min=256, help="llama.cpp context [tokens].")
                       ] = None,
    seeds: Annotated[str | None, typer.Option(help="Run seeds, e.g. 0,1,2.")] = None,
    per_type: Annotated[int | None, typer.Option("--per-type", min=1, help="Built-in "
                                                 "scenarios per type.")] = None,
    limit: Annotated[int | None, typer.Option(min=1, help="At most N scenarios per set, taken "
                                            "round-robin over the types.")
                     ] = None,
    timeout: Annotated[float | None, typer.Option(help="Per-scenario timeout [s].")] = None,
    suite_version: Annotated[str | None, typer.Option(
        "--suite-version", help="Generate the built-in sets of that version's suite at this "
        "earlier version (e.g. val14-3), to reproduce or resume results made with it.")] = None,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="Run failed tasks "
                                               "again.")] = False,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress "
                                           "bar with ETA and failures.")
                        ] = True,
    list_presets: Annotated[bool, typer.Option("--list", help="List the presets and exit.")
                            ] = False,
    report: Annotated[bool, typer.Option("--report/--no-report", help="Write the report "
                                         "into OUT/report when done.")] = False,
    allow_import: Annotated[bool, typer.Option(
        "--allow-import", help="Let planner names be import paths package.module:Factory "
        "(this imports and runs that code; off by default: configs are data).")] = False,
) -> None:
    """Run an experiment (planners x modes x scenarios x seeds) and print its table.

    The whole config is checked before any work. A failing task is recorded and the run goes
    on; the exit status is 1 when any task failed. Killing the run loses at most the scenarios
    in flight: the same command resumes it.
    """
    if list_presets:
        _print_presets()
        return
    if config is None or out is None:
        raise _fail("--config and --out are required (see --list for presets)")
    console = make_console()
    with _import_opt_in(allow_import):
        summary = _run(config, out, backend=backend, address=address, workers=workers, llm=llm,
                       seeds=seeds, per_type=per_type, limit=limit, timeout=timeout,
                       retry_failed=retry_failed, progress=progress, suite_version=suite_version,
                       llm_settings={k: v for k, v in (("n_threads", llm_threads),
                                                       ("n_batch", llm_batch),
                                                       ("n_ctx", llm_ctx)) if v is not None})
    print_results(out, console=console)
    failed = summary.errors + summary.timeouts + summary.crashed
    console.print(f"{summary.ran} run, {summary.skipped} already done, {failed} failed "
                  f"({summary.timeouts} timeouts, {summary.crashed} crashed) in "
                  f"{summary.wall_time_s:.1f} s → {summary.out}", highlight=False)
    if report:
        from llm_assist.experiments.report import write_report

        files = write_report(out, Path(out) / "report")
        console.print(f"report: {files.html}")
    if failed:
        raise _fail(f"{failed} task(s) failed; their rows in {out} hold the errors "
                    "(--retry-failed runs them again)", 1)


def print_results(results: Path | str, *, console: object = None) -> None:
    """Print a results folder's table in the paper's format."""
    from rich.console import Console

    from llm_assist.experiments import tables
    from llm_assist.experiments.store import ResultsStore

    store = ResultsStore.open_existing(results)
    cfg = store.config()
    records = store.read_table().to_pylist()
    if not records:
        return
    t = tables.build_table(records, title=cfg.table.title or cfg.name,
                           row_header=cfg.table.row_header,
                           order=cfg.table.rows or [p.label for p in cfg.planners],
                           baseline=cfg.table.baseline, n_boot=1000)
    con = console if isinstance(console, Console) else make_console()
    if con.is_terminal:
        con.print(t.to_rich())
    else:  # logs and pipes get Markdown, which stays readable at any width
        con.print(t.to_markdown(ci=True), markup=False, highlight=False, soft_wrap=True)


def report(
    results: Annotated[Path, typer.Argument(help="A results folder from `benchmark`.")],
    out: Annotated[Path, typer.Option("--out", help="Where to write report.md / .html.")],
    candidate: Annotated[str | None, typer.Option(help="Planner label to analyse per "
                                                  "scenario.")] = None,
    baseline: Annotated[str | None, typer.Option(help="Its baseline label.")] = None,
    top: Annotated[int, typer.Option(min=0, help="Scenarios shown per side.")] = 3,
    animations: Annotated[bool, typer.Option("--animations/--no-animations", help="Embed GIFs "
                                             "of the best and worst scenarios (re-simulated "
                                             "when no history was saved).")] = True,
) -> None:
    """Write a Markdown report and a self-contained HTML page for a results folder."""
    from llm_assist.experiments.report import write_report
    from llm_assist.experiments.store import StoreError

    try:
        files = write_report(results, out, candidate=candidate, baseline=baseline, top_k=top,
                             animations=animations)
    except StoreError as exc:
        raise _fail(str(exc)) from None
    make_console().print(f"wrote {files.markdown} and {files.html}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``benchmark`` and ``report`` to the root CLI."""
    app.command("benchmark")(benchmark)
    app.command("report")(report)
