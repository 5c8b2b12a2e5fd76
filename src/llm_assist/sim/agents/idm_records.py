"""What the reactive IDM agents record: each agent's inputs and result at the last update
(:class:`AgentUpdate`, for tests and debugging) and the observations of every iteration as one
:class:`~llm_assist.world.scenario.Tracks`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex
from llm_assist.world.scenario import Tracks

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AgentUpdate:
    """What one agent was given and became in one update (for tests and debugging).

    Attributes:
        token: The agent's track token.
        lead_id: Occupancy entry taken as the lead (``"ego"``, a track token, ``stop_line_<id>``),
            or None on a free road.
        lead_distance_m: Distance handed to the IDM (free road: path left to go).
        lead_velocity_mps: Lead speed along the agent's heading.
        lead_length_rear_m: Lead rear length handed to the IDM (free road: half the agent length).
        progress_m: Path progress after the update.
        velocity_mps: Path speed after the update.
        target_velocity_mps: Desired speed used by the update.
        route: Lane / connector ids of the route after the update.
    """

    token: str
    lead_id: str | None
    lead_distance_m: float
    lead_velocity_mps: float
    lead_length_rear_m: float
    progress_m: float
    velocity_mps: float
    target_velocity_mps: float
    route: tuple[str, ...]


def recorded_tracks(records: list[tuple[tuple[str, ...], npt.NDArray[np.int8], FloatArray]]
                    ) -> Tracks:
    """The observations ``(tokens, types, states)`` of consecutive iterations as one ``Tracks``
    (union of tokens, in order of first appearance)."""
    order: dict[str, int] = {}
    types: list[int] = []
    for tokens, tps, _ in records:
        for tok, tp in zip(tokens, tps.tolist(), strict=True):
            if tok not in order:
                order[tok] = len(order)
                types.append(tp)
    t, n = len(records), len(order)
    states = np.zeros((t, n, len(AgentIndex)))
    valid = np.zeros((t, n), dtype=bool)
    for k, (tokens, _, st) in enumerate(records):
        cols = np.array([order[tok] for tok in tokens], dtype=np.int64)
        if len(cols):
            states[k, cols] = st
            valid[k, cols] = True
    return Tracks(tuple(order), np.array(types, dtype=np.int8), states, valid)
