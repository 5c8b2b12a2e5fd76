"""Byte-identity guard for refactors: scenario files, histories and metric results.

``python -m tests.golden.bytes --write`` records the sha256 of a small fixed set of generated
artefacts in ``hashes.json``; ``test_byte_identity`` regenerates them and compares. A refactor
that is meant to be behaviour-free must leave every hash as it was; a deliberate change of an
output format re-records the hashes in the same commit and says why.

Histories store wall times (``planner_runtime_s``, the ``timing`` summary in the metadata and the
LLM latencies in the planner reports); those are zeroed before hashing because they differ
between runs by design.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

HASHES = Path(__file__).with_name("hashes.json")

SCENARIO_TYPES = (
    "starting_left_turn",
    "stopping_with_lead",
    "changing_lane",
    "near_multiple_vehicles",
    "hard_stopped_vehicle_blocking_lane",
)
"""Several built-in generators (intersections, leads, lane changes, crowds, a long-tail case)."""

RUNS = (
    ("starting_left_turn", "pdm_closed", "nonreactive"),
    ("stopping_with_lead", "pdm_closed", "reactive"),
    ("changing_lane", "idm", "reactive"),
    ("near_multiple_vehicles", "idm", "nonreactive"),
    ("hard_stopped_vehicle_blocking_lane", "pdm_closed", "reactive"),
    ("stopping_with_lead", "log_replay", "nonreactive"),
    ("near_multiple_vehicles", "log_replay", "reactive"),
    ("hard_stopped_vehicle_blocking_lane", "llm_assist_par", "nonreactive"),
    ("hard_stopped_vehicle_blocking_lane", "llm_assist_unc", "reactive"),
    ("hard_stopped_vehicle_blocking_lane", "search_assist", "nonreactive"),
)
"""(scenario type, planner, simulation mode) of each recorded history; the LLM planners use
the deterministic ``scripted`` LLM; ``search_assist`` scores extra trajectories without one."""

ALWAYS = {"trigger": {"always": True}, "max_queries": 2}
"""Assist configuration of the recorded runs: the LLM (or search) steps in at every step."""

PLANNER_ARGS: dict[str, dict[str, Any]] = {
    "llm_assist_par": {"llm": "scripted", "config": {**ALWAYS, "comparison": "joint"}},
    "llm_assist_unc": {"llm": "scripted", "config": ALWAYS},
    "search_assist": {"config": {**ALWAYS, "comparison": "joint"}},
}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


WALL_TIME_KEYS = frozenset({"llm_time_s", "latency_s"})
"""Report fields that hold measured wall time."""


def _zero_wall_times(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: 0.0 if k in WALL_TIME_KEYS else _zero_wall_times(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_zero_wall_times(v) for v in value]
    return value


def _without_wall_times(history: Any) -> Any:
    """The history with its wall-clock fields (runtimes, timing summary, LLM latencies) zero."""
    metadata = dict(history.metadata)
    if "timing" in metadata:
        metadata["timing"] = {k: 0.0 for k in metadata["timing"]}
    return replace(history, planner_runtime_s=np.zeros_like(history.planner_runtime_s),
                   metadata=metadata,
                   planner_reports=tuple(_zero_wall_times(r) for r in history.planner_reports))


def compute() -> dict[str, str]:
    """Regenerate every artefact and return ``{name: sha256}``."""
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.planners.registry import make_planner
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.config import preset
    from llm_assist.sim.history import history_to_bytes
    from llm_assist.sim.simulator import Simulator
    from llm_assist.world.files import scenario_to_bytes

    out: dict[str, str] = {}
    evaluations = []
    scenarios = {t: generate_scenario(t, 0, 0) for t in SCENARIO_TYPES}
    for t, scn in scenarios.items():
        out[f"scenario/{t}"] = _sha(scenario_to_bytes(scn))
    for t, planner, mode in RUNS:
        scn = scenarios[t]
        made = make_planner(planner, **PLANNER_ARGS.get(planner, {}))
        result = Simulator(scn, made, preset(mode)).run()
        hist = _without_wall_times(result.history)
        out[f"history/{t}/{planner}/{mode}"] = _sha(history_to_bytes(hist, scn))
        evaluation = evaluate_history(hist, scn)
        text = json.dumps(evaluation.to_dict(), indent=1, allow_nan=False)  # export's layout
        out[f"metrics/{t}/{planner}/{mode}"] = _sha(text.encode())
        evaluations.append(evaluation)
    out.update(_results_store(evaluations))
    return out


def _results_store(evaluations: list[Any]) -> dict[str, str]:
    """Hashes of what ``write_results`` stores: CSV and Markdown bytes, Parquet schema + values."""
    import tempfile

    import pyarrow.parquet as pq

    from llm_assist.metrics.export import write_results

    out: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        _, paths = write_results(evaluations, tmp, title="golden")
        for path in sorted(paths):
            name = f"results/{path.relative_to(tmp)}"
            if path.suffix == ".parquet":
                table = pq.read_table(path)
                body = str(table.schema) + json.dumps(table.to_pydict(), sort_keys=True)
                out[name] = _sha(body.encode())
            else:
                out[name] = _sha(path.read_bytes())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--write", action="store_true", help="Record the hashes.")
    args = parser.parse_args(argv)
    hashes = compute()
    if args.write:
        HASHES.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(hashes)} hashes to {HASHES}")
        return 0
    recorded = json.loads(HASHES.read_text())
    bad = [k for k in sorted(set(recorded) | set(hashes)) if recorded.get(k) != hashes.get(k)]
    for k in bad:
        print(f"differs: {k}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
