"""core.idm: the one IDM acceleration, its flags, and its scalar twin (bit-identical)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from llm_assist.core.idm import (
    idm_acceleration,
    idm_acceleration_scalar,
    idm_desired_gap,
    idm_interaction_term,
)

RNG = np.random.default_rng(7)
N = 500
V, VL = RNG.uniform(0, 20, N), RNG.uniform(0, 25, N)
GAP, V0 = RNG.uniform(-1, 60, N), RNG.uniform(0, 20, N)
V0[:20] = 0.0
V[:10] = 0.0
S0, T, A, B = 2.0, 1.5, 1.0, 3.0


def test_free_road_and_standing_leader() -> None:
    assert idm_acceleration(0.0, 0.0, 1e9, 10.0, S0, T, A, B, 4.0) == pytest.approx(A)
    assert idm_acceleration(10.0, 0.0, 1e9, 10.0, S0, T, A, B, 4.0) == pytest.approx(0.0)
    # At the minimum gap behind a standing leader a standing vehicle brakes with -a.
    assert idm_acceleration(0.0, 0.0, S0, 10.0, S0, T, A, B, 4.0) == pytest.approx(-0.0 - A + A)


def test_clamp_modes() -> None:
    fast_leader = idm_desired_gap(10.0, 30.0, S0, T, A, B)
    assert fast_leader < 0  # the reference lets a faster leader pull
    assert idm_desired_gap(10.0, 30.0, S0, T, A, B, "total") == 0.0
    assert idm_desired_gap(10.0, 30.0, S0, T, A, B, "dynamic") == S0
    assert idm_interaction_term(1.0, 1.0, 0.0, S0, T, A, B, gap_floor=0.05) == pytest.approx(
        ((S0 + T) / 0.05) ** 2)


@pytest.mark.parametrize("clamp", ["none", "total", "dynamic"])
@pytest.mark.parametrize("floor", ["s0", 0.1])
def test_scalar_twin_is_bit_identical(clamp: str, floor: str | float) -> None:
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vec = idm_acceleration(V, VL, GAP, V0, S0, T, A, B, 10.0, clamp=clamp,  # type: ignore[arg-type]
                               gap_floor=floor, zero_target="stand")  # type: ignore[arg-type]
    for i in range(N):
        one = idm_acceleration_scalar(float(V[i]), float(VL[i]), float(GAP[i]), float(V0[i]),
                                      S0, T, A, B, 10.0, clamp=clamp,  # type: ignore[arg-type]
                                      gap_floor=floor, zero_target="stand")  # type: ignore[arg-type]
        assert one == vec[i] or (math.isinf(one) and math.isinf(vec[i])), i
