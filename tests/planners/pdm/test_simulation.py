"""Batch LQR tracker and kinematic bicycle (spec §5, test vectors §12)."""

from __future__ import annotations

import numpy as np
import pytest

from llm_assist.core.geometry import wrap_angle
from llm_assist.core.indices import EgoIndex
from llm_assist.planners.pdm.config import BicycleConfig, TrackerConfig
from llm_assist.planners.pdm.simulation import (
    fit_curvature_profile,
    fit_velocity_profile,
    lateral_lqr,
    longitudinal_lqr,
    propagate_bicycle,
    simulate_proposals,
)

DT = 0.1
L = 3.089


def _dense_fit(poses: np.ndarray, reference_band: bool) -> tuple[np.ndarray, np.ndarray]:
    """The reference's dense least squares (pinv of the normal matrices), written out."""
    b, k, _ = poses.shape
    m = k - 1
    d = np.diff(poses, axis=1)
    y = d[..., :2].reshape(b, -1)
    h = poses[:, :-1, 2]
    col = np.zeros(y.shape)
    col[:, 0::2], col[:, 1::2] = np.cos(h), np.sin(h)
    a = np.repeat(col[..., None] * DT**2, m, axis=2)
    a[..., 0] = col * DT
    a[:, np.repeat(np.triu(np.ones((m, m), bool), k=1), 2, axis=0)] = 0.0
    band = np.zeros((m - 2, m - 1))
    band[:, 1:] = np.eye(m - 2)
    if reference_band:
        band[:, :-1] = -np.eye(m - 2)
    else:
        band[:, :-1] -= np.eye(m - 2)
    r = np.hstack([np.zeros((m - 2, 1)), band])
    at = a.transpose(0, 2, 1)
    z = np.einsum("bij,bj->bi", np.linalg.pinv(at @ a + 1e-4 * r.T @ r) @ at, y)
    v = z[:, :1] + np.pad(np.cumsum(z[:, 1:] * DT, -1), [(0, 0), (1, 0)])
    a2 = np.repeat(np.tri(m)[None], b, 0)
    a2[:, :, 0] = v * DT
    a2[:, 1:, 1:] *= (v * DT**2)[:, None, 1:].transpose(0, 2, 1)
    q = 1e-2 * np.eye(m)
    q[0, 0] = 1e-10
    a2t = a2.transpose(0, 2, 1)
    w = np.einsum("bij,bj->bi", np.linalg.pinv(a2t @ a2 + q) @ a2t, wrap_angle(d[..., 2]))
    kappa = w[:, :1] + np.pad(np.cumsum(w[:, 1:] * DT, -1), [(0, 0), (1, 0)])
    return v, kappa


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = np.cumsum(rng.normal(0, 0.02, (n, 41)), 1)
    step = rng.uniform(0.0, 1.5, (n, 41))
    xy = np.stack([np.cumsum(np.cos(th) * step, 1), np.cumsum(np.sin(th) * step, 1)], -1)
    return np.concatenate([xy + rng.normal(0, 0.01, xy.shape), th[..., None]], -1)


def test_longitudinal_gain() -> None:
    """§12: H dt = 1, q = 10, r = 1 -> u = -0.9090909 (v - v_ref)."""
    u = longitudinal_lqr(np.array([3.0]), np.array([1.0]), TrackerConfig(), DT)
    assert u[0] / 2.0 == pytest.approx(-0.9090909, abs=1e-7)


def test_profile_fit_recovers_a_constant_arc() -> None:
    """§12: a 5 m/s, kappa = 0.01 arc sampled at 0.1 s gives v = 4.99998, kappa = 0.0100000."""
    t = np.arange(41) * DT
    ang = 5.0 * t * 0.01
    arc = np.stack([np.sin(ang) / 0.01, (1 - np.cos(ang)) / 0.01, ang], -1)[None]
    v = fit_velocity_profile(arc, DT, 1e-4)
    k = fit_curvature_profile(np.diff(arc[..., 2], axis=-1), v, DT, 1e-2, 1e-10)
    np.testing.assert_allclose(v, 4.99998, atol=1e-5)
    np.testing.assert_allclose(k, 0.0100000, atol=1e-6)


@pytest.mark.parametrize("reference_band", [True, False])
def test_fast_fits_equal_the_dense_least_squares(reference_band: bool) -> None:
    poses = _random_poses(12)
    v_ref, k_ref = _dense_fit(poses, reference_band)
    v = fit_velocity_profile(poses, DT, 1e-4, reference_band=reference_band)
    k = fit_curvature_profile(wrap_angle(np.diff(poses[..., 2], axis=-1)), v, DT, 1e-2, 1e-10)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)
    np.testing.assert_allclose(k, k_ref, atol=1e-9)


def test_reference_jerk_band_changes_the_fit() -> None:
    poses = _random_poses(4, seed=3)
    a = fit_velocity_profile(poses, DT, 1e-4, reference_band=True)
    b = fit_velocity_profile(poses, DT, 1e-4, reference_band=False)
    assert np.abs(a - b).max() > 1e-3


def _reference_simulation(ref: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The step-by-step loop of spec §5.3-§5.4 with the explicit 10-step lateral composition."""
    tr, bc = TrackerConfig(), BicycleConfig()
    v_prof = fit_velocity_profile(ref, DT, tr.jerk_penalty)
    k_prof = fit_curvature_profile(wrap_angle(np.diff(ref[..., 2], axis=-1)), v_prof, DT,
                                   tr.curvature_rate_penalty, tr.initial_curvature_penalty)
    b, k1, _ = ref.shape
    m = k1 - 1
    out = np.zeros((b, k1, 11))
    out[:, 0] = x0
    for k in range(m):
        cur, r = out[:, k], ref[:, k]
        ex, ey = cur[:, 0] - r[:, 0], cur[:, 1] - r[:, 1]
        lat = np.stack([-ex * np.sin(r[:, 2]) + ey * np.cos(r[:, 2]),
                        wrap_angle(cur[:, 2] - r[:, 2]), cur[:, EgoIndex.STEERING_ANGLE]], -1)
        v = cur[:, EgoIndex.VELOCITY_X]
        k_ref = min(k + 10, m - 1)
        v_ref = v_prof[:, k_ref]
        curv = np.concatenate([k_prof[:, k:k_ref],
                               np.repeat(k_prof[:, k_ref, None], 10 - (k_ref - k), 1)], 1)
        accel = longitudinal_lqr(v, v_ref, tr, DT)
        vel = v[:, None] + np.cumsum(np.concatenate([np.zeros((b, 1)),
                                                     np.repeat(accel[:, None] * DT, 9, 1)], 1), 1)
        steer = lateral_lqr(lat, vel, curv, tr, DT, L)
        stop = (v_ref <= 0.2) & (v <= 0.2)
        accel = np.where(stop, -0.5 * (v - v_ref), accel)
        steer = np.where(stop, 0.0, steer)
        out[:, k + 1] = propagate_bicycle(cur, accel, steer, DT, L, bc)
    return out


def test_vectorised_simulation_equals_the_reference_loop() -> None:
    rng = np.random.default_rng(1)
    ref = _random_poses(10, seed=5)
    ref[:3, :, :2] = ref[:3, :1, :2]  # some proposals stand still (stopping controller)
    x0 = np.zeros(11)
    x0[:3] = ref[0, 0] + [0.3, -0.2, 0.02]
    x0[EgoIndex.VELOCITY_X] = 4.0
    x0[EgoIndex.ACCELERATION_X] = 0.5
    x0[EgoIndex.STEERING_ANGLE] = 0.01
    x0[EgoIndex.ANGULAR_VELOCITY] = rng.normal() * 0.01
    got = simulate_proposals(ref, x0, DT, L, TrackerConfig(), BicycleConfig())
    want = _reference_simulation(ref, x0)
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_array_equal(got[:, 0], np.broadcast_to(x0, (10, 11)))


def test_bicycle_model_lags_and_integrates() -> None:
    s = np.zeros((1, 11))
    s[0, EgoIndex.VELOCITY_X] = 10.0
    out = propagate_bicycle(s, np.array([3.0]), np.array([0.0]), DT, L, BicycleConfig())
    assert out[0, EgoIndex.ACCELERATION_X] == pytest.approx(1.0)  # dt / (dt + 0.2) = 1/3
    assert out[0, EgoIndex.X] == pytest.approx(1.0) and out[0, EgoIndex.VELOCITY_X] == 10.1
    out = propagate_bicycle(s, np.array([0.0]), np.array([1.0]), DT, L, BicycleConfig())
    assert out[0, EgoIndex.STEERING_RATE] == pytest.approx(2.0 / 3.0)  # dt / (dt + 0.05)
    assert out[0, EgoIndex.HEADING] == 0.0  # heading uses the old steering angle
    assert out[0, EgoIndex.ACCELERATION_Y] == 0.0 and out[0, EgoIndex.VELOCITY_Y] == 0.0
