"""The main job: PDM-Closed vs LLM-Assist (PAR) on a built-in subset with the embedded LLM.

``llm-assist demo`` (what ``make demo`` runs) builds one experiment from the parts every other
command uses — the built-in suite, the planner registry, the in-process SmolLM2 model, the
experiment runner and the paper-style table — so it is a small, resumable benchmark run, not a
special code path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

DEMO_TYPES: tuple[str, ...] = (
    "hard_cones_intruding_lane",
    "hard_stopped_vehicle_blocking_lane",
    "hard_sharp_turn_too_fast",
    "hard_pedestrian_stepping_out",
    "following_lane_with_lead",
    "starting_left_turn",
)
"""Four long-tail types where PDM-Closed fails and the triggers fire, and two Val14 types
where it should not call the LLM much; one scenario each by default."""

DEMO_SEED = 100
"""The built-in generator seed of the default run: the taught adapter of the ``embedded`` preset
saw seeds < 100 only, so the demo shows it on scenarios it never saw."""


def demo_config(per_type: int = 1, llm: str = "embedded", queries: int = 1,  # type: ignore[no-untyped-def]
                threads: int | None = None, timeout_s: float = 30.0, seed: int = DEMO_SEED):
    """The demo experiment: non-reactive PDM-Closed, PAR and the search-assist control.

    ``llm="solver"`` uses the scripted solver (:mod:`llm_assist.planners.assist.solver`);
    ``seed`` is the built-in generator's (default :data:`DEMO_SEED`).
    """
    from llm_assist.experiments.config import (
        ExperimentConfig,
        LLMSpec,
        PlannerSpec,
        ScenarioSetSpec,
        TableSpec,
    )
    from llm_assist.llm.config import PRESETS

    par_params: dict[str, object] = {"config": {"max_queries": queries, "timeout_s": timeout_s}}
    if llm == "solver":
        par_params["llm"] = "solver"
    local = llm in PRESETS and PRESETS[llm].backend == "llamacpp"  # in-process llama.cpp
    overrides = {"n_threads": threads} if threads is not None and local else {}
    return ExperimentConfig(
        name="demo",
        description="PDM-Closed vs LLM-Assist (PAR) and the search-assist control on built-in "
                    "scenarios where PDM-Closed stalls (non-reactive).",
        planners=(
            PlannerSpec("pdm_closed", label="PDM-Closed"),
            PlannerSpec("llm_assist_par", label="LLM-Assist PAR", params=par_params),
            PlannerSpec("search_assist", label="Search-assist",
                        params={"preset": "improved", "config": {"search": "schedule"}}),
        ),
        modes=("nonreactive",),
        scenarios=(ScenarioSetSpec(kind="builtin", subset="all", per_type=per_type,
                                   types=DEMO_TYPES, seed=seed),),
        llm=LLMSpec(preset="scripted" if llm == "solver" else llm, overrides=overrides),
        table=TableSpec("PDM-Closed vs LLM-Assist (PAR) and search-assist, built-in subset, "
                        "non-reactive", "Method", baseline="PDM-Closed"),
    )


def demo(
    out: Annotated[Path, typer.Option("--out", help="Results folder (re-run to resume).")
                   ] = Path("runs/demo"),
    per_type: Annotated[int, typer.Option("--per-type", min=1, help="Scenarios per type.")] = 1,
    llm: Annotated[str, typer.Option(help="LLM preset (embedded, embedded-base, scripted, "
                                          "solver, openai, ...).")] = "embedded",
    seed: Annotated[int, typer.Option(min=0, help="Built-in generator seed (the taught "
                                                  "adapter was trained on seeds < 100).")
                                 ] = DEMO_SEED,
    queries: Annotated[int, typer.Option(min=1, max=8, help="LLM queries per triggered step.")
                       ] = 1,
    threads: Annotated[int | None, typer.Option(min=1, help="llama.cpp threads (embedded).")
                       ] = None,
    timeout: Annotated[float, typer.Option(min=0.1, help="Seconds per LLM request.")] = 30.0,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel workers.")] = None,
) -> None:
    """Run the main job and print the paper-style table (Score, Collisions, TTC, ... x100)."""
    from rich.console import Console

    from llm_assist.cli.experiments import print_results
    from llm_assist.experiments.runner import run_experiment

    console = Console()
    n = per_type * len(DEMO_TYPES)
    console.print(f"[bold]llm-assist demo[/]: PDM-Closed vs LLM-Assist (PAR, {llm} LLM) and "
                  f"search-assist on {n} built-in scenarios → {out}", highlight=False)
    done = [0]

    def line(row) -> None:  # type: ignore[no-untyped-def]
        done[0] += 1
        score = "–" if row.score is None else f"{100 * row.score:.1f}"
        calls = f", {row.runtime.llm_steps} calls" if row.runtime.llm_steps else ""
        console.print(f"[{done[0]}/{3 * n}] {row.planner[:14]:<14} {row.scenario_type[:30]:<30}"
                      f" {score:>5} ({row.wall_time_s:.0f} s{calls})", highlight=False,
                      soft_wrap=True)

    summary = run_experiment(demo_config(per_type, llm, queries, threads, timeout, seed), out,
                             workers=workers, progress=False, on_row=line)
    print_results(out, console=console)
    console.print(f"{summary.ran} run, {summary.skipped} already done, "
                  f"{summary.errors + summary.timeouts + summary.crashed} failed in "
                  f"{summary.wall_time_s:.1f} s", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to the root CLI."""
    app.command("demo")(demo)
