"""The two-stage controller against nuplan-devkit's own outputs (``controller_step`` and
``controller_sequence``). The README allows 1e-6 / 1e-5; we hold 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.sim.controller import TwoStageController
from tests.sim.fixtures import (
    fixture_names,
    read_json,
    simulation_dir,
    state,
    state_diff,
    trajectory,
)

STEP_TOL = 1e-9
SEQUENCE_TOL = 1e-9


@pytest.mark.parametrize("name", fixture_names("controller_step") or ["<shared data absent>"])
def test_controller_step(name: str) -> None:
    case = read_json(simulation_dir("controller_step") / f"{name}.json")
    inp, exp = case["input"], case["expected"]
    t, states = trajectory(inp["trajectory"])
    ctl = TwoStageController()
    out = ctl.step(inp["current_iteration"]["time_us"], inp["next_iteration"]["time_us"],
                   state(inp["ego_state"]), t, states)
    assert np.max(np.abs(state_diff(out, state(exp["next_ego_state"])))) < STEP_TOL
    cmd, tr = ctl.last_command, exp["tracker"]
    assert cmd is not None
    assert cmd.stopping_branch is tr["stopping_branch"]
    assert abs(cmd.accel_mps2 - tr["accel_cmd"]) < STEP_TOL
    assert abs(cmd.steering_rate_radps - tr["steering_rate_cmd"]) < STEP_TOL
    assert abs(cmd.initial_velocity_mps - tr["initial_velocity"]) < STEP_TOL
    assert abs(cmd.reference_velocity_mps - tr["reference_velocity"]) < STEP_TOL
    np.testing.assert_allclose(cmd.lateral_state, tr["lateral_state"], rtol=0, atol=STEP_TOL)
    np.testing.assert_allclose(cmd.curvature_profile, tr["curvature_profile"], rtol=0, atol=STEP_TOL)


def _planned(kind: dict, i: int, ref_t: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, ...]:
    if kind["kind"] == "remaining_reference":
        idx = np.arange(i, len(ref_t))
    else:
        idx = np.array([i] + [i + k for k in kind["future_offsets"]])
    return ref_t[idx], ref[idx]


@pytest.mark.parametrize("name", fixture_names("controller_sequence") or ["<shared data absent>"])
def test_controller_sequence(name: str) -> None:
    case = read_json(simulation_dir("controller_sequence") / f"{name}.json")
    ref_t, ref = trajectory(case["input"]["reference"])
    expected = np.stack([state(s) for s in case["expected"]["states"]])
    ctl = TwoStageController()
    ego = state(case["input"]["start_state"])
    got = [ego]
    rows = case["expected"]["tracker"]["rows"]
    for i in range(len(expected) - 1):
        t, states = _planned(case["planner"], i, ref_t, ref)
        ego = ctl.step(int(ref_t[i]), int(ref_t[i + 1]), ego, t, states)
        got.append(ego)
        assert ctl.last_command is not None and ctl.last_command.stopping_branch is rows[i][2]
    assert np.max(np.abs(state_diff(np.stack(got), expected))) < SEQUENCE_TOL
