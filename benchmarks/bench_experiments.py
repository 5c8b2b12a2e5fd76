"""Benchmark of the experiment runner: the full built-in suite with PDM-Closed, and scaling.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_experiments.py [--per-type 20]
        [--workers 2] [--scaling-per-type 2] [--skip-full] [--skip-scaling]

1. Wall time of the default built-in suite (14 types x ``--per-type``) with PDM-Closed in the
   non-reactive challenge on ``--workers`` workers (target: under 10 minutes for 280 scenarios
   on 2 workers).
2. Scaling: the same planner on a smaller suite (``--scaling-per-type`` per type) with 1 worker
   and with 2 workers.

The suite is generated (and cached) before any clock starts; every run writes into a fresh
results folder, so nothing is resumed. Figures go to stdout.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from llm_assist.experiments import (
    ExperimentConfig,
    LLMSpec,
    PlannerSpec,
    ResultsStore,
    ScenarioSetSpec,
    run_experiment,
)
from llm_assist.experiments.tasks import resolve_scenario_set


def _config(per_type: int) -> ExperimentConfig:
    return ExperimentConfig(
        name=f"bench-pdm-{per_type}", planners=(PlannerSpec("pdm_closed", label="PDM-Closed"),),
        modes=("nonreactive",), scenarios=(ScenarioSetSpec(kind="builtin", per_type=per_type),),
        llm=LLMSpec(preset="scripted", cache_mode="off"), timeout_s=1800.0)


def _run(per_type: int, workers: int, root: Path) -> dict[str, float]:
    cfg = _config(per_type)
    out = root / f"pt{per_type}-w{workers}"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    summary = run_experiment(cfg, out, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    rows = ResultsStore.open_existing(out).read_table().to_pylist()
    steps = sum(r["num_steps"] for r in rows)
    planner_s = sum(r["planner_time_total_s"] for r in rows)
    per_scenario = [r["wall_time_s"] for r in rows]
    return {
        "scenarios": float(summary.total), "failed": float(summary.total - summary.ok),
        "wall_s": wall, "scenarios_per_min": 60.0 * summary.total / wall,
        "scenario_wall_mean_s": statistics.fmean(per_scenario),
        "planner_ms_per_step": 1000.0 * planner_s / max(steps, 1),
        "sim_s_mean": statistics.fmean(r["sim_time_s"] for r in rows),
        "eval_s_mean": statistics.fmean(r["eval_time_s"] for r in rows),
        "score_x100": 100.0 * statistics.fmean((r["score"] or 0.0) for r in rows),
    }


def _print(title: str, res: dict[str, float]) -> None:
    print(f"{title}: {res['scenarios']:.0f} scenarios ({res['failed']:.0f} failed) in "
          f"{res['wall_s']:.1f} s = {res['wall_s'] / 60:.2f} min, "
          f"{res['scenarios_per_min']:.1f} scenarios/min; per scenario {res['scenario_wall_mean_s']:.2f} s "
          f"(simulation {res['sim_s_mean']:.2f} s, metrics {res['eval_s_mean']:.2f} s); "
          f"PDM {res['planner_ms_per_step']:.1f} ms/step; score {res['score_x100']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-type", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scaling-per-type", type=int, default=2)
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    args = ap.parse_args()
    print(f"cpus: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    for pt in ({args.per_type} if not args.skip_full else set()) | (
            {args.scaling_per_type} if not args.skip_scaling else set()):
        t0 = time.perf_counter()
        n = len(resolve_scenario_set(_config(pt).scenarios[0]))
        print(f"suite per_type={pt}: {n} scenarios ready in {time.perf_counter() - t0:.1f} s "
              "(generated once, then cached)")
    root = Path(tempfile.mkdtemp(prefix="bench_experiments_"))
    try:
        if not args.skip_full:
            _print(f"full suite, PDM-Closed non-reactive, {args.workers} workers",
                   _run(args.per_type, args.workers, root))
        if not args.skip_scaling:
            one = _run(args.scaling_per_type, 1, root)
            _print("scaling, 1 worker ", one)
            two = _run(args.scaling_per_type, 2, root)
            _print("scaling, 2 workers", two)
            print(f"speed-up 1 -> 2 workers: {one['wall_s'] / two['wall_s']:.2f}x "
                  f"(efficiency {50.0 * one['wall_s'] / two['wall_s']:.0f} %)")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
