"""LLM-Assist planners in closed loop on the built-in suite: score, LLM call rate, queries per
call and LLM time per step, beside PDM-Closed.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_assist.py                 # scripted LLM
    PYTHONPATH=src .venv/bin/python benchmarks/bench_assist.py --llm embedded \
        --types following_lane_with_lead --iterations 40                         # local model

``--llm scripted`` answers every PAR query with a fixed reply, by default a cycle of three
plausible edits (slower, wider offsets, more cautious following) so the loop and the choice are
exercised; ``--llm solver`` the scripted solver (:mod:`llm_assist.planners.assist.solver`:
what the compact scene calls for, so call rates and the mechanism's effect show without a
model); ``--llm embedded`` runs the in-process SmolLM2-135M model (slow on CPU: use few
scenarios and iterations). ``--preset improved`` adds the stuck / brake triggers and the joint
comparison. "llm ms/step" is LLM latency for the LLM planners and the whole search loop
(PDM evaluations included) for search_assist.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from typing import Any

from llm_assist.llm.config import LLMConfig
from llm_assist.llm.scripted import ScriptedClient
from llm_assist.metrics.evaluate import evaluate_history
from llm_assist.planners.assist.factory import make_par, make_search, make_unc
from llm_assist.planners.pdm import PDMClosedPlanner
from llm_assist.scenarios.builtin import types as builtin_types
from llm_assist.scenarios.builtin.suite import HARD_TYPES, SCENARIO_TYPES, generate_scenario
from llm_assist.sim.planner import Planner
from llm_assist.sim.simulator import run_simulation
from llm_assist.world.scenario import Scenario

SCRIPTED_PAR = [
    "```python\nnew_args[\"speed_limit_fraction\"] = [0.1, 0.2, 0.3, 0.4, 0.5]\n```\n"
    "Reasoning: slow down.",
    "```python\nnew_args[\"lateral_offsets\"] = [-2.0, -1.0, 1.0, 2.0]\n```\n"
    "Reasoning: try wider offsets.",
    "```python\nnew_args[\"headway_time\"] = 3.0\nnew_args[\"min_gap_to_lead_agent\"] = 3.0\n```\n"
    "Reasoning: keep more distance.",
]
SCRIPTED_UNC = ("Trajectory: [(8.0, 0.0), (16.0, 0.0), (24.0, 0.0), (32.0, 0.0)]\n"
                "Reasoning: keep the lane at 4 m/s.")


def truncate(sc: Scenario, iterations: int | None) -> Scenario:
    if iterations is None or iterations >= sc.num_iterations:
        return sc
    n = sc.num_history + iterations
    return replace(sc, time_us=sc.time_us[:n], ego_states=sc.ego_states[:n],
                   tracks=replace(sc.tracks, states=sc.tracks.states[:n],
                                  valid=sc.tracks.valid[:n]),
                   traffic_lights=replace(sc.traffic_lights,
                                          status=sc.traffic_lights.status[:n]))


THREADS: dict[str, int | None] = {"n": None}


def build(name: str, llm: str, max_queries: int, preset: str | None) -> Planner:
    cfg: dict[str, Any] = {"max_queries": max_queries}
    if name == "pdm_closed":
        return PDMClosedPlanner()
    if name == "search_assist":
        return make_search(preset=preset or "paper", config=cfg)
    maker = make_par if name == "llm_assist_par" else make_unc
    if llm == "scripted":
        client = ScriptedClient.cycling(SCRIPTED_PAR if name == "llm_assist_par"
                                        else [SCRIPTED_UNC])
        return maker(llm=client, preset=preset or "paper", config=cfg)
    if llm == "solver":  # the scripted solver (what the compact scene calls for)
        return maker(llm="solver", preset=preset, config=cfg)
    llm_cfg = LLMConfig.preset(llm)
    if THREADS["n"] is not None and llm_cfg.backend == "llamacpp":
        llm_cfg = llm_cfg.replace(n_threads=THREADS["n"])
    return maker(llm=llm_cfg, preset=preset, config=cfg)


def run_one(name: str, sc: Scenario, llm: str, max_queries: int,
            preset: str | None = None) -> dict[str, Any]:
    planner = build(name, llm, max_queries, preset)
    t0 = time.perf_counter()
    result = run_simulation(sc, planner, mode="nonreactive")
    wall = time.perf_counter() - t0
    h = result.history
    steps = max(1, h.num_samples)
    reports = list(h.planner_reports)
    calls = [r["llm_call"] for r in reports if isinstance(r, dict) and "llm_call" in r]
    queries = sum(max(c["num_queries"], len(c["candidates"]) - 1) for c in calls)
    llm_time = sum(float(c["llm_time_s"]) for c in calls)
    failed = sum(1 for c in calls for cand in c["candidates"][1:] if cand["score"] is None)
    try:
        score = evaluate_history(h, sc).score
    except Exception as exc:  # a run that stopped early cannot always be scored
        score = float("nan")
        print(f"  ! {name} on {sc.token}: metrics failed: {exc}")
    return {
        "planner": name, "scenario": sc.scenario_type, "score": score, "steps": steps,
        "calls": len(calls), "call_rate": len(calls) / steps, "queries": queries,
        "failed": failed, "chosen_llm": sum(c["chosen_source"] != "pdm" for c in calls),
        "llm_time_per_step_s": llm_time / steps, "wall_s": wall,
        "planner_ms_per_step": 1000 * float(h.planner_runtime_s.mean()) if steps else 0.0,
        "error": result.error,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--types", default="all", help="all | val14 | hard | comma-separated types")
    ap.add_argument("--per-type", type=int, default=1)
    ap.add_argument("--iterations", type=int, default=None, help="truncate scenarios")
    ap.add_argument("--planners", default="pdm_closed,llm_assist_par,search_assist")
    ap.add_argument("--llm", default="scripted")
    ap.add_argument("--max-queries", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default=None, help="AssistConfig preset (paper / improved / ...)")
    ap.add_argument("--threads", type=int, default=None, help="CPU threads of a local model")
    args = ap.parse_args()
    THREADS["n"] = args.threads
    known = set(builtin_types.GENERATORS)
    if args.types == "all":
        types = [t for t in (*SCENARIO_TYPES, *HARD_TYPES) if t in known]
    elif args.types == "val14":
        types = list(SCENARIO_TYPES)
    elif args.types == "hard":
        types = [t for t in HARD_TYPES if t in known]
    else:
        types = args.types.split(",")
    planners = args.planners.split(",")
    rows: list[dict[str, Any]] = []
    for stype in types:
        for i in range(args.per_type):
            sc = truncate(generate_scenario(stype, i, args.seed), args.iterations)
            for name in planners:
                row = run_one(name, sc, args.llm, args.max_queries, args.preset)
                rows.append(row)
                print(f"{stype:58s} {name:15s} score {row['score']:.3f} calls "
                      f"{row['calls']:3d}/{row['steps']} queries {row['queries']:3d} chosen "
                      f"{row['chosen_llm']:3d} llm {1000 * row['llm_time_per_step_s']:8.1f} ms/step"
                      f" planner {row['planner_ms_per_step']:7.1f} ms/step", flush=True)
    print("\nsummary (mean over scenarios)")
    print(f"{'planner':15s} {'score':>7s} {'call rate':>9s} {'q/call':>7s} {'chosen':>7s} "
          f"{'llm ms/step':>11s} {'planner ms/step':>15s}")
    for name in planners:
        rs = [r for r in rows if r["planner"] == name]
        calls = sum(r["calls"] for r in rs)
        scores = [r["score"] for r in rs if r["score"] == r["score"]]
        print(f"{name:15s} {statistics.fmean(scores) if scores else float('nan'):7.3f} "
              f"{statistics.fmean(r['call_rate'] for r in rs):9.3f} "
              f"{(sum(r['queries'] for r in rs) / calls) if calls else 0.0:7.2f} "
              f"{sum(r['chosen_llm'] for r in rs):7d} "
              f"{1000 * statistics.fmean(r['llm_time_per_step_s'] for r in rs):11.1f} "
              f"{statistics.fmean(r['planner_ms_per_step'] for r in rs):15.1f}")


if __name__ == "__main__":
    main()
