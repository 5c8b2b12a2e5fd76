"""Mirror augmentation: the left/right image of a compact scene and of its label."""

from __future__ import annotations

from pathlib import Path

from llm_assist.core.jsonio import write_jsonl
from llm_assist.distill.finetune import training_rows
from llm_assist.distill.menu import MENU, menu_item, reply_for
from llm_assist.distill.mirror import (
    MIRROR_SUFFIX,
    mirror_item,
    mirror_prompt,
    mirror_row,
    mirrored_rows,
)
from llm_assist.distill.train import TrainConfig
from llm_assist.planners.assist.compact import (
    CompactScene,
    LaneFact,
    ObjectFact,
    format_compact,
)


def _scene(sign: float, turn: str = "left turn in 30 m") -> CompactScene:
    """A blocked ego lane with a free neighbour on the ``sign`` side (+1 left), built as facts
    so the mirror can be checked against the formatter's own text of the mirrored facts."""
    cone = ObjectFact("cone", 16.0, sign * 0.4, 0.5, 0.5, 0.0)
    car = ObjectFact("vehicle", 46.0, sign * 9.9, 4.8, 2.0, 13.0)
    ped = ObjectFact("pedestrian", 12.0, sign * -4.2, 0.6, 0.6, 1.0, token="p")
    ego = LaneFact("ego lane", True, sign * 0.6, True, blocker=cone, free_width_m=2.2,
                   nearest=cone)
    free = LaneFact("left lane" if sign > 0 else "right lane", True, sign * 3.1, True)
    none = LaneFact("right lane" if sign > 0 else "left lane", False)
    lanes = (ego, free, none) if sign > 0 else (ego, none, free)
    return CompactScene(10.3, 16.0, -sign * 0.6, lanes, turn, light=("red", 40.0),
                        agents=(car,), pdm="PDM: 15 plans, best score 0.3; 15 collide.",
                        roadside=ped)


def test_the_mirror_of_a_scene_text_is_the_text_of_the_mirrored_scene() -> None:
    left = format_compact(_scene(+1.0))
    right = format_compact(_scene(-1.0, "right turn in 30 m"))
    assert mirror_prompt(left) == right
    assert mirror_prompt(right) == left
    assert "- left lane: centre +3.1 m; free." in left
    assert "- left lane: none." in right


def test_lines_without_a_mirror_leave_the_row_unmirrored() -> None:
    text = format_compact(_scene(+1.0))
    assert mirror_prompt(text.replace("left turn", "u-turn")) is None
    assert mirror_prompt(text + "\nSomething new: 3 m") is None
    assert mirror_prompt("\n".join(line for line in text.split("\n")
                                   if not line.startswith("- right lane"))) is None


def test_menu_items_mirror_to_the_negated_offsets() -> None:
    pairs = {m.name: mirror_item(m).name for m in MENU}
    assert pairs["left_lane"] == "right_lane" and pairs["nudge_right"] == "nudge_left"
    assert pairs["both_sides"] == "both_sides" and pairs["slow"] == "slow"
    assert all(pairs[pairs[name]] == name for name in pairs)  # an involution


def test_a_row_mirrors_prompt_label_reply_and_candidates() -> None:
    prompt = format_compact(_scene(+1.0))
    row = {"id": "easy/hard_cones_intruding_lane/1/0/nonreactive#0",
           "messages": [{"role": "system", "content": "S"}, {"role": "user", "content": prompt}],
           "reply": reply_for(menu_item("left_lane"), prompt), "label": "left_lane",
           "candidates": {"keep": 0.0, "left_lane": 1.0, "right_lane": 0.2},
           "provenance": {"seed": 1}}
    m = mirror_row(row)
    assert m is not None
    assert m["id"] == row["id"] + MIRROR_SUFFIX and m["id"].split("#")[0] == row["id"].split("#")[0]
    assert m["label"] == "right_lane"
    assert m["reply"] == reply_for(menu_item("right_lane"), m["messages"][1]["content"])
    assert "right lane is free" in m["reply"]
    assert m["candidates"] == {"keep": 0.0, "right_lane": 1.0, "left_lane": 0.2}
    assert m["messages"][0] == row["messages"][0]
    assert m["provenance"] == {"seed": 1, "mirrored": True}
    assert row["label"] == "left_lane"  # the original is not touched
    assert mirrored_rows([row, {**row, "label": "no_such_item"}]) == [m]


def test_finetune_adds_mirrors_of_training_rows_only(tmp_path: Path) -> None:
    prompt = format_compact(_scene(+1.0))
    rows = [{"id": f"easy/hard_cones_intruding_lane/{seed}/0/nonreactive#0",
             "messages": [{"role": "system", "content": "S"},
                          {"role": "user", "content": prompt}],
             "reply": reply_for(menu_item("left_lane"), prompt), "label": "left_lane",
             "candidates": {"keep": 0.0, "left_lane": 1.0}, "provenance": {"seed": seed}}
            for seed in range(20)]
    data = write_jsonl(tmp_path / "d.jsonl", rows)
    plain = training_rows(data, TrainConfig(val_fraction=0.3), log=lambda _: None)
    used, train, val = training_rows(data, TrainConfig(val_fraction=0.3, mirror=True),
                                     log=lambda _: None)
    assert used == plain[0] and val == plain[2] and 0 < len(val) < len(rows)
    assert train[:len(plain[1])] == plain[1]
    mirrors = train[len(plain[1]):]
    assert [m["id"] for m in mirrors] == [r["id"] + MIRROR_SUFFIX for r in plain[1]]
    assert {m["label"] for m in mirrors} == {"right_lane"}
    assert not any(r["id"].endswith(MIRROR_SUFFIX) for r in val)
