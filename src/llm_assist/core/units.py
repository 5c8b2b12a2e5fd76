"""SI units and the time base shared by the whole stack.

Everything is SI: metres, seconds, radians, m/s, m/s^2. Timestamps are integer microseconds
(``*_us``) as in nuPlan. Names carry the unit as a suffix where the type does not.
"""

from __future__ import annotations

US_PER_S: int = 1_000_000
"""Microseconds per second."""

DT_S: float = 0.1
"""Simulation and log sampling interval [s] (10 Hz, as nuPlan)."""

DT_US: int = 100_000
"""Sampling interval in microseconds."""

SCENARIO_DURATION_S: float = 15.0
"""Default scenario length [s]."""

NUM_ITERATIONS: int = 150
"""Default number of scenario iterations (15 s at 0.1 s)."""

HISTORY_S: float = 2.0
"""Logged history before iteration 0 [s] (the planner's input buffer)."""

NUM_HISTORY_SAMPLES: int = 20
"""History samples before iteration 0 (2 s at 0.1 s)."""

KMH_TO_MPS: float = 1.0 / 3.6
"""Multiply km/h by this to get m/s."""

MPH_TO_MPS: float = 0.44704
"""Multiply mph by this to get m/s."""


def seconds_to_us(t_s: float) -> int:
    """Convert seconds to integer microseconds (rounded)."""
    return round(t_s * US_PER_S)


def us_to_seconds(t_us: int) -> float:
    """Convert integer microseconds to seconds."""
    return t_us / US_PER_S
