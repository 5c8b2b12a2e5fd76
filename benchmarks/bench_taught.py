"""PAR with LoRA adapters against PDM-Closed, one built-in scenario per type and seed (non-reactive
unless ``--mode reactive``): the quick check of a taught adapter on seeds its training never saw.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_taught.py --adapters taught,runs/x.gguf \
        --seeds 100,101,102 --types hard

``taught`` is the shipped adapter, ``base`` the raw model (no adapter); any other entry is a GGUF
adapter file. Each row prints the
score [0-100], LLM calls, calls whose candidate was chosen and wall seconds; the last lines are
the means. The full comparison (fixed set, search-assist, oracle, both modes, CIs) is
``benchmarks/distilled_table.py``.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> int:
    import numpy as np

    from llm_assist.llm.config import LLMConfig
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.planners.assist.factory import make_par
    from llm_assist.planners.pdm.factory import make_pdm_closed
    from llm_assist.scenarios.builtin.suite import (
        HARD_TYPES,
        SCENARIO_TYPES,
        generate_scenario,
        suite_types,
    )
    from llm_assist.sim.simulator import run_simulation

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--adapters", default="taught")
    ap.add_argument("--seeds", default="100,101,102")
    ap.add_argument("--types", default="hard", help="hard | val14 | comma-separated types")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--mode", default="nonreactive", choices=("nonreactive", "reactive"))
    ap.add_argument("--suite", default="easy",
                    help="built-in suite: easy (holds the hard types) or val14 (calibrated)")
    ap.add_argument("--pdm-preset", default="faithful",
                    help="PDM-Closed preset under PAR and the baseline (e.g. wide_offsets)")
    args = ap.parse_args()
    if any(int(s) < 100 for s in args.seeds.split(",")):
        ap.error("report on seeds >= 100 (the training uses seeds < 100)")
    types = {"hard": HARD_TYPES, "val14": SCENARIO_TYPES}.get(args.types) or tuple(
        t for t in args.types.split(",") if t)
    try:
        missing = sorted(set(types) - set(suite_types(args.suite)))
    except ValueError as exc:  # an unknown suite
        ap.error(str(exc))
    if missing:
        ap.error(f"suite {args.suite!r} has no type {', '.join(missing)} (the hard types are in "
                 "'easy')")
    adapters = [a for a in args.adapters.split(",") if a]
    scores: dict[str, list[float]] = {"pdm_closed": [], **{a: [] for a in adapters}}
    c0 = time.process_time()
    for seed in (int(s) for s in args.seeds.split(",")):
        for stype in types:
            sc = generate_scenario(stype, 0, seed, suite=args.suite)
            run = run_simulation(sc, make_pdm_closed(args.pdm_preset), mode=args.mode)
            scores["pdm_closed"].append(100 * evaluate_history(run.history, sc).score)
            line = [f"{seed} {stype:<40} pdm_closed {scores['pdm_closed'][-1]:5.1f}"]
            for a in adapters:
                planner = make_par(llm=LLMConfig(adapter=None if a == "base" else a,
                                                 n_threads=args.threads),
                                   config={"timeout_s": 600.0}, pdm_preset=args.pdm_preset)
                t0 = time.perf_counter()
                run = run_simulation(sc, planner, mode=args.mode)
                s = planner.summary()
                scores[a].append(100 * evaluate_history(run.history, sc).score)
                line.append(f"{os.path.basename(a)} {scores[a][-1]:5.1f} (calls {s['calls']}, "
                            f"chosen {s['chosen_llm']}, {time.perf_counter() - t0:.0f} s)")
            print(" | ".join(line), flush=True)
    for name, vals in scores.items():
        print(f"mean {name}: {float(np.mean(vals)):.1f} over {len(vals)} scenarios")
    print(f"CPU {time.process_time() - c0:.0f} s, load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
