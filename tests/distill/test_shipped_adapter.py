"""The shipped adapter: its manifest is honest, and the taught model fixes a PDM failure on a
scenario of a seed the training never saw (real llama.cpp inference, closed loop)."""

from __future__ import annotations

import hashlib
import re

from llm_assist.llm.adapters import TAUGHT, resolve_adapter, taught_manifest
from tests.llm.conftest import needs_llama

pytestmark = [needs_llama]


def test_manifest_matches_the_shipped_files() -> None:
    from llm_assist.llm.llamacpp_models import embedded_model_path

    man = taught_manifest()
    path = resolve_adapter(TAUGHT)
    assert man["adapter_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert man["base_model_sha256"] == hashlib.sha256(
        embedded_model_path().read_bytes()).hexdigest()
    assert man["seeds"] and max(man["seeds"]) < 100  # taught on training seeds only
    assert path.stat().st_size < 8 * 2**20  # "a few MB"
    val = man["validation"]
    assert val["taught"]["parsed"] == 1.0
    assert val["taught"]["label_match"] > val["base"]["label_match"]


def test_taught_par_passes_the_cones_pdm_fails_on_an_unseen_seed() -> None:
    from llm_assist.metrics.evaluate import evaluate_history
    from llm_assist.planners.assist.factory import make_par
    from llm_assist.planners.pdm.factory import make_pdm_closed
    from llm_assist.scenarios.builtin.suite import generate_scenario
    from llm_assist.sim.simulator import run_simulation

    scenario = generate_scenario("hard_cones_intruding_lane", index=0, seed=102)
    pdm = run_simulation(scenario, make_pdm_closed(), mode="nonreactive")
    assert evaluate_history(pdm.history, scenario).score < 0.5
    # What the model decides is under test, not how fast a loaded CI machine runs it (the
    # preset's 30 s per query is exceeded when the other test workers share the two cores).
    planner = make_par("embedded", preset="embedded", config={"timeout_s": 600.0})
    run = run_simulation(scenario, planner, mode="nonreactive")
    # Held steps are "llm_called" too; the steps that asked carry the call record.
    calls = [r["llm_call"] for r in run.history.planner_reports
             if isinstance(r, dict) and r.get("llm_call")]
    assert calls, "the stall triggers fire behind the cones"
    first = calls[0]["queries"][0]
    assert first["parse"] is not None, first["backend_error"]
    assert first["parse"]["ok"] and first["parse"]["values"].get("lateral_offsets")
    # The grammar leaves the rationale's leading space to the model: with it forced as a lone
    # token the taught model wrote digits ("Reasoning: 9.") instead of its sentence.
    assert re.search(r"Reasoning: [a-z]+ [a-z]+", first["reply"]), first["reply"]
    assert evaluate_history(run.history, scenario).score > 0.9
