"""Batch LQR tracker + kinematic bicycle loop of :func:`~llm_assist.planners.pdm.simulation.
simulate_proposals` (reference ``simulation/pdm_simulator.py``), compiled.

The numpy reference steps all proposals at once per time step (about 40 array operations per
step); here each proposal runs its 40 steps in registers. Expressions keep the reference's
operation order, so results match it to the last bits of the transcendental functions.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.core.jit import njit

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["TRACKER_CONSTANTS", "thomas_solve", "track_proposals"]

TRACKER_CONSTANTS = (
    "lon_gain", "c_alpha0", "c_alpha1", "c_c0", "c_c1", "c_c2", "c_b10", "c_b11", "c_b00",
    "c_b01", "c_b02", "b2", "ql0", "ql1", "ql2", "r_lateral", "stopping_velocity",
    "stopping_gain", "f_acc", "f_steer", "max_steer", "inv_l", "dt",
)
"""Order of the ``consts`` vector of :func:`track_proposals` (names as in the reference)."""


@njit
def _principal(a: float) -> float:
    """``np.mod(a + pi, 2 pi) - pi`` (numba's ``np.mod`` follows numpy's floating ``mod``)."""
    return float(np.mod(a + np.pi, 2.0 * np.pi)) - np.pi


@njit
def _same_inputs(ref_bits: npt.NDArray[np.uint64], v_bits: npt.NDArray[np.uint64],
                 k_bits: npt.NDArray[np.uint64], stop_ref: BoolArray, b: int, r: int) -> bool:
    """Whether proposals ``b`` and ``r`` have bitwise-equal tracker inputs."""
    for k in range(ref_bits.shape[1]):
        for c in range(3):
            if ref_bits[b, k, c] != ref_bits[r, k, c]:
                return False
    for k in range(v_bits.shape[0]):
        if v_bits[k, b] != v_bits[k, r] or stop_ref[k, b] != stop_ref[k, r]:
            return False
        for c in range(5):
            if k_bits[c, k, b] != k_bits[c, k, r]:
                return False
    return True


@njit
def _repeats(ref: FloatArray, v_ref: FloatArray, ksum: FloatArray, stop_ref: BoolArray
             ) -> npt.NDArray[np.intp]:
    """Per proposal, an earlier one with bitwise-equal inputs (reference poses, reference
    speeds, curvature sums, stop flags: the same simulation), else -1."""
    bsz, m1, _ = ref.shape
    ref_bits = ref.view(np.uint64)
    v_bits = v_ref.view(np.uint64)
    k_bits = ksum.view(np.uint64)
    size = 1
    while size < 2 * bsz:
        size *= 2
    table = np.full(size, -1, np.intp)
    out = np.full(bsz, -1, np.intp)
    for b in range(bsz):
        h = np.uint64(14695981039346656037)  # of the reference poses; all inputs compared
        for k in range(m1):
            for c in range(3):
                h = (h ^ ref_bits[b, k, c]) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(size - 1))
        while True:
            r = table[slot]
            if r < 0:
                table[slot] = b
                break
            if _same_inputs(ref_bits, v_bits, k_bits, stop_ref, b, r):
                out[b] = r
                break
            slot = np.int64((slot + 1) & (size - 1))
    return out


@njit
def track_proposals(
    ref: FloatArray,
    v_ref: FloatArray,
    ksum: FloatArray,
    stop_ref: BoolArray,
    x0: FloatArray,
    consts: FloatArray,
    out: FloatArray,
) -> None:
    """Simulate every proposal; writes rows ``1..M`` of ``out``.

    Args:
        ref: ``(B, M + 1, 3)`` reference poses.
        v_ref: ``(M, B)`` reference speed per step (at ``k + H``).
        ksum: ``(5, M, B)`` curvature sums of the closed-form lateral LQR.
        stop_ref: ``(M, B)`` reference speed at or below the stopping speed.
        x0: ``(11,)`` ego state (``EgoIndex``).
        consts: Scalars in :data:`TRACKER_CONSTANTS` order.
        out: ``(B, M + 1, 11)`` zeros, filled in place (row 0 is the caller's).

    ``ref``, ``v_ref`` and ``ksum`` are C-contiguous.
    """
    (lon_gain, c_a0, c_a1, c_c0, c_c1, c_c2, c_b10, c_b11, c_b00, c_b01, c_b02, b2, ql0, ql1,
     ql2, r_lat, stop_v, stop_gain, f_acc, f_steer, max_steer, inv_l, dt) = (
        consts[0], consts[1], consts[2], consts[3], consts[4], consts[5], consts[6], consts[7],
        consts[8], consts[9], consts[10], consts[11], consts[12], consts[13], consts[14],
        consts[15], consts[16], consts[17], consts[18], consts[19], consts[20], consts[21],
        consts[22])
    bsz = ref.shape[0]
    m = ref.shape[1] - 1
    den_const = ql2 * b2 * b2 + r_lat
    # A proposal with the inputs of an earlier one has its simulation (a sweep's policies often
    # give the same reference): copied, not run again.
    repeat_of = _repeats(ref, v_ref, ksum, stop_ref)
    for b in range(bsz):
        if repeat_of[b] >= 0:
            out[b, 1:] = out[repeat_of[b], 1:]
            continue
        x, y, h, v = x0[0], x0[1], x0[2], x0[3]
        acc0, delta, omega_prev = x0[5], x0[7], x0[9]
        for k in range(m):
            rh = ref[b, k, 2]
            ex, ey = x - ref[b, k, 0], y - ref[b, k, 1]
            e_lat = ey * np.cos(rh) - ex * np.sin(rh)
            dh = h - rh
            e_h = np.arctan2(np.sin(dh), np.cos(dh))
            u = lon_gain * (v - v_ref[k, b])
            vu = dt * u
            vv, vvu, uu = v * v, v * vu, vu * vu
            alpha = c_a0 * v + c_a1 * vu
            cc = c_c0 * vv + c_c1 * vvu + c_c2 * uu
            bb1 = c_b10 * v + c_b11 * vu
            bb0 = c_b00 * vv + c_b01 * vvu + c_b02 * uu
            g1 = -dt * (v * ksum[0, k, b] + vu * ksum[1, k, b])
            g0 = -(dt * dt) * (vv * ksum[2, k, b] + vvu * ksum[3, k, b] + uu * ksum[4, k, b])
            err0 = e_lat + alpha * e_h + cc * delta + g0
            err1 = e_h + alpha * inv_l * delta + g1
            err1 = np.arctan2(np.sin(err1), np.cos(err1))
            num = ql0 * bb0 * err0 + ql1 * bb1 * err1
            den = ql0 * bb0 * bb0 + ql1 * bb1 * bb1 + den_const
            if ql2:
                num = num + ql2 * b2 * np.arctan2(np.sin(delta), np.cos(delta))
            steer = -num / den
            if stop_ref[k, b] and v <= stop_v:
                u = -stop_gain * (v - v_ref[k, b])
                steer = 0.0
            # Kinematic bicycle (reference ``simulation/batch_kinematic_bicycle.py``).
            acc = acc0 + f_acc * (u - acc0)
            lagged = delta + f_steer * (dt * steer)
            rate = (lagged - delta) / dt
            x_new = x + v * np.cos(h) * dt
            y_new = y + v * np.sin(h) * dt
            h_new = _principal(h + v * np.tan(delta) * inv_l * dt)
            v_new = v + acc * dt
            d_new = min(max(delta + rate * dt, -max_steer), max_steer)
            omega = v_new * np.tan(d_new) * inv_l
            row = out[b, k + 1]
            row[0], row[1], row[2], row[3] = x_new, y_new, h_new, v_new
            row[5], row[7], row[8] = acc, d_new, rate
            row[9], row[10] = omega, (omega - omega_prev) / dt
            x, y, h, v, acc0, delta, omega_prev = x_new, y_new, h_new, v_new, acc, d_new, omega


@njit
def thomas_solve(diag: FloatArray, rhs: FloatArray, w: float) -> FloatArray:
    """Rows of ``(diag_i) c_i - w c_{i-1} - w c_{i+1} = rhs_i`` ``(B, M)`` by the Thomas sweep."""
    b, m = diag.shape
    c_prime = np.empty(m)
    d_prime = np.empty(m)
    out = np.empty((b, m))
    for r in range(b):
        c_prime[0] = -w / diag[r, 0]
        d_prime[0] = rhs[r, 0] / diag[r, 0]
        for i in range(1, m):
            denom = diag[r, i] + w * c_prime[i - 1]
            c_prime[i] = -w / denom
            d_prime[i] = (rhs[r, i] + w * d_prime[i - 1]) / denom
        out[r, m - 1] = d_prime[m - 1]
        for i in range(m - 2, -1, -1):
            out[r, i] = d_prime[i] - c_prime[i] * out[r, i + 1]
    return out
