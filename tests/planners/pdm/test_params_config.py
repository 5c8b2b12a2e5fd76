"""PDMParams validation and the PDMClosedConfig presets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from llm_assist.planners.pdm import FAITHFUL, FIXED, PRESETS, PDMClosedConfig, PDMParams, PDMQuirks
from llm_assist.planners.pdm.config import BrakeConfig, SamplingConfig, ScorerConfig
from llm_assist.planners.pdm.idm import IDMPolicySet
from llm_assist.planners.pdm.params import PAPER_PROMPT_DEFAULTS


def test_defaults_are_the_reference_configuration() -> None:
    p = PDMParams()
    assert p.lateral_offsets == (-1.0, 1.0)
    assert p.speed_limit_fraction == (0.2, 0.4, 0.6, 0.8, 1.0)
    assert (p.fallback_target_velocity, p.min_gap_to_lead_agent, p.headway_time) == (15.0, 1.0, 1.5)
    assert (p.accel_max, p.decel_max, p.emergency_brake) == (1.5, 3.0, True)
    assert (p.num_paths, p.num_policies, p.num_proposals) == (3, 5, 15)
    assert PAPER_PROMPT_DEFAULTS.accel_max == 5.0 and not PAPER_PROMPT_DEFAULTS.emergency_brake


def test_ints_and_numpy_values_are_coerced_to_float() -> None:
    p = PDMParams(lateral_offsets=[-1, 2], accel_max=2, decel_max=np.float32(4.0),
                  speed_limit_fraction=np.array([0.5, 1]), emergency_brake=1)
    assert p.lateral_offsets == (-1.0, 2.0) and all(type(v) is float for v in p.lateral_offsets)
    assert type(p.accel_max) is float and p.accel_max == 2.0
    assert p.decel_max == 4.0 and p.speed_limit_fraction == (0.5, 1.0)
    assert p.emergency_brake is True


def test_zero_and_duplicate_offsets_are_dropped() -> None:
    p = PDMParams(lateral_offsets=[-1.0, 0.0, 1.0, -1.0])  # the paper's prompt lists 0
    assert p.lateral_offsets == (-1.0, 1.0) and p.path_offsets == (0.0, -1.0, 1.0)


@pytest.mark.parametrize(("field", "value", "needle"), [
    ("accel_max", float("nan"), "accel_max"),
    ("accel_max", float("inf"), "accel_max"),
    ("accel_max", 0.0, "accel_max"),
    ("decel_max", -3.0, "decel_max"),
    ("headway_time", 99.0, "headway_time"),
    ("speed_limit_fraction", [], "speed_limit_fraction"),
    ("speed_limit_fraction", [0.1] * 11, "speed_limit_fraction"),
    ("speed_limit_fraction", [0.5, "fast"], "speed_limit_fraction"),
    ("lateral_offsets", [9.0], "lateral_offsets"),
    ("lateral_offsets", "left", "lateral_offsets"),
    ("lateral_offsets", [[1.0]], "lateral_offsets"),
    ("min_gap_to_lead_agent", True, "min_gap_to_lead_agent"),
    ("fallback_target_velocity", None, "fallback_target_velocity"),
    ("emergency_brake", 0.5, "emergency_brake"),
    ("emergency_brake", "yes", "emergency_brake"),
])
def test_invalid_values_raise_value_error_naming_the_field(field: str, value: object,
                                                           needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        PDMParams(**{field: value})  # type: ignore[arg-type]


def test_idm_lists_are_zipped_and_must_match_in_length() -> None:
    p = PDMParams(speed_limit_fraction=[0.5, 1.0], headway_time=[1.0, 2.0], accel_max=1.0)
    assert p.num_policies == 2
    pol = IDMPolicySet.from_params(p)
    np.testing.assert_array_equal(pol.headway_time, [1.0, 2.0])
    np.testing.assert_array_equal(pol.accel_max, [1.0, 1.0])  # scalar broadcast
    with pytest.raises(ValueError, match="equal lengths"):
        PDMParams(speed_limit_fraction=[0.5, 1.0], headway_time=[1.0, 2.0, 3.0])
    # A one-element list counts as a scalar.
    assert PDMParams(headway_time=[2.0]).headway_time == 2.0


def test_from_mapping_keeps_missing_keys_and_rejects_unknown_ones() -> None:
    base = PDMParams(accel_max=2.0)
    p = PDMParams.from_mapping({"decel_max": 4}, base=base)
    assert (p.accel_max, p.decel_max) == (2.0, 4.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        PDMParams.from_mapping({"accel": 1.0})
    with pytest.raises(ValueError, match="mapping"):
        PDMParams.from_mapping([("accel_max", 1.0)])
    assert PDMParams.from_mapping(p.to_dict()) == p


def test_params_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PDMParams().accel_max = 3.0  # type: ignore[misc]


def test_presets_and_quirk_flags() -> None:
    assert PRESETS["faithful"] is FAITHFUL and PRESETS["fixed"] is FIXED
    assert all(getattr(FAITHFUL.quirks, f.name) or f.name == "zero_output_velocities"
               for f in dataclasses.fields(PDMQuirks))
    assert not FIXED.quirks.first_step_lead_zero and not FIXED.quirks.lead_buffer_leak
    assert FIXED.quirks.progress_clip_negative  # the 2024 fix stays on
    cfg = FAITHFUL.with_quirks(lead_buffer_leak=False)
    assert not cfg.quirks.lead_buffer_leak and cfg.quirks.first_step_lead_zero
    with pytest.raises(ValueError, match="unknown PDM quirk"):
        FAITHFUL.with_quirks(no_such_flag=True)
    with pytest.raises(ValueError, match="bool"):
        PDMQuirks(lead_buffer_leak=1)  # type: ignore[arg-type]


def test_config_constants_and_validation() -> None:
    cfg = PDMClosedConfig()
    assert cfg.sampling.num_forecast_maps == 41 and cfg.sampling.dt_us == 100_000
    assert cfg.scorer.weights == (5.0, 5.0, 2.0)
    assert cfg.brake.time_to_infraction_threshold_s == 2.0 and cfg.brake.max_ego_speed_mps == 5.0
    assert cfg.tracker.q_lateral == (1.0, 10.0, 0.0) and cfg.idm.acceleration_exponent == 10
    assert math.isclose(cfg.scorer.agent_ahead_tolerance_rad, math.radians(30))
    with pytest.raises(ValueError, match="dt_s"):
        SamplingConfig(dt_s=0.0)
    with pytest.raises(ValueError, match="direction"):
        ScorerConfig(direction_compliance_threshold_m=7.0)
    with pytest.raises(ValueError):
        BrakeConfig(infraction="speeding")  # type: ignore[arg-type]


def test_config_from_mapping() -> None:
    cfg = PDMClosedConfig.from_mapping({"preset": "fixed", "scorer": {"weight_ttc": 4.0},
                                        "params": {"accel_max": 2.0},
                                        "quirks": {"lead_buffer_leak": True}})
    assert cfg.name == "fixed" and cfg.scorer.weight_ttc == 4.0 and cfg.params.accel_max == 2.0
    assert cfg.quirks.lead_buffer_leak and not cfg.quirks.first_step_lead_zero
    with pytest.raises(ValueError, match="unknown PDM config key"):
        PDMClosedConfig.from_mapping({"scorers": {}})
    with pytest.raises(ValueError, match="unknown key"):
        PDMClosedConfig.from_mapping({"scorer": {"weight": 1.0}})
    with pytest.raises(ValueError, match="preset"):
        PDMClosedConfig.from_mapping({"preset": "fast"})
