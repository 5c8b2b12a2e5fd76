"""The Intelligent Driver Model's acceleration, one definition for every layer.

IDM (Treiber, Hennecke and Helbing, 2000) drives a vehicle behind a leader:

* desired gap ``s* = s0 + v T + v (v - v_l) / (2 sqrt(a b))``;
* acceleration ``a (1 - (v / v0)^delta - (s* / s)^2)``, ``s`` the gap to the leader.

The users differ in small, deliberate ways, each a flag here rather than a rewritten formula:
nuPlan's agents and PDM-Closed floor the gap at ``s0`` and let ``s*`` go negative (a faster
leader then *pulls*: PDM's quirk 6, fixed by ``clamp="total"``); the built-in traffic clamps
only the dynamic part of ``s*`` at 0 (a faster leader never brakes, never pulls) and floors
the gap at a few centimetres; a target speed of 0 divides by zero in the reference, where
``zero_target="stand"`` makes standing still the free-road equilibrium. Clipping the result
to ``[-b, a]`` and integrating it stay with the caller (they differ per user).

All functions work elementwise on numpy arrays and broadcast; units are m, m/s, m/s^2, s.
The compiled PDM kernels (``planners/pdm/kernels``) restate these lines in numba and are
tested against them.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "GapClamp",
    "idm_acceleration",
    "idm_acceleration_scalar",
    "idm_desired_gap",
    "idm_free_road_term",
    "idm_interaction_term",
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = FloatArray | float

GapClamp = Literal["none", "total", "dynamic"]
"""How ``s*`` is kept from going negative: not at all (nuPlan, PDM's reference), the whole
``s*`` at 0 (PDM's fix of quirk 6), or only its dynamic part ``v T + v dv / (2 sqrt(a b))``
at 0 (the built-in traffic: ``s* >= s0``)."""


def idm_desired_gap(v: ArrayLike, v_lead: ArrayLike, s0: ArrayLike, headway: ArrayLike,
                    a: ArrayLike, b: ArrayLike, clamp: GapClamp = "none") -> FloatArray:
    """IDM's desired gap ``s*`` [m] (see :data:`GapClamp` for ``clamp``)."""
    if clamp == "dynamic":
        dyn = np.asarray(v * headway + v * (v - v_lead) / (2.0 * np.sqrt(a * b)))
        return np.asarray(s0 + np.maximum(dyn, 0.0))
    s_star = np.asarray(s0 + v * headway + v * (v - v_lead) / (2.0 * np.sqrt(a * b)))
    return np.maximum(s_star, 0.0) if clamp == "total" else s_star


def idm_free_road_term(v: ArrayLike, v0: ArrayLike, exponent: float,
                       zero_target: Literal["divide", "stand"] = "divide") -> FloatArray:
    """``(v / v0)^delta``.

    Args:
        zero_target: For ``v0 = 0``: ``"divide"`` (the reference: divide by zero) or
            ``"stand"`` (ratio 1 at standstill, full braking for any motion).
    """
    if zero_target == "divide" or np.all(np.asarray(v0) > 0):
        return np.asarray((v / v0) ** exponent)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = np.where(np.asarray(v0) > 0, v / v0, np.where(np.asarray(v) == 0, 1.0, np.inf))
        return np.asarray(ratio**exponent)


def idm_interaction_term(v: ArrayLike, v_lead: ArrayLike, gap: ArrayLike, s0: ArrayLike,
                         headway: ArrayLike, a: ArrayLike, b: ArrayLike,
                         clamp: GapClamp = "none",
                         gap_floor: Literal["s0"] | float = "s0") -> FloatArray:
    """The interaction term ``(s* / s)^2``, ``s = max(gap, floor)``.

    Args:
        gap_floor: ``"s0"`` (nuPlan: ``s = max(gap, s0)``) or a distance [m].
    """
    s_star = idm_desired_gap(v, v_lead, s0, headway, a, b, clamp)
    s = np.maximum(gap, s0 if gap_floor == "s0" else gap_floor)
    return np.asarray((s_star / s) ** 2)


def idm_acceleration(v: ArrayLike, v_lead: ArrayLike, gap: ArrayLike, v0: ArrayLike,
                     s0: ArrayLike, headway: ArrayLike, a: ArrayLike, b: ArrayLike,
                     exponent: float, *, clamp: GapClamp = "none",
                     gap_floor: Literal["s0"] | float = "s0",
                     zero_target: Literal["divide", "stand"] = "divide") -> FloatArray:
    """IDM's acceleration ``a (1 - (v / v0)^delta - (s* / s)^2)`` [m/s^2], unclipped.

    Args:
        v: Speed. v_lead: The leader's speed along the heading. gap: Distance to it.
        v0: Free-road target speed. s0: Minimum gap. headway: ``T``. a: Maximum
            acceleration. b: Comfortable deceleration. exponent: ``delta``.
        clamp: How ``s*`` is kept from going negative (:data:`GapClamp`).
        gap_floor: ``"s0"`` (nuPlan: ``s = max(gap, s0)``) or a distance [m].
        zero_target: The ``v0 = 0`` rule (:func:`idm_free_road_term`).
    """
    s_star = idm_desired_gap(v, v_lead, s0, headway, a, b, clamp)
    s = np.maximum(gap, s0 if gap_floor == "s0" else gap_floor)
    free = idm_free_road_term(v, v0, exponent, zero_target)
    return np.asarray(a * (1.0 - free - (s_star / s) ** 2))


def idm_acceleration_scalar(v: float, v_lead: float, gap: float, v0: float, s0: float,
                            headway: float, a: float, b: float, exponent: float, *,
                            clamp: GapClamp = "none", gap_floor: Literal["s0"] | float = "s0",
                            zero_target: Literal["divide", "stand"] = "divide") -> float:
    """:func:`idm_acceleration` for one vehicle in plain floats (hot scalar loops; the same
    operations in the same order, so the results are bit-identical)."""
    if clamp == "dynamic":
        s_star = s0 + max(v * headway + v * (v - v_lead) / (2.0 * math.sqrt(a * b)), 0.0)
    else:
        s_star = s0 + v * headway + v * (v - v_lead) / (2.0 * math.sqrt(a * b))
        if clamp == "total":
            s_star = max(s_star, 0.0)
    s = max(gap, s0 if gap_floor == "s0" else gap_floor)
    if v0 > 0 or zero_target == "divide":
        ratio = v / v0
    else:
        ratio = 1.0 if v == 0 else math.inf
    free = ratio**exponent if math.isfinite(ratio) else math.inf
    return a * (1.0 - free - (s_star / s) ** 2)
