"""Tune the bend trigger's lateral acceleration on training seeds: how often each rule fires on
PDM-Closed's own closed loop (hard bends vs the Val14 types), then PAR with the scripted solver
on the hard bends under each rule.

    PYTHONPATH=src .venv/bin/python benchmarks/tune_bend.py [--seeds 0-19] \
        [--rules 2:1,5:2,6:1,6:2,7:1] [--solver-rules 2:1,6:1,7:1] [--workers 2] \
        [--write-doc docs/llm.md]

A rule ``A:M`` fires when PDM's plan reaches a bend sharper than 40 m radius more than ``M`` m/s
faster than ``sqrt(A x radius)`` (``TriggerConfig.bend_lat_accel_mps2`` / ``bend_margin_mps``).
Stage 1 runs PDM-Closed once per scenario (hard_sharp_turn_too_fast of the ``easy`` suite and
the 14 types of the calibrated ``val14`` suite, non-reactive) and records the sharp points ahead
of every plan, so every rule is read from one run; stage 2 runs PAR with the solver per rule.
Seeds must be < 100 (reported results use seeds >= 100). ``--write-doc`` replaces the block
between ``<!-- tune_bend:begin -->`` and ``<!-- tune_bend:end -->``.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from docblock import write_block

BEND_TYPE = "hard_sharp_turn_too_fast"
SHARP_RADIUS_M = 40.0
LOOKAHEAD_M = 80.0
DECEL_MPS2 = 2.0

Rule = tuple[float, float]
# Per step: curvature (M,) [1/m] and the plan's arrival speed (M,) [m/s] at the sharp points ahead.
Steps = list[tuple[np.ndarray, np.ndarray]]


def _probe(job: tuple[str, str, int]) -> tuple[str, int, float, Steps]:
    """PDM-Closed closed loop on one scenario: its score and the sharp points of each plan."""
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.planners.assist.hazards import plan_profile, sharp_bends_ahead
    from llm_assist.planners.assist.pdm_backend import PDMClosedBackend
    from llm_assist.planners.assist.trigger import Trigger
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.planner import Planner, PlannerInitialization, PlannerInput, Trajectory
    from llm_assist.sim.simulator import run_simulation
    from llm_assist.world.scenario import Scenario

    class Probe(Planner):
        def __init__(self) -> None:
            super().__init__()
            self.pdm, self.trig, self.steps = PDMClosedBackend(), Trigger(), []

        def initialize(self, initialization: PlannerInitialization,
                       scenario: Scenario | None = None) -> None:
            self.pdm.initialize(initialization, scenario)
            self.trig.initialize(initialization)

        def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
            outcome = self.pdm.plan(planner_input)
            state = self.trig.lane_state(planner_input)
            points = (np.zeros(0), np.zeros(0))
            if state is not None:
                s, v = plan_profile(outcome.trajectory)
                points = sharp_bends_ahead(state.path, state.s_ego, s, v,
                                           sharp_radius_m=SHARP_RADIUS_M,
                                           lookahead_m=LOOKAHEAD_M, decel_mps2=DECEL_MPS2)
            self.steps.append(points)
            return outcome.trajectory

    suite, stype, seed = job
    sc = generate_scenario(stype, 0, seed, suite=suite)
    probe = Probe()
    run = run_simulation(sc, probe, mode="nonreactive")
    return stype, seed, evaluate_history(run.history, sc).score, probe.steps


def _solver(job: tuple[Rule, int]) -> tuple[Rule, int, float]:
    """PAR with the scripted solver on one hard bend under one rule."""
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.planners.assist.factory import make_par
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.simulator import run_simulation

    (a, m), seed = job
    sc = generate_scenario(BEND_TYPE, 0, seed)
    par = make_par(llm="solver", config={"trigger": {"bend_lat_accel_mps2": a,
                                                     "bend_margin_mps": m}})
    run = run_simulation(sc, par, mode="nonreactive")
    return (a, m), seed, evaluate_history(run.history, sc).score


def fires(points: tuple[np.ndarray, np.ndarray], rule: Rule) -> bool:
    """Whether a plan's sharp points fire rule ``(a, margin)`` (the trigger's own check)."""
    from llm_assist.planners.assist.hazards import comfort_excess

    a, m = rule
    return comfort_excess(*points, a)[0] > m


def _rules(text: str) -> list[Rule]:
    out = []
    for item in text.split(","):
        a, _, m = item.partition(":")
        out.append((float(a), float(m)))
    return out


def main() -> int:
    from llm_assist.distill.dataset import seed_range
    from llm_assist.scenarios.builtin.suite import SCENARIO_TYPES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--rules", default="2:1,5:1,5:2,6:0,6:1,6:2,7:1")
    ap.add_argument("--solver-rules", default="2:1,5:2,6:1,6:2,7:1")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write-doc", type=Path, default=None)
    args = ap.parse_args()
    try:
        seeds, rules, solver_rules = (seed_range(args.seeds), _rules(args.rules),
                                      _rules(args.solver_rules) if args.solver_rules else [])
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if max(seeds) >= 100:
        print("error: tune on training seeds (< 100)", file=sys.stderr)
        return 2
    t0, c0 = time.perf_counter(), time.process_time()
    jobs = [("easy", BEND_TYPE, s) for s in seeds]
    jobs += [("val14", t, s) for s in seeds for t in SCENARIO_TYPES]
    with ProcessPoolExecutor(args.workers) as pool:
        probes = list(pool.map(_probe, jobs))
        solved = list(pool.map(_solver, [(r, s) for r in solver_rules for s in seeds]))
    hard = [p for p in probes if p[0] == BEND_TYPE]
    val = [p for p in probes if p[0] != BEND_TYPE]
    pdm_mean = 100 * statistics.fmean(p[2] for p in hard)
    out = [f"{len(seeds)} training seeds; PDM-Closed on {BEND_TYPE}: {pdm_mean:.1f}", "",
           "| rule `a:margin` | hard bends fired | median first step | Val14 steps fired "
           "| Val14 scenarios fired (by type) | PAR + solver, hard bends |",
           "|---|---:|---:|---:|---|---:|"]
    for rule in rules:
        firsts = []
        for _, _, _, steps in hard:
            hit = [fires(p, rule) for p in steps]
            if any(hit):
                firsts.append(hit.index(True))
        n_steps = sum(len(st) for *_, st in val)
        n_fired = sum(fires(p, rule) for *_, st in val for p in st)
        by_type: Counter[str] = Counter(t for t, _, _, st in val
                                        if any(fires(p, rule) for p in st))
        solver = [sc for r, _, sc in solved if r == rule]
        out.append(f"| `{rule[0]:g}:{rule[1]:g}` | {len(firsts)}/{len(hard)} "
              f"| {statistics.median(firsts) if firsts else '-'} "
              f"| {100 * n_fired / max(1, n_steps):.2f} % "
              f"| {sum(by_type.values())}/{len(val)} "
              f"({', '.join(f'{t} {n}' for t, n in by_type.most_common()) or 'none'}) "
              f"| {f'{100 * statistics.fmean(solver):.1f}' if solver else '-'} |")
    workers = resource.getrusage(resource.RUSAGE_CHILDREN)
    out += ["", f"{time.perf_counter() - t0:.0f} s wall, "
                f"{time.process_time() - c0 + workers.ru_utime + workers.ru_stime:.0f} s CPU "
                f"({args.workers} workers)"]
    text = "\n".join(out)
    print(text)
    if args.write_doc:
        write_block(args.write_doc, "tune_bend", text + "\n", append_missing=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
