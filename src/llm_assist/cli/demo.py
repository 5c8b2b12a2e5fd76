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
    "following_lane_with_lead",
    "stopping_with_lead",
    "starting_left_turn",
    "waiting_for_pedestrian_to_cross",
    "hard_cones_intruding_lane",
    "hard_stopped_vehicle_blocking_lane",
    "hard_pedestrian_stepping_out",
    "hard_lane_end_early_merge",
)
"""Four standard Val14 types and four long-tail ones, one scenario each by default."""


def demo_config(per_type: int = 1, llm: str = "embedded", queries: int = 4):  # type: ignore[no-untyped-def]
    """The demo experiment: non-reactive, PDM-Closed and PAR, ``per_type`` scenarios per type."""
    from llm_assist.experiments.config import (
        ExperimentConfig,
        LLMSpec,
        PlannerSpec,
        ScenarioSetSpec,
        TableSpec,
    )

    return ExperimentConfig(
        name="demo",
        description="PDM-Closed vs LLM-Assist (PAR) with the embedded local model on a built-in "
                    "subset (non-reactive).",
        planners=(
            PlannerSpec("pdm_closed", label="PDM-Closed"),
            PlannerSpec("llm_assist_par", label="LLM-Assist PAR",
                        params={"config": {"max_queries": queries}}),
        ),
        modes=("nonreactive",),
        scenarios=(ScenarioSetSpec(kind="builtin", subset="all", per_type=per_type,
                                   types=DEMO_TYPES),),
        llm=LLMSpec(preset=llm),
        table=TableSpec("PDM-Closed vs LLM-Assist (PAR), built-in subset, non-reactive",
                        "Method", baseline="PDM-Closed"),
    )


def demo(
    out: Annotated[Path, typer.Option("--out", help="Results folder (re-run to resume).")
                   ] = Path("runs/demo"),
    per_type: Annotated[int, typer.Option("--per-type", min=1, help="Scenarios per type.")] = 1,
    llm: Annotated[str, typer.Option(help="LLM preset (embedded, scripted, openai, ...).")
                   ] = "embedded",
    queries: Annotated[int, typer.Option(min=1, max=8, help="LLM queries per triggered step.")
                       ] = 4,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel workers.")] = None,
) -> None:
    """Run the main job and print the paper-style table (Score, Collisions, TTC, ... x100)."""
    from rich.console import Console

    from llm_assist.cli.experiments import print_results
    from llm_assist.experiments.runner import run_experiment

    console = Console()
    console.print(f"[bold]llm-assist demo[/]: PDM-Closed vs LLM-Assist (PAR, {llm} LLM) on "
                  f"{per_type * len(DEMO_TYPES)} built-in scenarios → {out}", highlight=False)
    summary = run_experiment(demo_config(per_type, llm, queries), out, workers=workers,
                             progress=True)
    print_results(out, console=console)
    console.print(f"{summary.ran} run, {summary.skipped} already done, "
                  f"{summary.errors + summary.timeouts + summary.crashed} failed in "
                  f"{summary.wall_time_s:.1f} s", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to the root CLI."""
    app.command("demo")(demo)
