"""Hazards ahead that PDM's scorer cannot see: a bend too sharp for the planned speed, a
pedestrian beside the road who may step out.

PDM-Closed targets fractions of the lane's speed limit and scores 4 s with a constant-velocity
forecast, so it drives into a sharp bend at the limit and passes a pedestrian on the kerb at full
speed while every sub-score reads 1.0; by the time a score drops (a TTC breach, a wide line into
the neighbour lane) braking is too late. These checks read a plan against the road ahead, the
way a driver would: how fast does it arrive where it must be slow?

Both return an *excess speed* [m/s]: how much faster than allowed the plan is where it matters
(positive: the hazard trigger fires; the same check on an LLM candidate decides whether it
clears). Where the plan's horizon ends before the hazard, its end speed is carried forward at a
comfortable deceleration (what the plan could still do about it).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from llm_assist.core.path import Path
from llm_assist.sim.planner import Trajectory

__all__ = ["BEND_WINDOW_M", "arrival_excess", "bend_excess", "comfort_excess", "curvature_ahead",
           "plan_profile", "sharp_bends_ahead"]

FloatArray = npt.NDArray[np.float64]

BEND_WINDOW_M = 6.0
"""Curvature is the heading change over this much arc length: a kink where two lane centre
lines meet, or a short lane shift, is not a bend a driver slows for."""


def curvature_ahead(path: Path, s_ego: float, lookahead_m: float, step_m: float = 1.0
                    ) -> tuple[FloatArray, FloatArray]:
    """Distances ahead ``(M,)`` [m] and unsigned curvature there ``(M,)`` [1/m], the heading
    change over :data:`BEND_WINDOW_M` centred on each sample (clipped to the path)."""
    end = min(s_ego + lookahead_m, float(path.s[-1]))
    if end - s_ego < step_m:
        return np.zeros(0), np.zeros(0)
    d = np.arange(0.0, end - s_ego, step_m)
    half = 0.5 * BEND_WINDOW_M
    lo = np.clip(s_ego + d - half, 0.0, float(path.s[-1]))
    hi = np.clip(s_ego + d + half, 0.0, float(path.s[-1]))
    # Wrapped: the joined centre lines of a route need not share one unwrapped heading.
    dh = np.angle(np.exp(1j * (path.interpolate(hi)[:, 2] - path.interpolate(lo)[:, 2])))
    kappa: FloatArray = np.abs(dh) / np.maximum(hi - lo, 1e-6)
    return d, kappa


def plan_profile(trajectory: Trajectory) -> tuple[FloatArray, FloatArray]:
    """Arc length travelled ``(K,)`` [m] and speed ``(K,)`` [m/s] along a planned trajectory,
    from its positions (planners fill the velocity columns differently)."""
    xy = trajectory.states[:, :2]
    step = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    dt = np.diff(trajectory.time_us).astype(np.float64) / 1e6
    v = step / np.maximum(dt, 1e-6)
    speed = np.concatenate([v[:1], v]) if len(v) else np.zeros(len(s))
    return s, speed


def _arrival_speeds(s: FloatArray, v: FloatArray, at_m: FloatArray, decel_mps2: float
                    ) -> FloatArray:
    """The plan's speed ``(M,)`` [m/s] when it has travelled each of ``at_m`` ``(M,)``; beyond
    its horizon, its end speed braked at ``decel_mps2`` until there."""
    k = np.minimum(np.searchsorted(s, at_m), len(v) - 1)
    beyond = np.sqrt(np.maximum(v[-1] ** 2 - 2.0 * decel_mps2 * (at_m - s[-1]), 0.0))
    out: FloatArray = np.where(at_m <= s[-1], v[k], beyond)
    return out


def arrival_excess(s: FloatArray, v: FloatArray, at_m: float, allowed_mps: float,
                   decel_mps2: float) -> float:
    """How much faster than ``allowed_mps`` the plan ``(s, v)`` is when it has travelled
    ``at_m``; beyond its horizon, its end speed braked at ``decel_mps2`` until there."""
    return float(_arrival_speeds(s, v, np.array([at_m]), decel_mps2)[0]) - allowed_mps


def sharp_bends_ahead(path: Path, s_ego: float, s: FloatArray, v: FloatArray, *,
                      sharp_radius_m: float, lookahead_m: float, decel_mps2: float
                      ) -> tuple[FloatArray, FloatArray]:
    """The stretches of ``path`` ahead sharper than ``sharp_radius_m`` within ``lookahead_m``:
    their curvature ``(M,)`` [1/m] and the plan's ``(s, v)`` speed on arrival there ``(M,)``
    [m/s] (beyond its horizon, its end speed braked at ``decel_mps2``). ``s_ego`` is the ego's
    arc length on ``path``; ``M = 0`` when no sharp bend is ahead."""
    d, kappa = curvature_ahead(path, s_ego, lookahead_m)
    sharp = kappa > 1.0 / sharp_radius_m
    if not sharp.any():
        return np.zeros(0), np.zeros(0)
    return kappa[sharp], _arrival_speeds(s, v, d[sharp], decel_mps2)


def comfort_excess(kappa: FloatArray, arrival_mps: FloatArray, lat_accel_mps2: float
                   ) -> tuple[float, float | None]:
    """The largest excess of the arrival speeds over the comfortable bend speed
    ``sqrt(lat_accel / curvature)`` at sharp points (:func:`sharp_bends_ahead`), and the radius
    where it occurs; ``(-inf, None)`` without sharp points."""
    if not len(kappa):
        return -math.inf, None
    excess = arrival_mps - np.sqrt(lat_accel_mps2 / kappa)
    k = int(np.argmax(excess))
    return float(excess[k]), float(1.0 / kappa[k])


def bend_excess(path: Path, s_ego: float, s: FloatArray, v: FloatArray, *,
                lat_accel_mps2: float, sharp_radius_m: float, lookahead_m: float,
                decel_mps2: float) -> tuple[float, float | None]:
    """The largest excess of the plan's speed over the comfortable bend speed
    ``sqrt(lat_accel / curvature)`` along ``path`` ahead, and the radius where it occurs.

    Only stretches sharper than ``sharp_radius_m`` within ``lookahead_m`` count; ``s_ego`` is
    the ego's arc length on ``path``. Returns ``(-inf, None)`` when no sharp bend is ahead.
    """
    kappa, arrival = sharp_bends_ahead(path, s_ego, s, v, sharp_radius_m=sharp_radius_m,
                                       lookahead_m=lookahead_m, decel_mps2=decel_mps2)
    return comfort_excess(kappa, arrival, lat_accel_mps2)
