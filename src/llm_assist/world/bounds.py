"""Physical ranges a loaded scenario must respect (checked on load, so a run cannot crash later).

The ranges are generous: they only exclude values no map frame or vehicle produces and that
break the arithmetic downstream (``1e200 ** 2`` overflows to inf in every distance, a negative
speed limit inverts the speed-limit metric).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, EgoIndex

MAX_ABS_COORDINATE_M = 1.0e7
"""|x|, |y| of every map vertex, pose and goal [m] (UTM eastings are < 1e6, northings < 1e7)."""

SPEED_LIMIT_RANGE_MPS = (0.0, 150.0)
"""Lane speed limits [m/s] (null: no limit)."""

VEHICLE_DIMENSION_RANGE_M = (0.0, 100.0)
"""Ego vehicle dimensions [m] (exclusive lower bound)."""

EGO_STATE_BOUNDS: Mapping[EgoIndex, tuple[float, float]] = {
    EgoIndex.X: (-MAX_ABS_COORDINATE_M, MAX_ABS_COORDINATE_M),
    EgoIndex.Y: (-MAX_ABS_COORDINATE_M, MAX_ABS_COORDINATE_M),
    EgoIndex.HEADING: (-1e3, 1e3),
    EgoIndex.VELOCITY_X: (-1e3, 1e3),
    EgoIndex.VELOCITY_Y: (-1e3, 1e3),
    EgoIndex.ACCELERATION_X: (-1e4, 1e4),
    EgoIndex.ACCELERATION_Y: (-1e4, 1e4),
    EgoIndex.STEERING_ANGLE: (-1e2, 1e2),
    EgoIndex.STEERING_RATE: (-1e4, 1e4),
    EgoIndex.ANGULAR_VELOCITY: (-1e3, 1e3),
    EgoIndex.ANGULAR_ACCELERATION: (-1e5, 1e5),
}
"""Ranges of the logged ego state columns (SI units, see ``EgoIndex``)."""

AGENT_STATE_BOUNDS: Mapping[AgentIndex, tuple[float, float]] = {
    AgentIndex.X: (-MAX_ABS_COORDINATE_M, MAX_ABS_COORDINATE_M),
    AgentIndex.Y: (-MAX_ABS_COORDINATE_M, MAX_ABS_COORDINATE_M),
    AgentIndex.HEADING: (-1e3, 1e3),
    AgentIndex.LENGTH: (0.0, 1e3),
    AgentIndex.WIDTH: (0.0, 1e3),
    AgentIndex.VELOCITY_X: (-1e3, 1e3),
    AgentIndex.VELOCITY_Y: (-1e3, 1e3),
}
"""Ranges of the valid tracked-object state columns (see ``AgentIndex``)."""


def first_out_of_range(
    values: npt.NDArray[np.float64], bounds: Mapping[int, tuple[float, float]]
) -> tuple[tuple[int, ...], int, float, tuple[float, float]] | None:
    """The first ``(row index, column, value, range)`` of ``values`` ``(..., C)`` outside
    ``bounds`` (per column), or None when all are inside."""
    for col, (lo, hi) in bounds.items():
        column = values[..., int(col)]
        bad = ~((column >= lo) & (column <= hi))
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            return where, int(col), float(column[where]), (lo, hi)
    return None
