"""The distillation benchmark in one command: choose the best fixed set on training seeds, then
compare every method on unseen seeds and print (or write) the table.

    PYTHONPATH=src .venv/bin/python benchmarks/distilled_table.py --out runs/distilled \
        [--hard-seeds 100-103] [--val14-seeds 100-100] [--modes nonreactive,reactive] \
        [--select-seeds 0-4] [--methods ...] [--write-doc docs/llm_assist.md]

Stage 1 runs every :data:`~llm_assist.distill.evaluate.FIXED_SETS` entry on training seeds
(``--select-seeds``, hard and val14 types, non-reactive) and keeps the best mean; stage 2 runs
PDM-Closed, that fixed set, search-assist, PAR with the base and the taught model and the menu
oracle on the evaluation seeds. Both stages resume from ``--out``. ``--write-doc`` replaces the
block between ``<!-- distilled:begin -->`` and ``<!-- distilled:end -->``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from docblock import write_block


def main() -> int:
    from llm_assist.distill.dataset import seed_range, type_groups
    from llm_assist.distill.evaluate import FIXED_SETS, run_benchmark, summary
    from llm_assist.distill.label import LabelJob
    from llm_assist.scenarios.builtin.suite import HARD_TYPES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--hard-seeds", default="100-103")
    ap.add_argument("--val14-seeds", default="100-100")
    ap.add_argument("--select-seeds", default="0-4")
    ap.add_argument("--modes", default="nonreactive,reactive")
    ap.add_argument("--methods", default="pdm_closed,fixed,search_assist,par_base,par_taught,"
                                         "par_taught_fixed,"
                                         "oracle")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--stage", default="all", choices=("select", "eval", "all"))
    ap.add_argument("--fixed", default=None, help="skip selection: use this fixed set")
    ap.add_argument("--write-doc", type=Path, default=None)
    args = ap.parse_args()
    if min(seed_range(args.hard_seeds) + seed_range(args.val14_seeds)) < 100:
        print("error: evaluation seeds must be >= 100 (training uses seeds < 100)",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def jobs(seeds: str, modes: list[str]) -> list[LabelJob]:
        groups = type_groups()
        return [LabelJob(suite, t, s, 0, m) for (suite, types), ss in
                zip((groups["hard"], groups["val14"]), seeds.split("|"), strict=True)
                for s in seed_range(ss) for t in types for m in modes]

    def show(rec: dict) -> None:
        print(f"{time.perf_counter() - t0:6.0f}s {rec['method']:22s} {rec['key']}: "
              f"{100 * rec['score']:.1f}", flush=True)

    # Stage 1: the best fixed set, on training seeds only.
    select = [] if args.fixed else run_benchmark(args.out / "select.jsonl",
                           ["pdm_closed", *(f"fixed:{n}" for n in FIXED_SETS)],
                           jobs(f"{args.select_seeds}|{args.select_seeds.split('-')[0]}",
                                ["nonreactive"]), show, args.workers)
    means = {}
    for m in {r["method"] for r in select}:
        means[m] = sum(r["score"] for r in select if r["method"] == m) / max(
            1, sum(1 for r in select if r["method"] == m))
    fixed = args.fixed or max((m for m in means if m.startswith("fixed:")),
                              key=lambda m: means[m])
    print("training-seed means: " + ", ".join(f"{m} {100 * v:.1f}" for m, v in
                                              sorted(means.items(), key=lambda x: -x[1])))
    print(f"best fixed set: {fixed}")
    if args.stage == "select":
        return 0

    methods = [fixed if m == "fixed" else m for m in args.methods.split(",")]
    modes = args.modes.split(",")
    records = run_benchmark(args.out / "eval.jsonl", methods,
                            jobs(f"{args.hard_seeds}|{args.val14_seeds}", modes), show,
                            args.workers)
    groups = {"hard": lambda r: r["suite"] == "easy",
              "val14": lambda r: r["suite"] == "val14"}
    groups.update({t: (lambda r, t=t: r["type"] == t) for t in HARD_TYPES})
    table = summary(records, methods, groups)
    head = (f"Unseen seeds: hard types {args.hard_seeds}, val14 types {args.val14_seeds}; "
            f"best fixed set chosen on training seeds {args.select_seeds}: `{fixed}` "
            + (f"(training-seed mean {100 * means[fixed]:.1f} vs PDM-Closed "
               f"{100 * means['pdm_closed']:.1f})." if fixed in means else "(given)."))
    text = head + "\n\n" + table
    print(text)
    if args.write_doc:
        write_block(args.write_doc, "distilled", text + "\n", append_missing=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
