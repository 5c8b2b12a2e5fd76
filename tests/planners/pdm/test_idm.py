"""The batch IDM step (spec §4.1, test vectors §12)."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.planners.pdm.idm import IDMPolicySet, idm_step, idm_step_scalar


def _step(v: np.ndarray, lead_x: float = 0.0, lead_v: float = 0.0, x: float = 10.0, v0: float = 10.0,
          **kw: bool) -> tuple[np.ndarray, np.ndarray]:
    n = len(v)
    one = np.ones(n)
    return idm_step(np.full(n, x), v, np.full(n, lead_x), np.full(n, lead_v), np.zeros(n),
                    v0 * one, 1.0 * one, 1.5 * one, 1.5 * one, 3.0 * one, 0.1, **kw)


def test_first_step_with_the_zero_lead_vector_brakes_at_decel_max() -> None:
    """§12: lead at 0, x = 10, s0 = 1, T = 1.5, a = 1.5, b = 3, v0 = 10."""
    v = np.array([0.0, 0.05, 1.0, 5.0, 10.0])
    x_new, v_new = _step(v)
    accel = (v_new - v) / 0.1
    np.testing.assert_allclose(accel, [0.0, -0.2353, -3.0, -3.0, -3.0], atol=5e-5)
    np.testing.assert_allclose(x_new, 10.0 + 0.1 * v)  # progress uses the old speed


def test_desired_gap_is_not_clamped_by_default() -> None:
    """§12: v = 10, v_l = 30 gives s* = -31.14 and (s*/20)^2 = 2.424 -> clipped to -b."""
    s_star = 1.0 + 10.0 * 1.5 + 10.0 * (10.0 - 30.0) / (2.0 * np.sqrt(1.5 * 3.0))
    assert s_star == pytest.approx(-31.14, abs=5e-3)
    assert (s_star / 20.0) ** 2 == pytest.approx(2.424, abs=1e-3)
    v = np.array([10.0])
    _, v_new = _step(v, lead_x=10.0 + 20.0, lead_v=30.0, v0=10.0)  # gap 20 m, at target speed
    assert (v_new[0] - 10.0) / 0.1 == pytest.approx(-3.0)  # 1.5 (1 - 1 - 2.424) clipped to -b
    _, v_fixed = _step(v, lead_x=10.0 + 20.0, lead_v=30.0, v0=10.0, clamp_desired_gap=True)
    assert v_fixed[0] == pytest.approx(10.0)  # with s* >= 0 the fast lead no longer brakes


def test_velocity_clamp_prevents_reversing() -> None:
    v = np.array([0.2])  # faster than a 0.1 m/s target: the free-road term brakes at -b
    _, v_new = _step(v, lead_x=1e9, v0=0.1)
    assert v_new[0] == pytest.approx(-0.1)  # quirk 7: small reversals
    _, v_clamped = _step(v, lead_x=1e9, v0=0.1, clamp_velocity=True)
    assert v_clamped[0] == 0.0


def test_free_road_reaches_target_and_zero_target_holds_still() -> None:
    v = np.array([0.0])
    x = np.array([0.0])
    one = np.ones(1)
    for _ in range(600):
        x, v = idm_step(x, v, np.array([1e9]), np.zeros(1), np.zeros(1), 8.0 * one, one, 1.5 * one,
                        1.5 * one, 3.0 * one, 0.1)
    assert v[0] == pytest.approx(8.0, abs=0.3)
    _, v_still = idm_step(np.zeros(1), np.zeros(1), np.array([1e9]), np.zeros(1), np.zeros(1),
                          np.zeros(1), one, one, one, one, 0.1)
    assert abs(v_still[0]) < 1e-12 and np.isfinite(v_still[0])


def test_scalar_step_equals_vector_step() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, v, lx, lv, lr, v0 = rng.uniform([0, -1, 0, -5, 0, 0], [50, 20, 100, 20, 3, 20])
        s0, t, a, b = rng.uniform([0.5, 0.0, 0.5, 1.0], [3, 3, 3, 6])
        for kw in ({}, {"clamp_desired_gap": True, "clamp_velocity": True}):
            xv, vv = idm_step(*(np.array([q]) for q in (x, v, lx, lv, lr, v0, s0, t, a, b)), 0.1,
                              **kw)
            xs, vs = idm_step_scalar(x, v, lx, lv, lr, v0, s0, t, a, b, 0.1, **kw)
            assert xs == pytest.approx(xv[0], rel=1e-12) and vs == pytest.approx(vv[0], rel=1e-9)


def test_policy_set_targets_and_validation() -> None:
    pol = IDMPolicySet(np.full(5, 15.0), np.array([0.2, 0.4, 0.6, 0.8, 1.0]), np.ones(5),
                       np.full(5, 1.5), np.full(5, 1.5), np.full(5, 3.0))
    np.testing.assert_allclose(pol.target_velocities(None), [3, 6, 9, 12, 15])  # fallback
    np.testing.assert_allclose(pol.target_velocities(10.0), [2, 4, 6, 8, 10])
    with pytest.raises(ValueError, match="expected 5 values"):
        IDMPolicySet(np.ones(5), np.ones(4), np.ones(5), np.ones(5), np.ones(5), np.ones(5))
    with pytest.raises(ValueError, match="finite"):
        IDMPolicySet(*(np.array([np.nan]),) * 6)
