"""Ego kinematics for the metrics: centre poses, footprints and nuPlan's filtered signals.

Inputs are ``EgoIndex`` state arrays (rear axle, body-frame velocity and acceleration). The
comfort signals follow nuplan-devkit's ``state_extractors``: a Savitzky-Golay smoothing of the
acceleration (window 8, even, evaluated half a sample late), Savitzky-Golay derivatives for jerk
(window 15) and yaw rate / acceleration (window 5), each rounded to 8 decimals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.geometry import box_corners, corners_to_polygons
from llm_assist.core.indices import EgoIndex, SE2Index
from llm_assist.core.vehicle import PACIFICA, VehicleParameters, translate_along_heading

FloatArray = npt.NDArray[np.float64]

SIGNAL_DECIMALS = 8
"""nuPlan rounds every extracted comfort signal to this many decimals."""


def savgol_filter(
    x: npt.ArrayLike, window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0
) -> FloatArray:
    """Savitzky-Golay filter with scipy's ``mode="interp"`` semantics, even windows included.

    Interior samples take the least-squares polynomial of degree ``polyorder`` over a window of
    ``window_length`` samples, evaluated at the window centre (for an even window ``w`` the window
    is ``k-w/2+1 .. k+w/2`` and the centre lies half a sample after ``k``). The first and last
    ``w // 2`` samples take the polynomial fitted to the first / last ``w`` samples at their own
    positions. Derivatives are divided by ``delta**deriv``.

    Args:
        x: Samples ``(n,)``, ``n >= window_length``.
        window_length: Window size ``w > polyorder``.
        polyorder: Polynomial degree.
        deriv: Derivative order.
        delta: Sample spacing.
    """
    y = np.asarray(x, dtype=np.float64)
    n, w = len(y), int(window_length)
    if not 0 <= polyorder < w <= n:
        raise ValueError(f"savgol_filter needs polyorder < window_length <= len(x); "
                         f"got {polyorder}, {w}, {n}")
    half, odd = divmod(w, 2)
    centre = half if odd else half - 0.5
    offsets = np.arange(w, dtype=np.float64) - centre
    vander = offsets[None, :] ** np.arange(polyorder + 1)[:, None]  # (p+1, w)
    target = np.zeros(polyorder + 1)
    target[deriv] = math.factorial(deriv) / delta**deriv if deriv <= polyorder else 0.0
    coeffs = np.linalg.lstsq(vander, target, rcond=None)[0]  # (w,)
    out = np.zeros(n)
    start = math.floor(centre)
    if n - w + 1 > 0:
        windows = np.lib.stride_tricks.sliding_window_view(y, w)  # (n-w+1, w)
        out[start : start + len(windows)] = windows @ coeffs
    _fit_edge(y, 0, w, 0, half, polyorder, deriv, delta, out)
    _fit_edge(y, n - w, n, n - half, n, polyorder, deriv, delta, out)
    return out


def _fit_edge(y: FloatArray, w0: int, w1: int, i0: int, i1: int, polyorder: int, deriv: int,
              delta: float, out: FloatArray) -> None:
    """Fill ``out[i0:i1]`` from the polynomial fitted to ``y[w0:w1]`` (positions 0..w-1)."""
    coeffs: npt.NDArray[np.floating] = np.polyfit(np.arange(w1 - w0, dtype=np.float64),
                                                  y[w0:w1], polyorder)
    if deriv:
        coeffs = np.polyder(coeffs, deriv)
    values = np.polyval(coeffs, np.arange(i0 - w0, i1 - w0, dtype=np.float64))
    out[i0:i1] = np.asarray(values, dtype=np.float64) / delta**deriv


def phase_unwrap(headings: npt.ArrayLike) -> FloatArray:
    """Headings shifted by multiples of 2 pi so successive values differ by at most pi
    (nuPlan's ``phase_unwrap``: shifts accumulate ``round(diff / 2 pi)``, half to even)."""
    h = np.asarray(headings, dtype=np.float64)
    two_pi = 2.0 * np.pi
    adjustments = np.zeros_like(h)
    adjustments[1:] = np.cumsum(np.round(np.diff(h) / two_pi))
    return h - two_pi * adjustments


def approximate_derivative(
    y: FloatArray, time_s: FloatArray, window_length: int, polyorder: int, deriv: int
) -> FloatArray:
    """nuPlan's ``approximate_derivatives``: SG derivative with spacing = mean time step."""
    w = min(window_length, len(time_s))
    dt = np.diff(time_s)
    if not np.all(dt > 0):
        raise ValueError("timestamps must be strictly increasing")
    return savgol_filter(y, w, polyorder, deriv=deriv, delta=float(dt.mean()))


@dataclass(frozen=True, eq=False)
class EgoKinematics:
    """Derived quantities of an ego state sequence ``(N, 11)`` (rear axle, ``EgoIndex``).

    Attributes:
        states: The ego states.
        time_us: ``(N,)`` int64 timestamps.
        vehicle: Ego geometry.
    """

    states: FloatArray
    time_us: npt.NDArray[np.int64]
    vehicle: VehicleParameters = PACIFICA

    @property
    def num_samples(self) -> int:
        """N."""
        return len(self.states)

    @cached_property
    def time_s(self) -> FloatArray:
        """``(N,)`` timestamps in seconds (``time_us / 1e6`` as nuPlan)."""
        return self.time_us / 1e6

    @cached_property
    def rear_axle(self) -> FloatArray:
        """``(N, 3)`` rear-axle poses."""
        return self.states[:, : len(SE2Index)].copy()

    @cached_property
    def center(self) -> FloatArray:
        """``(N, 3)`` box-centre poses (rear axle moved 1.461 m along the heading)."""
        return translate_along_heading(self.rear_axle, self.vehicle.rear_axle_to_center_m)

    @cached_property
    def corners(self) -> FloatArray:
        """``(N, 4, 2)`` footprint corners FL, RL, RR, FR."""
        return box_corners(self.center, self.vehicle.length_m, self.vehicle.width_m)

    @cached_property
    def polygons(self) -> npt.NDArray[np.object_]:
        """``(N,)`` footprint polygons (corner order FL, RL, RR, FR)."""
        polys = corners_to_polygons(self.corners)
        shapely.prepare(polys)
        return polys

    @cached_property
    def speed(self) -> FloatArray:
        """``(N,)`` rear-axle speed ``|(vx, vy)|`` [m/s]."""
        return np.hypot(self.states[:, EgoIndex.VELOCITY_X], self.states[:, EgoIndex.VELOCITY_Y])

    @cached_property
    def acceleration_magnitude(self) -> FloatArray:
        """``(N,)`` rear-axle acceleration magnitude ``|(ax, ay)|`` [m/s^2]."""
        return np.hypot(self.states[:, EgoIndex.ACCELERATION_X],
                        self.states[:, EgoIndex.ACCELERATION_Y])

    @cached_property
    def center_acceleration(self) -> FloatArray:
        """``(N, 2)`` body-frame centre acceleration as nuPlan derives it.

        nuPlan adds ``d*omega^2 + d*alpha`` (d = rear axle to centre) to the *longitudinal*
        component only and leaves the lateral one unchanged.
        """
        d = self.vehicle.rear_axle_to_center_m
        w = self.states[:, EgoIndex.ANGULAR_VELOCITY]
        a = self.states[:, EgoIndex.ANGULAR_ACCELERATION]
        ax = self.states[:, EgoIndex.ACCELERATION_X] + (d * w**2 + d * a)
        return np.column_stack([ax, self.states[:, EgoIndex.ACCELERATION_Y]])

    # ----------------------------------------------------------------------- comfort signals
    def smoothed_acceleration(self, coordinate: str) -> FloatArray:
        """nuPlan's ``extract_ego_acceleration``: SG(window 8, order 2), rounded.

        Args:
            coordinate: ``"x"`` (centre, longitudinal), ``"y"`` (centre, lateral) or
                ``"magnitude"`` (rear axle).
        """
        if coordinate == "x":
            raw = self.center_acceleration[:, 0]
        elif coordinate == "y":
            raw = self.center_acceleration[:, 1]
        elif coordinate == "magnitude":
            raw = self.acceleration_magnitude
        else:
            raise ValueError(f"unknown acceleration coordinate {coordinate!r}")
        smoothed = savgol_filter(raw, min(8, len(raw)), 2)
        return np.round(smoothed, SIGNAL_DECIMALS)

    def jerk(self, coordinate: str) -> FloatArray:
        """nuPlan's ``extract_ego_jerk``: SG derivative (window 15, order 2) of the smoothed
        acceleration, rounded. ``"magnitude"`` differentiates the acceleration *magnitude*."""
        acc = self.smoothed_acceleration(coordinate)
        jerk = approximate_derivative(acc, self.time_s, min(15, len(acc)), 2, 1)
        return np.round(jerk, SIGNAL_DECIMALS)

    def yaw_derivative(self, deriv: int, window_length: int = 5) -> FloatArray:
        """Yaw rate (``deriv=1``, order 2) or yaw acceleration (``deriv=2``, order 3), rounded."""
        polyorder = 2 if deriv == 1 else 3
        heading = phase_unwrap(self.states[:, EgoIndex.HEADING])
        out = approximate_derivative(heading, self.time_s, window_length, polyorder, deriv)
        return np.round(out, SIGNAL_DECIMALS)
