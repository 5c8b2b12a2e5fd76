"""Simulation history: every step of one closed-loop run, the input to metrics and rendering.

Arrays cover the ``H`` simulated samples (iterations 0 .. H-1; a 150-iteration scenario gives
H = 149, as nuPlan never computes the last iteration's plan). The on-disk format is documented in
``docs/formats.md`` (``llm-assist-history``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.world.scenario import Observation, Tracks, TrafficLights

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SimulationHistory:
    """The record of one run.

    Attributes:
        scenario_token: Token of the simulated scenario.
        scenario_type: Its type.
        planner_name: Name of the planner.
        mode: ``"nonreactive"`` or ``"reactive"``.
        time_us: ``(H,)`` int64 timestamps.
        ego_states: ``(H, 11)`` simulated ego (``EgoIndex``, rear axle, body-frame velocities).
        tracks: Observed objects per sample (tokens are the union over the run).
        traffic_lights: Traffic lights per sample.
        trajectories: Planned trajectory per sample, ``(K_i, 11)`` states each (rear axle).
        trajectory_time_us: Timestamps of each planned trajectory ``(K_i,)``.
        planner_runtime_s: ``(H,)`` wall time of each planner call.
        planner_reports: Per-sample JSON-safe planner details (empty dicts if none).
        error: Why the run stopped early, or None.
        metadata: Free-form JSON-safe details (versions, seeds, config).
    """

    scenario_token: str
    scenario_type: str
    planner_name: str
    mode: str
    time_us: npt.NDArray[np.int64]
    ego_states: FloatArray
    tracks: Tracks
    traffic_lights: TrafficLights
    trajectories: tuple[FloatArray, ...]
    trajectory_time_us: tuple[npt.NDArray[np.int64], ...]
    planner_runtime_s: FloatArray
    planner_reports: tuple[Mapping[str, Any], ...] = ()
    error: str | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        """H, the number of simulated samples."""
        return len(self.time_us)

    def observation(self, index: int) -> Observation:
        """Observed objects at sample ``index``."""
        return self.tracks.observation(index)
