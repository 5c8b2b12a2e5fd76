"""System prompts (sections, names, defaults, ranges, formats), user prompt files, grammars,
the config record and the waypoint-to-trajectory fit."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

from llm_assist.core.indices import EgoIndex
from llm_assist.planners.assist.config import PRESETS, AssistConfig, AssistConfigError
from llm_assist.planners.assist.params import PAPER_DEFAULTS, PAR_KEYS
from llm_assist.planners.assist.prompts import (
    PromptError,
    par_feedback,
    par_system_prompt,
    unc_system_prompt,
)
from llm_assist.planners.assist.reply_grammars import par_paper_grammar, unc_paper_grammar
from llm_assist.planners.assist.reply_par import parse_par_reply
from llm_assist.planners.assist.reply_types import ParReply, UncReply
from llm_assist.planners.assist.reply_unc import parse_unc_reply
from llm_assist.planners.assist.waypoints import (
    FitLimits,
    constant_velocity_trajectory,
    waypoints_to_trajectory,
)
from tests.planners.assist.helpers import PDM_DEFAULT_ARGS

PAR_SECTIONS = ["# Task Overview", "# Parameters that can be changed", "# Simulation Environment",
                "# Inputs", "# Task Requirements", "# Tips for Good Proposal"]
UNC_SECTIONS = ["# Task Overview", "# Simulation Environment", "# Inputs", "# Task Requirements",
                "# Objective"]


def _in_order(text: str, parts: list[str]) -> bool:
    pos = [text.find(p) for p in parts]
    return all(p >= 0 for p in pos) and pos == sorted(pos)


def test_par_prompt_follows_the_listing() -> None:
    text = par_system_prompt(PAPER_DEFAULTS).text
    assert _in_order(text, PAR_SECTIONS)
    assert "$" not in text  # every placeholder filled
    for key in PAR_KEYS:
        assert f"{key}:" in text and f'"{key}":' in text
    # The paper's defaults, in its dictionary layout.
    for line in ('"lateral_offsets": [-1.0, 0.0, 1.0],', '"fallback_target_velocity": 15.0,',
                 '"speed_limit_fraction": [0.2, 0.4, 0.6, 0.8, 1.0],',
                 '"min_gap_to_lead_agent": 1.0,', '"headway_time": 1.5,', '"accel_max": 5.0,',
                 '"decel_max": 3.0,', '"emergency_brake": 0.0,'):
        assert line in text
    assert "The default value is 15.0" in text and "The default value is 5.0" in text
    assert "between 0 and 1" in text and "Allowed values: above 0.0 up to 1.0." in text
    # Output formats of the listing.
    assert 'new_args["lateral_offsets"] = [2.5]' in text
    assert 'new_args["speed_limit_fraction"] = np.array([0.1, 0.2])' in text
    assert 'Format: "Reasoning: [Your reasoning]"' in text
    assert "Try to stay at least six meters" in text
    assert "Positive values move the ego car to the left" in text


def test_par_prompt_shows_the_applied_defaults() -> None:
    text = par_system_prompt(PDM_DEFAULT_ARGS).text
    assert '"accel_max": 1.5,' in text and '"emergency_brake": 1.0,' in text
    no_brake = par_system_prompt(PDM_DEFAULT_ARGS, include_brake=False).text
    assert "emergency_brake:" not in no_brake and '"emergency_brake"' not in no_brake


def test_unc_prompt_follows_the_listing() -> None:
    text = unc_system_prompt().text
    assert _in_order(text, UNC_SECTIONS) and "$" not in text
    assert "4 waypoints, 2 seconds apart (t + 2, t + 4, t + 6, t + 8)" in text
    assert ('Format: "Trajectory: [(x_2sec, y_2sec), (x_4sec, y_4sec), (x_6sec, y_6sec), '
            '(x_8sec, y_8sec)]"') in text
    assert "Trajectory: [(2.13, -1.83), (4.26, -3.66), (6.39, -5.49), (8.52, -7.32)]" in text
    # The listing's own example output parses.
    example = text[text.index("Example Output:") + len("Example Output:"):]
    assert isinstance(parse_unc_reply(example), UncReply)


def test_frame_note() -> None:
    assert "faces the positive x-axis" in unc_system_prompt(frame="ego_aligned").text
    assert "faces the positive x-axis" not in unc_system_prompt().text


def test_user_prompt_files(tmp_path: Path) -> None:
    f = tmp_path / "mine.txt"
    f.write_text("Be careful.\n$defaults_block\nCost: $5 (literal dollar kept)")
    p = par_system_prompt(PDM_DEFAULT_ARGS, template=str(f))
    assert p.source == str(f) and '"accel_max": 1.5,' in p.text and "$5" in p.text
    with pytest.raises(PromptError, match="not found"):
        par_system_prompt(PDM_DEFAULT_ARGS, template=str(tmp_path / "missing.txt"))
    (tmp_path / "empty.txt").write_text("  \n")
    with pytest.raises(PromptError, match="empty"):
        unc_system_prompt(template=str(tmp_path / "empty.txt"))


def test_feedback_text() -> None:
    assert "could not be used: bad" in par_feedback(2, "bad", score=None, default_score=0.5,
                                                    threshold=0.8)
    ok = par_feedback(1, "scored", score=0.61, default_score=0.5, threshold=0.8, table="- t")
    assert "0.61" in ok and "0.50" in ok and "0.80" in ok and "- t" in ok


# ----------------------------------------------------------------------------- grammars


def test_grammar_examples_parse() -> None:
    # Strings of the shape each grammar produces go through the validators.
    par = ('```python\nnew_args["lateral_offsets"] = [2.5, -1.0]\n'
           'new_args["speed_limit_fraction"] = [0.05, 1.0]\nnew_args["accel_max"] = 2.0\n'
           'new_args["emergency_brake"] = 1.0\n```\nReasoning: pass the cones')
    res = parse_par_reply(par)
    assert isinstance(res, ParReply) and res.values["emergency_brake"] is True
    unc = "Trajectory: [(10.0, 0.5), (20.0, 1.0), (30.0, 1.5), (-60.0, 2.0)]\nReasoning: ok"
    assert parse_unc_reply(unc).ok is False  # a 90 m jump back in 2 s (45 m/s) is rejected
    g = par_paper_grammar()
    assert g.kind == "gbnf" and "root ::=" in g.spec and g.max_output_bytes
    assert len(par) < g.max_output_bytes  # the bound covers a typical reply
    g_nb = par_paper_grammar(include_brake=False)
    assert "emergency_brake" not in g_nb.spec
    u = unc_paper_grammar()
    assert u.spec.count(" wp") == 4 and u.max_output_bytes is not None
    for grammar in (g, g_nb, u):  # the forced prefix stops before the rationale's space
        assert 'Reasoning:" reason' in grammar.spec, grammar.spec


@pytest.mark.skipif(importlib.util.find_spec("llama_cpp") is None, reason="llama_cpp missing")
def test_grammars_compile_in_llama_cpp() -> None:
    import llama_cpp

    for g in (par_paper_grammar(), par_paper_grammar(include_brake=False), unc_paper_grammar()):
        llama_cpp.LlamaGrammar.from_string(g.spec, verbose=False)


# ------------------------------------------------------------------------------- config


def test_presets_and_overrides() -> None:
    assert set(PRESETS) == {"paper", "embedded", "improved"}
    paper = AssistConfig.preset("paper")
    assert paper.max_queries == 4 and paper.temperature == 1.0 and paper.llm_controls_brake
    assert paper.trigger.stuck_speed_mps is None and not paper.trigger.on_emergency_brake
    emb = AssistConfig.preset("embedded")
    assert emb.scene_format == "compact" and emb.max_queries == 1
    assert emb.persist == "until_clear" and emb.trigger.blocked_within_m is not None
    assert paper.persist == "step" and paper.scene_format == "paper"
    assert paper.trigger.blocked_within_m is None and paper.trigger.progress_ratio_below is None
    imp = AssistConfig.preset("improved", max_queries=2)
    assert imp.trigger.stuck_speed_mps == 0.3 and imp.max_queries == 2
    c = AssistConfig.from_dict({"preset": "paper", "temperature": 1.4,
                                "scene": {"frame": "ego_aligned", "time_offsets_s": [2, 1, 0]},
                                "trigger": {"total_below": 0.9}})
    assert c.temperature == 1.4 and c.scene.frame == "ego_aligned"
    assert c.scene.time_offsets_s == (2, 1, 0) and c.trigger.total_below == 0.9
    assert AssistConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("bad", [
    {"max_queries": 0}, {"temperature": -1.0}, {"temperature": float("nan")}, {"top_p": 0.0},
    {"grammar": "json"}, {"base_args": "mine"}, {"nope": 1}, {"trigger": {"nope": 1}},
    {"trigger": {"total_below": 2.0}}, {"scene": {"frame": "polar"}}, {"search": "grid"},
    {"persist": "forever"}, {"persist_steps": 0}, {"scene_format": "json"},
    {"breaker_failures": -1}, {"trigger": {"blocked_within_m": -3.0}},
])
def test_invalid_config_rejected(bad: dict) -> None:
    with pytest.raises(AssistConfigError):
        AssistConfig.from_dict(bad)
    with pytest.raises(AssistConfigError):
        AssistConfig.preset("nonexistent")


# ------------------------------------------------------------------------------ fitting


def _ego(v: float = 10.0, heading: float = 0.0) -> np.ndarray:
    e = np.zeros(len(EgoIndex))
    e[EgoIndex.X], e[EgoIndex.Y], e[EgoIndex.HEADING] = 5.0, -2.0, heading
    e[EgoIndex.VELOCITY_X] = v
    return e


def test_fit_straight_constant_speed() -> None:
    ego = _ego(10.0, heading=math.pi / 4)
    d = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    wps = ego[:2] + np.outer([20.0, 40.0, 60.0, 80.0], d)
    traj = waypoints_to_trajectory(ego, 1_000_000, wps)
    assert not isinstance(traj, str)
    assert len(traj.time_us) == 81 and traj.time_us[0] == 1_000_000
    assert traj.duration_s == pytest.approx(8.0)
    assert traj.states[:, EgoIndex.VELOCITY_X] == pytest.approx(np.full(81, 10.0))
    assert traj.states[:, EgoIndex.HEADING] == pytest.approx(np.full(81, math.pi / 4))
    assert traj.states[40, :2] == pytest.approx(wps[1])
    assert traj.problems(1_000_000) == []


def test_fit_rejects_implausible() -> None:
    ego = _ego(10.0)
    sharp = ego[:2] + np.array([[20.0, 0.0], [20.0, 20.0], [0.0, 20.0], [0.0, 40.0]])
    out = waypoints_to_trajectory(ego, 0, sharp)
    assert isinstance(out, str) and out.startswith("implausible trajectory")
    fast = ego[:2] + np.array([[20.0, 0.0], [200.0, 0.0], [220.0, 0.0], [240.0, 0.0]])
    assert "speed" in waypoints_to_trajectory(ego, 0, fast)  # type: ignore[operator]
    lenient = FitLimits(max_speed_mps=200, max_accel_mps2=100, max_lateral_accel_mps2=100,
                        max_curvature_1pm=10)
    assert not isinstance(waypoints_to_trajectory(ego, 0, fast, limits=lenient), str)
    assert isinstance(waypoints_to_trajectory(ego, 0, sharp[:2]), str)  # covers only 4 s


def test_fit_stopping_holds_heading() -> None:
    ego = _ego(2.0, heading=0.3)
    stop = ego[:2] + np.array([[2.0, 0.0]] * 4) @ np.array([[math.cos(0.3), math.sin(0.3)],
                                                            [0.0, 0.0]])
    traj = waypoints_to_trajectory(ego, 0, stop)
    assert not isinstance(traj, str)
    assert np.all(np.abs(traj.states[:, EgoIndex.HEADING] - 0.3) < 1e-6)


def test_constant_velocity_fallback() -> None:
    t = constant_velocity_trajectory(_ego(4.0), 5)
    assert t.states[-1, 0] == pytest.approx(5.0 + 32.0) and t.problems(5) == []


def test_no_placeholder_left_in_builtin_prompts() -> None:
    for text in (par_system_prompt(PDM_DEFAULT_ARGS).text, unc_system_prompt().text):
        assert not re.search(r"\$[a-z_]+", text)
