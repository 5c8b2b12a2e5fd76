"""The candidate menu, closed-loop labels and the dataset files (real simulations, no mocks)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from llm_assist.distill.dataset import (
    DatasetError,
    build_dataset,
    label_jobs,
    load_rows,
    load_scenarios,
    scenarios_path,
    to_openai,
)
from llm_assist.distill.label import LabelJob, label_scenario
from llm_assist.distill.menu import MENU, menu_item, reason_for, reply_for
from llm_assist.planners.assist.reply_par import parse_par_reply

SCENE = (
    "Ego: 9.8 m/s, limit 16 m/s, +0.3 m from lane centre. Offsets: + = left.\n"
    "- ego lane: centre -0.3 m; BLOCKED by cone 20 m ahead, 0.5x0.5 m, stopped, free width 2.3 m.\n"
    "- left lane: centre +3.1 m; free.\n"
    "- right lane: none.\n"
)


def test_every_menu_reply_parses_to_its_values_within_the_grammar_bounds() -> None:
    assert MENU[0].name == "keep" and not MENU[0].values  # ties go to PDM's own parameters
    for item in MENU:
        reply = reply_for(item, SCENE)
        parsed = parse_par_reply(reply)
        assert parsed.ok, reply
        assert dict(parsed.values) == dict(item.values)
        reason = reply.split("Reasoning: ", 1)[1]
        assert reason.endswith(".") and "." not in reason[:-1] and len(reason) - 1 <= 60


def test_reasons_cite_the_scene_facts() -> None:
    assert reason_for(menu_item("left_lane"), SCENE) == \
        "a cone 20 m ahead blocks the ego lane, the left lane is free"
    assert "right" in reason_for(menu_item("right_lane"), SCENE)
    with pytest.raises(KeyError, match="unknown menu item"):
        menu_item("fly")


def test_labels_come_only_from_training_seeds() -> None:
    with pytest.raises(DatasetError, match="training seeds"):
        label_jobs([("easy", ("hard_cones_intruding_lane",))], seeds=[99, 100])


@pytest.fixture(scope="module")
def cones_label():  # type: ignore[no-untyped-def]
    return label_scenario(LabelJob("easy", "hard_cones_intruding_lane", 0, 0))


def test_closed_loop_label_of_a_blocked_lane_moves_to_the_free_side(cones_label) -> None:  # type: ignore[no-untyped-def]
    by = {c.name: c for c in cones_label.candidates}
    assert [c.name for c in cones_label.candidates] == [m.name for m in MENU]
    # PDM-Closed alone fails here (it stalls or hits the cones); offsets into the free left
    # lane solve it, and the label prefers them over wider sets with the same score.
    assert by["keep"].score < 0.5
    assert cones_label.best == "left_lane" and by["left_lane"].score == 1.0
    assert cones_label.prompts and all(p.user.startswith("Ego:") for p in cones_label.prompts)
    assert "BLOCKED" in cones_label.prompts[0].user


def test_untriggered_scenario_is_labelled_with_one_simulation() -> None:
    label = label_scenario(LabelJob("easy", "hard_lane_end_early_merge", 9, 0))
    assert not label.triggered
    assert [c.name for c in label.candidates] == ["keep"] and label.best == "keep"


def test_dataset_rows_resume_and_openai_format(tmp_path: Path, cones_label, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from llm_assist.distill import dataset as ds

    calls: list[str] = []

    def fake_label(job: LabelJob, **_: object):  # type: ignore[no-untyped-def]
        calls.append(job.key)
        return cones_label  # the real label computed above, reused to keep the test short

    monkeypatch.setattr(ds, "label_scenario", fake_label)
    out = tmp_path / "d.jsonl"
    job = cones_label.job
    counts = build_dataset(out, [job])
    assert counts == {"scenarios": 1, "skipped": 0, "rows": len(cones_label.prompts)}
    assert build_dataset(out, [job])["skipped"] == 1 and calls == [job.key]
    rows = load_rows(out)
    row = rows[0]
    assert row["label"] == "left_lane" and row["provenance"]["seed"] == 0
    assert row["messages"][0]["role"] == "system" and row["messages"][1]["content"].startswith(
        "Ego:")
    assert set(row["candidates"]) == {m.name for m in MENU}
    assert load_scenarios(out)[0]["best"] == "left_lane"
    # A killed build leaves a torn last line: resuming ignores it.
    with scenarios_path(out).open("a") as fh:
        fh.write('{"key": "torn')
    assert len(load_scenarios(out)) == 1
    oa = tmp_path / "openai.jsonl"
    to_openai(rows, oa)
    first = json.loads(oa.read_text().splitlines()[0])
    assert [m["role"] for m in first["messages"]] == ["system", "user", "assistant"]
    assert first["messages"][2]["content"] == row["reply"]


def test_malformed_dataset_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": 1}\n')
    with pytest.raises(DatasetError, match="row 1 needs two messages"):
        load_rows(bad)
    bad.write_text("not json\n")
    with pytest.raises(DatasetError, match="line 1 is not JSON"):
        load_rows(bad)
    with pytest.raises(DatasetError, match="not found"):
        load_rows(tmp_path / "missing.jsonl")


def test_label_rule_prefers_keep_and_earlier_items_on_ties() -> None:
    from llm_assist.distill.label import CandidateResult, choose

    def c(name: str, score: float) -> CandidateResult:
        return CandidateResult(name, score, {}, 1, 0, 0.0)

    keep, nudge, lane = c("keep", 0.90), c("nudge_left", 0.91), c("left_lane", 0.91)
    assert choose([keep, nudge, lane]).name == "nudge_left"  # tie: the earlier item
    assert choose([keep, nudge, lane], min_gain=0.02).name == "keep"  # gain too small
    assert choose([c("keep", 1.0), c("slow", 1.0)]).name == "keep"


def test_used_tie_rule_gives_keep_to_the_tied_change_pdm_drove_most() -> None:
    from llm_assist.distill.label import CandidateResult, choose

    def c(name: str, score: float, llm_steps: int) -> CandidateResult:
        return CandidateResult(name, score, {}, 3, llm_steps, 0.0)

    keep = c("keep", 0.8, 0)
    tied = [keep, c("nudge_left", 0.8, 2), c("slow", 0.8, 9), c("cautious", 0.8, 9),
            c("assertive", 0.5, 30)]  # drove most, but worse than keep: never the label
    assert choose(tied).name == "keep"  # the rule
    assert choose(tied, ties="used").name == "slow"  # most steps; equal counts: earlier item
    unused = [keep, c("nudge_left", 0.8, 0), c("slow", 0.7, 4)]
    assert choose(unused, ties="used").name == "keep"  # no tied change ever drove
    better = [keep, c("left_lane", 0.9, 1), c("slow", 0.8, 9)]
    assert choose(better, ties="used").name == "left_lane"  # a real gain beats the tie rule
    # min_gain: a change that beats keep by less than the margin counts as tied
    small = [keep, c("left_lane", 0.81, 1), c("slow", 0.8, 9)]
    assert choose(small, min_gain=0.02, ties="used").name == "slow"
    with pytest.raises(ValueError, match="unknown tie rule"):
        choose(tied, ties="nearest")


def test_without_ties_drops_only_scenarios_nothing_helped() -> None:
    from llm_assist.distill.dataset import without_ties

    def row(i: int, **scores: float) -> dict[str, object]:
        return {"id": f"r{i}", "candidates": scores}

    rows = [row(0, keep=0.0, left_lane=0.0, slow=0.0),   # every item fails alike: no signal
            row(1, keep=1.0, left_lane=1.0, slow=1.0),   # all fine: keep is as good as any
            row(2, keep=0.0, left_lane=1.0, slow=0.0),   # a real label
            row(3, keep=0.4, left_lane=0.4 + 1e-12),     # a tie within the tolerance
            row(4, keep=0.5)]                             # one candidate: nothing to compare
    assert [r["id"] for r in without_ties(rows)] == ["r1", "r2", "r4"]
