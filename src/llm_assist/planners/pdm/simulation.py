"""Simulation of the proposals (reference ``simulation/pdm_simulator.py``): batch LQR tracker + kinematic bicycle model.

nuPlan's two-stage controller, vectorised over all proposals: every proposal starts from the
actual ego state and tracks its reference poses for 40 steps. The maths equals the reference's
dense formulation; three reformulations remove its cost without changing the solutions:

* velocity fit: the normal matrix does not depend on the poses (``cos^2 + sin^2 = 1``), so the
  whole fit is one constant ``(M, M)`` matrix, computed once;
* curvature fit: in the curvature profile ``c`` the normal matrix is tridiagonal,
  ``diag(v^2 dt^2) + q/dt^2 D^T D + q0 e0 e0^T``, solved by a batched Thomas sweep;
* lateral LQR: the 10-step product of the unit upper-triangular step matrices has a closed form
  in prefix sums of ``v dt`` and ``v dt / L``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from llm_assist.core.geometry import principal_angle, wrap_angle
from llm_assist.core.indices import EgoIndex
from llm_assist.core.jit import compiled_enabled
from llm_assist.planners.pdm import kernels as pdm_kernels
from llm_assist.planners.pdm.config import BicycleConfig, TrackerConfig
from llm_assist.planners.pdm.kernels import tracker as kernels
from llm_assist.planners.pdm.kernels.scorer import distinct_rows, unique_rows

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "fit_curvature_profile",
    "fit_velocity_profile",
    "lateral_lqr",
    "longitudinal_lqr",
    "propagate_bicycle",
    "simulate_proposals",
]


@lru_cache(maxsize=16)
def _velocity_fit_matrix(
    num_displacements: int, dt: float, jerk_penalty: float, reference_band: bool
) -> FloatArray:
    """Constant linear map ``G`` with ``velocity_profile = p @ G.T`` (``p`` defined below).

    In the unknowns ``z = [v0, a_0 .. a_{M-2}]`` the design matrix row of displacement ``k`` is
    ``(cos h_k, sin h_k) [dt, dt^2 (k times), 0 ...]``, so ``A^T A`` does not depend on the headings
    and ``A^T y = L p`` with ``p_k = cos h_k dx_k + sin h_k dy_k``.
    """
    m = num_displacements
    rows = np.zeros((m, m))  # rows[k] = design row of displacement k (without the direction)
    rows[:, 0] = dt
    rows[:, 1:] = np.where(np.tri(m, m - 1, -1, dtype=bool), dt**2, 0.0)
    band = np.zeros((m - 2, m - 1))
    eye = np.eye(m - 2)
    band[:, 1:] = eye
    if reference_band:
        band[:, :-1] = -eye  # tuplan_garage overwrites the +1 band: only the last row keeps it
    else:
        band[:, :-1] -= eye
    reg = np.hstack([np.zeros((m - 2, 1)), band])
    normal = rows.T @ rows + jerk_penalty * (reg.T @ reg)
    to_profile = np.hstack([np.ones((m, 1)), np.where(np.tri(m, m - 1, -1, dtype=bool), dt, 0.0)])
    g = to_profile @ np.linalg.pinv(normal) @ rows.T
    g.setflags(write=False)
    return g


def fit_velocity_profile(
    poses: FloatArray, dt: float, jerk_penalty: float, *, reference_band: bool = True
) -> FloatArray:
    """Least-squares speed profile ``(B, M)`` of pose sequences ``(B, M + 1, 3)`` (reference ``simulation/batch_lqr_utils.py``).

    Minimises ``sum |dp_k - (cos h_k, sin h_k)(dt v0 + dt^2 sum_{i<k} a_i)|^2 + lambda |R z|^2``
    and returns ``v_k = v0 + dt sum_{i<k} a_i``. ``R`` is the first-difference matrix of the
    accelerations; with ``reference_band`` it is tuplan_garage's actual matrix, whose
    construction keeps only ``-a_i`` in all rows but the last (``PDMQuirks``).
    """
    return _velocity_fit(_heading_displacements(poses), dt, jerk_penalty, reference_band)


def _heading_displacements(poses: FloatArray) -> FloatArray:
    """``p_k = cos h_k dx_k + sin h_k dy_k`` ``(B, M)`` of :func:`fit_velocity_profile`
    (elementwise: a row's values do not depend on the other rows)."""
    dxy = np.diff(poses[..., :2], axis=-2)  # (B, M, 2)
    h = poses[..., :-1, 2]
    out: FloatArray = np.cos(h) * dxy[..., 0] + np.sin(h) * dxy[..., 1]
    return out


def _velocity_fit(p: FloatArray, dt: float, jerk_penalty: float, reference_band: bool
                  ) -> FloatArray:
    """The fit's BLAS product ``p @ G^T``: a row's bits can depend on its position in the batch
    (OpenBLAS computes the last row of an odd batch in another kernel)."""
    g = _velocity_fit_matrix(p.shape[-1], dt, jerk_penalty, reference_band)
    out: FloatArray = p @ g.T
    return out


def fit_curvature_profile(
    heading_displacements: FloatArray,
    velocity_profile: FloatArray,
    dt: float,
    curvature_rate_penalty: float,
    initial_curvature_penalty: float,
) -> FloatArray:
    """Least-squares curvature profile ``(B, M)`` (reference ``simulation/batch_lqr_utils.py``).

    Minimises ``sum (dtheta_k - v_k dt c_k)^2 + q0 c_0^2 + q sum ((c_{k+1} - c_k) / dt)^2``.
    """
    v = velocity_profile
    b, m = v.shape
    w = curvature_rate_penalty / dt**2
    diag = (v * dt) ** 2 + 2.0 * w
    diag[:, 0] += initial_curvature_penalty - w
    diag[:, -1] -= w
    rhs = v * dt * heading_displacements
    if compiled_enabled():
        solved: FloatArray = kernels.thomas_solve(diag, rhs, w)
        return solved
    # Thomas algorithm for the symmetric tridiagonal system with constant off-diagonal -w.
    c_prime = np.empty((b, m))
    d_prime = np.empty((b, m))
    c_prime[:, 0] = -w / diag[:, 0]
    d_prime[:, 0] = rhs[:, 0] / diag[:, 0]
    for i in range(1, m):
        denom = diag[:, i] + w * c_prime[:, i - 1]
        c_prime[:, i] = -w / denom
        d_prime[:, i] = (rhs[:, i] + w * d_prime[:, i - 1]) / denom
    out = np.empty((b, m))
    out[:, -1] = d_prime[:, -1]
    for i in range(m - 2, -1, -1):
        out[:, i] = d_prime[:, i] - c_prime[:, i] * out[:, i + 1]
    return out


def longitudinal_lqr(v: FloatArray, v_ref: FloatArray, cfg: TrackerConfig, dt: float
                     ) -> FloatArray:
    """One-step longitudinal LQR acceleration: ``-B q (v - v_ref) / (B^2 q + r)``, ``B = H dt``."""
    b = cfg.tracking_horizon * dt
    out: FloatArray = -(b * cfg.q_longitudinal) * (v - v_ref) / (
        b * cfg.q_longitudinal * b + cfg.r_longitudinal)
    return out


def lateral_lqr(
    lateral_state: FloatArray,
    velocities: FloatArray,
    curvatures: FloatArray,
    cfg: TrackerConfig,
    dt: float,
    wheel_base_m: float,
) -> FloatArray:
    """Steering-rate command of the one-step lateral LQR over the tracking horizon (reference ``simulation/batch_lqr.py``).

    Args:
        lateral_state: ``(B, 3)`` lateral error, heading error, steering angle.
        velocities: ``(B, H)`` speeds over the horizon.
        curvatures: ``(B, H)`` reference curvatures over the horizon.
        cfg: Weights.
        dt: Step [s].
        wheel_base_m: Wheel base.
    """
    a = velocities * dt  # Phi[0, 1]
    bb = velocities * (dt / wheel_base_m)  # Phi[1, 2]
    gam = -velocities * curvatures * dt  # affine heading term
    n = a.shape[-1]
    beta_excl = np.cumsum(bb, -1) - bb  # sum_{j<i} b_j
    alpha = a.sum(-1)
    beta = bb.sum(-1)
    c_term = np.sum(a * beta_excl, -1)
    steps = np.arange(n, dtype=np.float64)
    b1_excl = dt * (np.cumsum(steps * bb, -1) - steps * bb)  # B1 before step i
    big_b0 = np.sum(a * b1_excl, -1)
    big_b1 = dt * np.sum(steps * bb, -1)
    big_b2 = n * dt
    g1_excl = np.cumsum(gam, -1) - gam
    g0 = np.sum(a * g1_excl, -1)
    g1 = gam.sum(-1)
    x0, x1, x2 = lateral_state[:, 0], lateral_state[:, 1], lateral_state[:, 2]
    e0 = x0 + alpha * x1 + c_term * x2 + g0
    e1 = wrap_angle(x1 + beta * x2 + g1)
    e2 = wrap_angle(x2)
    q0, q1, q2 = cfg.q_lateral
    num = q0 * big_b0 * e0 + q1 * big_b1 * e1 + q2 * big_b2 * e2
    den = q0 * big_b0**2 + q1 * big_b1**2 + q2 * big_b2**2 + cfg.r_lateral
    out: FloatArray = -num / den
    return out


def propagate_bicycle(
    states: FloatArray,
    accel_cmd: FloatArray,
    steering_rate_cmd: FloatArray,
    dt: float,
    wheel_base_m: float,
    cfg: BicycleConfig,
) -> FloatArray:
    """One step of the batch kinematic bicycle model (reference ``simulation/batch_kinematic_bicycle.py``), states ``(B, 11)``."""
    e = EgoIndex
    v = states[:, e.VELOCITY_X]
    h = states[:, e.HEADING]
    delta = states[:, e.STEERING_ANGLE]
    acc = states[:, e.ACCELERATION_X]
    new_acc = dt / (dt + cfg.accel_time_constant_s) * (accel_cmd - acc) + acc
    ideal_delta = dt * steering_rate_cmd + delta
    lagged = dt / (dt + cfg.steering_angle_time_constant_s) * (ideal_delta - delta) + delta
    steer_rate = (lagged - delta) / dt
    out = np.empty_like(states)
    out[:, e.X] = states[:, e.X] + v * np.cos(h) * dt
    out[:, e.Y] = states[:, e.Y] + v * np.sin(h) * dt
    out[:, e.HEADING] = principal_angle(h + v * np.tan(delta) / wheel_base_m * dt)
    out[:, e.VELOCITY_X] = v + new_acc * dt
    out[:, e.VELOCITY_Y] = 0.0
    out[:, e.STEERING_ANGLE] = np.clip(delta + steer_rate * dt, -cfg.max_steering_angle_rad,
                                       cfg.max_steering_angle_rad)
    out[:, e.ANGULAR_VELOCITY] = out[:, e.VELOCITY_X] * np.tan(out[:, e.STEERING_ANGLE]
                                                               ) / wheel_base_m
    out[:, e.ANGULAR_ACCELERATION] = (out[:, e.ANGULAR_VELOCITY]
                                      - states[:, e.ANGULAR_VELOCITY]) / dt
    out[:, e.ACCELERATION_X] = new_acc
    out[:, e.ACCELERATION_Y] = 0.0
    out[:, e.STEERING_RATE] = steer_rate
    return out


@lru_cache(maxsize=16)
def _lateral_constants(horizon: int) -> tuple[tuple[float, ...], FloatArray]:
    """Sums over the horizon for the closed-form lateral LQR (see :func:`simulate_proposals`).

    Returns:
        ``(S1, S2, P0, P1, P2, Q0, Q1, Q2)`` and the ``(H, 5)`` curvature weights.
    """
    i = np.arange(horizon, dtype=np.float64)
    ii, jj = np.meshgrid(i, i, indexing="ij")
    low = jj < ii  # pairs j < i
    s1, s2 = i.sum(), (i * i).sum()
    p0, p1, p2 = low.sum(), ((ii + jj) * low).sum(), (ii * jj * low).sum()
    q0, q1, q2 = (jj * low).sum(), (jj * (ii + jj) * low).sum(), (ii * jj * jj * low).sum()
    tail = np.array([i[m + 1:].sum() for m in range(horizon)])  # sum_{i > m} i
    rest = horizon - 1 - i  # count of i > m
    weights = np.stack([np.ones(horizon), i, rest, tail + i * rest, i * tail], axis=1)
    weights.setflags(write=False)
    return (s1, s2, p0, p1, p2, q0, q1, q2), weights


def simulate_proposals(
    reference_poses: FloatArray,
    initial_state: FloatArray,
    dt: float,
    wheel_base_m: float,
    tracker: TrackerConfig,
    bicycle: BicycleConfig,
    *,
    reference_jerk_band: bool = True,
) -> FloatArray:
    """Track every proposal's reference poses from the ego state (reference ``simulation/pdm_simulator.py``).

    The lateral LQR of :func:`lateral_lqr` is evaluated in closed form: with the horizon speeds
    ``v_i = v + i dt u`` every entry of the rolled-up ``A``, ``B`` and ``g`` is a quadratic in
    ``(v, dt u)`` whose coefficients are sums over the horizon (and, for ``g``, curvature sums
    that are computed for all steps at once).

    Args:
        reference_poses: ``(B, M + 1, 3)`` rear-axle reference poses, index 0 = now.
        initial_state: ``(11,)`` current ego state (``EgoIndex``).
        dt: Step [s].
        wheel_base_m: Wheel base of tracker and model.
        tracker: LQR parameters.
        bicycle: Motion model parameters.
        reference_jerk_band: Use tuplan_garage's jerk regulariser (see
            :func:`fit_velocity_profile`).

    Returns:
        Simulated states ``(B, M + 1, 11)``; row 0 is the ego state for every proposal.
    """
    ref = np.asarray(reference_poses, np.float64)
    bsz, k1, _ = ref.shape
    if compiled_enabled() and pdm_kernels.DEDUPLICATE and bsz > 1:
        first, inverse = distinct_rows(ref)
        if len(first) < bsz:
            # The velocity fit's product runs on the whole batch, every row in its place (its
            # bits depend on the position); all before it and after it is row by row, so it
            # runs once per distinct (reference, velocity profile).
            v_prof = _velocity_fit(_heading_displacements(ref[first])[inverse], dt,
                                   tracker.jerk_penalty, reference_jerk_band)
            key = np.empty((bsz, k1), np.uint64)
            key[:, 0] = inverse
            key[:, 1:] = v_prof.view(np.uint64)
            first, inverse = unique_rows(key)
            distinct = _simulate(ref[first], v_prof[first], initial_state, dt, wheel_base_m,
                                 tracker, bicycle)
            out: FloatArray = distinct[inverse]
            return out
    v_prof = fit_velocity_profile(ref, dt, tracker.jerk_penalty,
                                  reference_band=reference_jerk_band)
    return _simulate(ref, v_prof, initial_state, dt, wheel_base_m, tracker, bicycle)


def _simulate(
    ref: FloatArray,
    v_prof: FloatArray,
    initial_state: FloatArray,
    dt: float,
    wheel_base_m: float,
    tracker: TrackerConfig,
    bicycle: BicycleConfig,
) -> FloatArray:
    """:func:`simulate_proposals` from the references and their velocity profiles (row by
    row: a row's result does not depend on the other rows)."""
    e = EgoIndex
    bsz, k1, _ = ref.shape
    m = k1 - 1
    horizon = tracker.tracking_horizon
    dtheta = wrap_angle(np.diff(ref[..., 2], axis=-1))
    k_prof = fit_curvature_profile(dtheta, v_prof, dt, tracker.curvature_rate_penalty,
                                   tracker.initial_curvature_penalty)
    # Per step (time-major): reference pose, reference speed at k + H, curvature sums.
    steps = np.arange(m)
    k_ref = np.minimum(steps + horizon, m - 1)
    v_ref = v_prof[:, k_ref].T.copy()
    horizon_idx = np.minimum(steps[:, None] + np.arange(horizon)[None, :], m - 1)
    (s1, s2, p0, p1, p2, q0, q1, q2), weights = _lateral_constants(horizon)
    ksum = np.einsum("bkh,hc->ckb", k_prof[:, horizon_idx], weights)  # (5, M, B)
    stop_ref = v_ref <= tracker.stopping_velocity_mps
    # Constants.
    lon_gain = -(horizon * dt * tracker.q_longitudinal) / (
        (horizon * dt) ** 2 * tracker.q_longitudinal + tracker.r_longitudinal)
    inv_l = 1.0 / wheel_base_m
    c_alpha = (dt * horizon, dt * s1)
    c_c = (dt * dt * inv_l * p0, dt * dt * inv_l * p1, dt * dt * inv_l * p2)
    c_b1 = (dt * dt * inv_l * s1, dt * dt * inv_l * s2)
    c_b0 = (dt**3 * inv_l * q0, dt**3 * inv_l * q1, dt**3 * inv_l * q2)
    b2 = horizon * dt
    ql0, ql1, ql2 = tracker.q_lateral
    f_acc = dt / (dt + bicycle.accel_time_constant_s)
    f_steer = dt / (dt + bicycle.steering_angle_time_constant_s)
    max_steer = bicycle.max_steering_angle_rad
    x0 = np.asarray(initial_state, np.float64)
    if compiled_enabled():
        out = np.zeros((bsz, k1, len(EgoIndex)))
        out[:, 0] = x0
        consts = np.array([lon_gain, *c_alpha, *c_c, *c_b1, *c_b0, b2, ql0, ql1, ql2,
                           tracker.r_lateral, tracker.stopping_velocity_mps,
                           tracker.stopping_proportional_gain, f_acc, f_steer, max_steer, inv_l,
                           dt], np.float64)
        kernels.track_proposals(np.ascontiguousarray(ref), v_ref, np.ascontiguousarray(ksum),
                                stop_ref, x0, consts, out)
        return out
    rx, ry, rh = (ref[:, :m, i].T.copy() for i in range(3))
    r_sin, r_cos = np.sin(rh), np.cos(rh)
    any_stop_ref: BoolArray = np.asarray(stop_ref.any(axis=1))
    # Simulated state, time-major per component.
    xs, ys, hs, vs, accs, deltas, rates, omegas, alphas = (np.empty((k1, bsz)) for _ in range(9))
    xs[0], ys[0], hs[0], vs[0] = x0[e.X], x0[e.Y], x0[e.HEADING], x0[e.VELOCITY_X]
    accs[0], deltas[0], rates[0] = x0[e.ACCELERATION_X], x0[e.STEERING_ANGLE], x0[e.STEERING_RATE]
    omegas[0], alphas[0] = x0[e.ANGULAR_VELOCITY], x0[e.ANGULAR_ACCELERATION]
    for k in range(m):
        x, y, h, v, delta = xs[k], ys[k], hs[k], vs[k], deltas[k]
        ex, ey = x - rx[k], y - ry[k]
        e_lat = ey * r_cos[k] - ex * r_sin[k]
        dh = h - rh[k]
        e_h = wrap_angle(dh)
        u = lon_gain * (v - v_ref[k])
        vu = dt * u
        vv, vvu, uu = v * v, v * vu, vu * vu
        alpha = c_alpha[0] * v + c_alpha[1] * vu
        cc = c_c[0] * vv + c_c[1] * vvu + c_c[2] * uu
        bb1 = c_b1[0] * v + c_b1[1] * vu
        bb0 = c_b0[0] * vv + c_b0[1] * vvu + c_b0[2] * uu
        g1 = -dt * (v * ksum[0, k] + vu * ksum[1, k])
        g0 = -(dt * dt) * (vv * ksum[2, k] + vvu * ksum[3, k] + uu * ksum[4, k])
        err0 = e_lat + alpha * e_h + cc * delta + g0
        err1 = e_h + alpha * inv_l * delta + g1
        err1 = wrap_angle(err1)
        num = ql0 * bb0 * err0 + ql1 * bb1 * err1
        den = ql0 * bb0 * bb0 + ql1 * bb1 * bb1 + (ql2 * b2 * b2 + tracker.r_lateral)
        if ql2:
            num = num + ql2 * b2 * wrap_angle(delta)
        steer = -num / den
        if any_stop_ref[k]:
            stop = stop_ref[k] & (v <= tracker.stopping_velocity_mps)
            if stop.any():
                u = np.where(stop, -tracker.stopping_proportional_gain * (v - v_ref[k]), u)
                steer = np.where(stop, 0.0, steer)
        # Kinematic bicycle (reference ``simulation/batch_kinematic_bicycle.py``).
        acc = accs[k] + f_acc * (u - accs[k])
        lagged = delta + f_steer * (dt * steer)
        rate = (lagged - delta) / dt
        xs[k + 1] = x + v * np.cos(h) * dt
        ys[k + 1] = y + v * np.sin(h) * dt
        hh = h + v * np.tan(delta) * inv_l * dt
        hs[k + 1] = principal_angle(hh)
        v_new = v + acc * dt
        vs[k + 1] = v_new
        d_new = np.minimum(np.maximum(delta + rate * dt, -max_steer), max_steer)
        deltas[k + 1] = d_new
        omega = v_new * np.tan(d_new) * inv_l
        alphas[k + 1] = (omega - omegas[k]) / dt
        omegas[k + 1] = omega
        accs[k + 1] = acc
        rates[k + 1] = rate
    out = np.zeros((bsz, k1, len(EgoIndex)))
    for col, arr in ((e.X, xs), (e.Y, ys), (e.HEADING, hs), (e.VELOCITY_X, vs),
                     (e.ACCELERATION_X, accs), (e.STEERING_ANGLE, deltas),
                     (e.STEERING_RATE, rates), (e.ANGULAR_VELOCITY, omegas),
                     (e.ANGULAR_ACCELERATION, alphas)):
        out[:, :, col] = arr.T
    out[:, 0] = x0
    return out
