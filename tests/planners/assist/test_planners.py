"""The planners' logic against a scriptable PDM stand-in: trigger gating, the multi-query loop,
candidate-0 protection, failure handling, brake control, UNC, LLM-only and search-assist."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from llm_assist.llm.config import LLMConfig
from llm_assist.llm.errors import LLMServerError, LLMTimeoutError
from llm_assist.llm.scripted import ScriptedClient, ScriptedReply
from llm_assist.planners.assist.base import select
from llm_assist.planners.assist.config import AssistConfig
from llm_assist.planners.assist.llm_only import LLMOnlyPlanner
from llm_assist.planners.assist.par import LLMAssistPAR, canonical_args
from llm_assist.planners.assist.reasoning_log import (
    reasoning_by_step,
    reasoning_panel,
    records_from_reports,
)
from llm_assist.planners.assist.search import SearchAssistPlanner
from llm_assist.planners.assist.unc import LLMAssistUNC
from llm_assist.world.scenario import Scenario
from tests.planners.assist.helpers import (
    FakePDM,
    RaisingClient,
    initialization,
    planner_input,
    unsupported_constraint_client,
)
from tests.support.tiny import simple_scenario


def block(code: str, reason: str = "test") -> str:
    return f"```python\n{code}\n```\nReasoning: {reason}"


LEFT = block('new_args["lateral_offsets"] = [2.5]', "go left")


def left_is_good(args, pi) -> float:  # type: ignore[no-untyped-def]
    return 1.0 if 2.5 in args["lateral_offsets"] else 0.5


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return simple_scenario(num_iterations=40)


def par(client, pdm: FakePDM, scenario: Scenario, **cfg) -> LLMAssistPAR:  # type: ignore[no-untyped-def]
    p = LLMAssistPAR(client, AssistConfig(**cfg), pdm)
    p.initialize(initialization(scenario))
    return p


def test_no_trigger_no_llm_call(scenario: Scenario) -> None:
    client = ScriptedClient(default=LEFT)
    pdm = FakePDM(lambda a, pi: 1.0)
    p = par(client, pdm, scenario)
    pi = planner_input(scenario, 5)
    traj = p.compute_trajectory(pi)
    assert client.requests == [] and pdm.calls["evaluate"] == 0
    assert np.array_equal(traj.states, pdm.plan(pi).trajectory.states)
    rep = p.report()
    assert rep["llm_called"] is False and "llm_call" not in rep
    json.dumps(rep)


def test_triggered_llm_candidate_chosen_and_logged(scenario: Scenario) -> None:
    client = ScriptedClient(default=LEFT)
    pdm = FakePDM(left_is_good)
    p = par(client, pdm, scenario)
    pi = planner_input(scenario, 5)
    traj = p.compute_trajectory(pi)
    assert len(client.requests) == 1  # the first candidate clears: the loop stops
    assert traj.states[-1, 1] - pi.ego_state[1] == pytest.approx(2.5)
    call = p.report()["llm_call"]
    assert call["chosen"] == 1 and call["chosen_source"] == "llm"
    assert call["stop_reason"] == "cleared"
    assert [t["name"] for t in call["trigger"]] == ["total", "ttc"]
    (q,) = call["queries"]
    assert q["parse"]["ok"] and q["parse"]["values"] == {"lateral_offsets": [2.5]}
    assert q["parse"]["reasoning"] == "go left" and q["reply"] == LEFT
    assert q["prompt"][0]["role"] == "user" and "Ego Vehicle" in q["prompt"][0]["content"]
    assert "predicted_score" in q["prompt"][0]["content"]
    assert call["candidates"][0]["score"] == 0.5 and call["candidates"][1]["score"] == 1.0
    assert "system_prompt" in call and "# Task Overview" in call["system_prompt"]
    json.dumps(p.report(), allow_nan=False)
    # The system prompt goes out with the first record only.
    p.compute_trajectory(planner_input(scenario, 6))
    assert "system_prompt" not in p.report()["llm_call"]


def test_multi_query_with_feedback(scenario: Scenario) -> None:
    replies = [
        "I am not sure.",  # no block
        block("accel_max = 50.0"),  # out of range
        block('new_args["speed_limit_fraction"] = [0.3]'),  # valid, scores 0.6
        LEFT,  # clears
    ]
    client = ScriptedClient.cycling(replies)

    def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
        if 2.5 in args["lateral_offsets"]:
            return 0.95
        return 0.6 if args["speed_limit_fraction"] == (0.3,) else 0.5

    p = par(client, FakePDM(fn), scenario)
    p.compute_trajectory(planner_input(scenario, 3))
    call = p.report()["llm_call"]
    assert call["num_queries"] == 4 and call["chosen"] == 4
    codes = [q["parse"].get("code") for q in call["queries"]]
    assert codes == ["no_code_block", "out_of_range", None, None]
    # Each later request carries the earlier replies and the feedback.
    last = client.requests[-1]
    roles = [m.role for m in last.messages]
    assert roles == ["system", "user", "assistant", "user", "assistant", "user", "assistant",
                     "user"]
    feedback = last.messages[-1].content
    assert "Attempt 3" in feedback and "0.60" in feedback and "predicted_score" in feedback
    assert "could not be used" in last.messages[3].content
    assert call["queries"][1]["prompt"][0]["role"] == "assistant"


def test_budget_spent_best_scored_wins(scenario: Scenario) -> None:
    replies = [block("accel_max = 1.0"), block("accel_max = 2.0"), block("accel_max = 3.0"),
               block("accel_max = 4.0")]
    scores = {1.0: 0.55, 2.0: 0.7, 3.0: 0.7, 4.0: 0.2}
    p = par(ScriptedClient.cycling(replies),
            FakePDM(lambda a, pi: scores.get(a["accel_max"], 0.5)), scenario)  # type: ignore[call-overload]
    p.compute_trajectory(planner_input(scenario, 3))
    call = p.report()["llm_call"]
    assert call["stop_reason"] == "budget" and call["num_queries"] == 4
    assert call["chosen"] == 2  # 0.7 first reached by query 2 (candidate 2); ties -> earliest


def test_candidate_zero_protection_step_level(scenario: Scenario) -> None:
    """A client that always proposes harmful parameters: PAR outputs exactly PDM's plan."""
    harmful = block('new_args["lateral_offsets"] = [3.5]\nnew_args["speed_limit_fraction"] = '
                    "[1.0]\nnew_args[\"accel_max\"] = 5.0\nnew_args[\"headway_time\"] = 0.0\n"
                    'new_args["emergency_brake"] = 0.0')
    client = ScriptedClient(default=harmful)

    def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
        return 0.1 if args["accel_max"] == 5.0 else 0.5  # harm scores lower

    pdm_alone = FakePDM(fn)
    p = par(client, FakePDM(fn), scenario)
    for it in range(0, 30, 3):
        pi = planner_input(scenario, it)
        assert np.array_equal(p.compute_trajectory(pi).states, pdm_alone.plan(pi).trajectory.states)
        assert p.report()["chosen_source"] == "pdm"
    assert len(client.requests) == 10 * 4


def test_select_rule() -> None:
    from llm_assist.planners.assist.base import Candidate
    from tests.planners.assist.helpers import straight_trajectory

    pi = planner_input(simple_scenario(num_iterations=5), 0)
    t = straight_trajectory(pi, 5.0)
    c0 = Candidate(0, "pdm", t, 0.5, 0.5)
    worse_cleared = Candidate(1, "llm", t, 0.4, 0.5, cleared=True)
    tie_cleared = Candidate(2, "llm", t, 0.5, 0.5, cleared=True)
    better = Candidate(3, "llm", t, 0.9, 0.5)
    failed = Candidate(4, "llm", None, None, 0.5, error="x")
    assert select([c0, worse_cleared]) == 0  # never below PDM
    assert select([c0, tie_cleared]) == 1  # a tie that resolves the trigger wins
    assert select([c0, better, tie_cleared]) == 2  # clearing first
    assert select([c0, failed]) == 0
    assert select([c0, Candidate(1, "llm", t, 0.5, 0.5)]) == 0  # plain tie -> earliest


@pytest.mark.parametrize("stop", [True, False])
def test_backend_timeout_pdm_stands(scenario: Scenario, stop: bool) -> None:
    client = RaisingClient(LLMTimeoutError("too slow"), delay_s=0.02)
    pdm = FakePDM(lambda a, pi: 0.5)
    p = par(client, pdm, scenario, stop_on_backend_error=stop)
    pi = planner_input(scenario, 4)
    traj = p.compute_trajectory(pi)
    assert np.array_equal(traj.states, pdm.plan(pi).trajectory.states)
    call = p.report()["llm_call"]
    assert len(client.requests) == (1 if stop else 4)
    assert call["stop_reason"] == ("backend_error" if stop else "budget")
    assert "LLMTimeoutError" in call["queries"][0]["backend_error"]
    assert call["candidates"][1]["error"].startswith("LLMTimeoutError")
    # A failed request still costs its wall time.
    assert call["llm_time_s"] >= 0.02 * len(client.requests)


def test_missing_backend_never_stops(scenario: Scenario) -> None:
    cfg = LLMConfig(model_path="/nonexistent/model.gguf")
    pdm = FakePDM(lambda a, pi: 0.5)
    p = par(cfg, pdm, scenario)
    for it in (1, 2):
        pi = planner_input(scenario, it)
        assert np.array_equal(p.compute_trajectory(pi).states, pdm.plan(pi).trajectory.states)
    assert "backend unavailable" in p.report()["llm_call"]["queries"][0]["backend_error"]


def test_unsupported_constraint_retried_without(scenario: Scenario) -> None:
    client = unsupported_constraint_client(LEFT)
    p = par(client, FakePDM(left_is_good), scenario)
    p.compute_trajectory(planner_input(scenario, 2))
    assert [r.constraint is not None for r in client.requests] == [True, False]
    assert p.report()["llm_call"]["chosen_source"] == "llm"
    p.compute_trajectory(planner_input(scenario, 3))
    assert client.requests[-1].constraint is None  # remembered: no second failed attempt
    assert len(client.requests) == 3


def test_truncated_reply_still_parsed_when_block_closed(scenario: Scenario) -> None:
    client = ScriptedClient(default=ScriptedReply(block('new_args["lateral_offsets"] = [2.5]',
                                                        "I went left because"), "length"))
    p = par(client, FakePDM(left_is_good), scenario)
    p.compute_trajectory(planner_input(scenario, 2))
    call = p.report()["llm_call"]
    assert call["queries"][0]["finish_reason"] == "length"
    assert call["chosen_source"] == "llm"


def test_server_error_is_a_failed_candidate(scenario: Scenario) -> None:
    client = RaisingClient(LLMServerError("boom", 500))
    p = par(client, FakePDM(lambda a, pi: 0.5), scenario)
    p.compute_trajectory(planner_input(scenario, 2))
    assert p.report()["chosen_source"] == "pdm"


def test_invalid_for_pdm_is_a_failed_candidate(scenario: Scenario) -> None:
    # Parses (lists of 2 and 2) but PDM rejects IDM lists of a different length than 5 fractions.
    reply = block("headway_time = [1.0, 2.0]\naccel_max = [1.0, 2.0]")
    p = par(ScriptedClient(default=reply), FakePDM(lambda a, pi: 0.5), scenario, max_queries=1)
    p.compute_trajectory(planner_input(scenario, 2))
    cand = p.report()["llm_call"]["candidates"][1]
    assert cand["score"] is None and cand["error"].startswith("invalid parameters")


def test_brake_control_switch(scenario: Scenario) -> None:
    reply = block('new_args["lateral_offsets"] = [2.5]\nnew_args["emergency_brake"] = 0.0')
    seen: list[bool] = []

    def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
        seen.append(bool(args["emergency_brake"]))
        return left_is_good(args, pi)

    on = par(ScriptedClient(default=reply), FakePDM(fn), scenario, llm_controls_brake=True)
    on.compute_trajectory(planner_input(scenario, 2))
    assert seen[-1] is False
    assert "emergency_brake" in on.system_prompt.text
    off = par(ScriptedClient(default=reply), FakePDM(fn), scenario, llm_controls_brake=False)
    off.compute_trajectory(planner_input(scenario, 2))
    assert seen[-1] is True  # PDM's own setting kept
    assert "emergency_brake:" not in off.system_prompt.text
    assert '"emergency_brake"' not in off.system_prompt.text


def test_paper_base_args(scenario: Scenario) -> None:
    client = ScriptedClient(default=block("# no change"))
    seen = []

    def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
        seen.append(dict(args))
        return 0.5

    p = par(client, FakePDM(fn), scenario, base_args="paper", max_queries=1)
    assert '"accel_max": 5.0' in p.system_prompt.text
    assert '"emergency_brake": 0.0' in p.system_prompt.text
    p.compute_trajectory(planner_input(scenario, 2))
    assert seen[-1]["accel_max"] == 5.0 and seen[-1]["emergency_brake"] is False
    pdm_base = par(client, FakePDM(fn), scenario, max_queries=1)
    assert '"accel_max": 1.5' in pdm_base.system_prompt.text


def test_no_change_reuses_candidate_zero(scenario: Scenario) -> None:
    pdm = FakePDM(lambda a, pi: 0.5)
    p = par(ScriptedClient(default=block("# everything is fine")), pdm, scenario, max_queries=1)
    p.compute_trajectory(planner_input(scenario, 2))
    assert pdm.calls["evaluate"] == 0
    assert p.report()["llm_call"]["candidates"][1]["score"] == 0.5


def test_batch_queries_single_request(scenario: Scenario) -> None:
    client = ScriptedClient.cycling([block("accel_max = 1.0"), LEFT, LEFT, LEFT])
    p = par(client, FakePDM(left_is_good), scenario, batch_queries=True)
    p.compute_trajectory(planner_input(scenario, 2))
    assert len(client.requests) == 1 and client.requests[0].n == 4
    call = p.report()["llm_call"]
    assert call["chosen"] == 2 and call["stop_reason"] == "cleared"


def test_grammar_modes(scenario: Scenario) -> None:
    client = ScriptedClient(default=LEFT)
    p = par(client, FakePDM(left_is_good), scenario)
    p.compute_trajectory(planner_input(scenario, 2))
    assert client.requests[0].constraint is not None
    assert client.requests[0].constraint.name == "par_paper"
    assert client.requests[0].params.max_tokens >= client.requests[0].constraint.max_output_bytes
    none = par(ScriptedClient(default=LEFT), FakePDM(left_is_good), scenario, grammar="none")
    assert none.constraint() is None
    rf = par(ScriptedClient(default=LEFT), FakePDM(left_is_good), scenario,
             grammar="reason_first")
    assert rf.constraint().name == "par_reply"  # type: ignore[union-attr]


def test_seeds_reproducible_and_distinct(scenario: Scenario) -> None:
    def run() -> list[int | None]:
        client = ScriptedClient(default=block("accel_max = 1.0"))
        p = par(client, FakePDM(lambda a, pi: 0.5), scenario, seed=3)
        p.compute_trajectory(planner_input(scenario, 2))
        return [r.params.seed for r in client.requests]

    a, b = run(), run()
    assert a == b and len(set(a)) == 4


def test_reasoning_jsonl_and_render_text(scenario: Scenario, tmp_path: Path) -> None:
    client = ScriptedClient(default=LEFT)
    p = par(client, FakePDM(left_is_good), scenario, log_dir=str(tmp_path))
    p.set_scenario_key("tiny/0")
    p.initialize(initialization(scenario))
    reports = []
    for it in range(3):
        p.compute_trajectory(planner_input(scenario, it))
        reports.append(p.report())
    files = list(tmp_path.glob("*.jsonl"))
    assert [f.name for f in files] == ["tiny_0.jsonl"]
    lines = [json.loads(x) for x in files[0].read_text().splitlines()]
    assert [r["step"] for r in lines] == [0, 1, 2] and "system_prompt" in lines[0]
    assert len(records_from_reports(reports)) == 3

    class History:
        planner_reports = (*reports, {})

    texts = reasoning_by_step(History())
    assert sorted(texts) == [0, 1, 2]
    panel = reasoning_panel(History(), hold_steps=1)
    assert panel[0] == texts[0] and panel[3] is not None and panel[3].startswith("(0.1 s ago)")
    assert "go left" in texts[0] and "chose llm #1 (1.00 vs PDM 0.50)" in texts[0]
    summary = p.summary()
    assert summary["call_rate"] == 1.0 and summary["queries_per_call"] == 1.0


def test_joint_comparison_rejects_a_crawl(scenario: Scenario) -> None:
    crawl = block('new_args["speed_limit_fraction"] = [0.05]', "crawl")

    def own(args, pi) -> float:  # type: ignore[no-untyped-def]
        return 1.0 if args["speed_limit_fraction"] == (0.05,) else 0.5  # looks perfect alone

    paper = par(ScriptedClient(default=crawl), FakePDM(own), scenario, max_queries=1)
    paper.compute_trajectory(planner_input(scenario, 2))
    assert paper.report()["llm_call"]["chosen_source"] == "llm"
    joint = par(ScriptedClient(default=crawl), FakePDM(own), scenario, max_queries=1,
                comparison="joint")
    joint.compute_trajectory(planner_input(scenario, 2))
    call = joint.report()["llm_call"]
    assert call["chosen_source"] == "pdm"
    c0, c1 = call["candidates"]
    assert c1["own_score"] == 1.0 and c1["score"] < c0["score"] == 1.0
    assert c0["own_score"] == 0.5


def test_canonical_args() -> None:
    a = {"lateral_offsets": (-1.0, 0.0, 1.0), "accel_max": (2.0,)}
    b = {"lateral_offsets": (-1.0, 1.0, 1.0), "accel_max": 2.0}
    assert canonical_args(a) == canonical_args(b)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ UNC


def unc_reply(y: float) -> str:
    return (f"Trajectory: [(10.0, {y / 4}), (20.0, {y / 2}), (30.0, {3 * y / 4}), (40.0, {y})]\n"
            "Reasoning: around the obstacle.")


def test_unc_scores_beside_pdm(scenario: Scenario) -> None:
    pdm = FakePDM(lambda a, pi: 0.5)
    p = LLMAssistUNC(ScriptedClient(default=unc_reply(3.0)), AssistConfig(), pdm)
    p.initialize(initialization(scenario))
    pi = planner_input(scenario, 5)
    traj = p.compute_trajectory(pi)
    call = p.report()["llm_call"]
    assert call["chosen_source"] == "llm" and pdm.calls["score_trajectory"] == 1
    assert call["candidates"][1]["waypoints"][3] == [40.0, 3.0]
    # The fitted trajectory passes through the waypoints at t = 2 s (index 20) and t = 8 s.
    assert traj.states[20, :2] - pi.ego_state[:2] == pytest.approx([10.0, 0.75], abs=1e-9)
    assert traj.states[80, :2] - pi.ego_state[:2] == pytest.approx([40.0, 3.0], abs=1e-9)
    assert len(traj.time_us) == 81


def test_unc_worse_trajectory_rejected(scenario: Scenario) -> None:
    pdm = FakePDM(lambda a, pi: 0.5)
    p = LLMAssistUNC(ScriptedClient(default=unc_reply(0.0)), AssistConfig(max_queries=2), pdm)
    p.initialize(initialization(scenario))
    pi = planner_input(scenario, 5)
    traj = p.compute_trajectory(pi)
    assert np.array_equal(traj.states, pdm.plan(pi).trajectory.states)
    assert p.report()["llm_call"]["num_queries"] == 2


def test_unc_implausible_is_failed(scenario: Scenario) -> None:
    reply = "Trajectory: [(70.0, 0.0), (75.0, 0.0), (76.0, 0.0), (77.0, 0.0)]"  # 35 m/s burst
    p = LLMAssistUNC(ScriptedClient(default=reply), AssistConfig(max_queries=1),
                     FakePDM(lambda a, pi: 0.5))
    p.initialize(initialization(scenario))
    p.compute_trajectory(planner_input(scenario, 5))
    cand = p.report()["llm_call"]["candidates"][1]
    assert cand["error"].startswith("implausible trajectory")


# ------------------------------------------------------------------------------- LLM-only


def test_llm_only_every_step_and_fallback(scenario: Scenario) -> None:
    client = ScriptedClient.cycling([unc_reply(0.0), "no idea"])
    p = LLMOnlyPlanner(client)
    p.initialize(initialization(scenario))
    pi = planner_input(scenario, 3)
    t1 = p.compute_trajectory(pi)
    assert p.report()["chosen_source"] == "llm"
    assert t1.states[80, 0] - pi.ego_state[0] == pytest.approx(40.0)
    t2 = p.compute_trajectory(planner_input(scenario, 4))
    assert p.report()["chosen_source"] == "fallback"
    ego = planner_input(scenario, 4).ego_state
    assert t2.states[80, 0] - ego[0] == pytest.approx(8.0 * ego[3])
    assert len(client.requests) == 2
    assert "predicted_score" not in client.requests[0].last_user_message


# ---------------------------------------------------------------------------- search-assist


def test_search_assist_random_is_seeded(scenario: Scenario) -> None:
    def run(seed: int) -> list[dict]:
        seen: list[dict] = []

        def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
            seen.append(dict(args))
            return 0.5

        p = SearchAssistPlanner(AssistConfig(seed=seed), FakePDM(fn))
        p.initialize(initialization(scenario))
        p.compute_trajectory(planner_input(scenario, 2))
        return seen

    a, b, c = run(1), run(1), run(2)
    assert a == b and a != c
    assert len(a) == 1 + 4  # PDM's own plan + 4 searched sets
    from llm_assist.planners.assist.params import PAR_SPECS

    for args in a[1:]:
        for k, v in args.items():
            vals = v if isinstance(v, tuple) else (v,)
            if PAR_SPECS[k].kind != "flag":
                assert all(PAR_SPECS[k].in_range(x) for x in vals), (k, v)


def test_search_assist_schedule_and_stop(scenario: Scenario) -> None:
    def fn(args, pi) -> float:  # type: ignore[no-untyped-def]
        return 0.9 if 2.0 in args["lateral_offsets"] else 0.5

    pdm = FakePDM(fn)
    p = SearchAssistPlanner(AssistConfig(search="schedule"), pdm)
    p.initialize(initialization(scenario))
    p.compute_trajectory(planner_input(scenario, 2))
    call = p.report()["llm_call"]
    assert call["chosen"] == 2 and call["stop_reason"] == "cleared"
    assert call["candidates"][2]["source"] == "search" and call["queries"] == []
    assert p.summary()["queries_per_call"] == 2.0
