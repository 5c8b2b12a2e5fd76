"""Scenario model: map, mission, logged expert ego, tracked objects and traffic lights.

Time axis: ``T = num_history + num_iterations`` samples at ``dt_s`` (0.1 s). Index
``num_history`` is iteration 0 (the start of the closed-loop simulation); the samples before it
are the 2 s of logged history the planner's input buffer starts with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import AgentIndex, EgoIndex, ObjectType, TrafficLightStatus
from llm_assist.core.units import DT_S, DT_US, NUM_HISTORY_SAMPLES
from llm_assist.core.vehicle import PACIFICA, VehicleParameters
from llm_assist.world.map import Map

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Observation:
    """The tracked objects seen at one time step (only valid ones).

    Attributes:
        tokens: Track tokens ``(K,)``; stable per object across steps.
        types: ``ObjectType`` codes ``(K,)`` int8.
        states: ``(K, 7)`` indexed by ``AgentIndex`` (box centre, map-frame velocity).
    """

    tokens: tuple[str, ...]
    types: npt.NDArray[np.int8]
    states: FloatArray

    def __len__(self) -> int:
        return len(self.tokens)

    @staticmethod
    def empty() -> Observation:
        """An observation with no objects."""
        return Observation((), np.zeros(0, np.int8), np.zeros((0, len(AgentIndex))))

    def agents_mask(self) -> npt.NDArray[np.bool_]:
        """Boolean ``(K,)``: vehicles, pedestrians and bicycles."""
        return self.types <= ObjectType.BICYCLE


@dataclass(frozen=True, eq=False)
class Tracks:
    """Every tracked object over the scenario's time axis, as arrays with a validity mask.

    Attributes:
        tokens: ``(N,)`` track tokens.
        types: ``(N,)`` int8 ``ObjectType`` codes.
        states: ``(T, N, 7)`` float64 indexed by ``AgentIndex``; undefined where not valid.
        valid: ``(T, N)`` bool: the object is observed at that sample.
    """

    tokens: tuple[str, ...]
    types: npt.NDArray[np.int8]
    states: FloatArray
    valid: npt.NDArray[np.bool_]

    def __post_init__(self) -> None:
        n = len(self.tokens)
        if len(set(self.tokens)) != n:
            raise ValueError("track tokens must be unique")
        if self.types.shape != (n,):
            raise ValueError(f"types must have shape ({n},), got {self.types.shape}")
        if self.states.ndim != 3 or self.states.shape[1:] != (n, len(AgentIndex)):
            raise ValueError(f"states must have shape (T, {n}, {len(AgentIndex)})")
        if self.valid.shape != self.states.shape[:2]:
            raise ValueError("valid must have shape (T, N) like states")
        if n and (self.types.min() < 0 or self.types.max() >= len(ObjectType)):
            raise ValueError("types contain an unknown ObjectType code")
        if not np.all(np.isfinite(self.states[self.valid])):
            raise ValueError("valid track states must be finite")

    @staticmethod
    def empty(num_samples: int) -> Tracks:
        """No objects over ``num_samples`` samples."""
        return Tracks(
            (),
            np.zeros(0, np.int8),
            np.zeros((num_samples, 0, len(AgentIndex))),
            np.zeros((num_samples, 0), bool),
        )

    @property
    def num_tracks(self) -> int:
        """Number of tracks N."""
        return len(self.tokens)

    def observation(self, index: int) -> Observation:
        """The valid objects at time index ``index``."""
        mask = self.valid[index]
        sel = np.flatnonzero(mask)
        return Observation(
            tuple(self.tokens[i] for i in sel), self.types[sel], self.states[index, sel].copy()
        )


@dataclass(frozen=True, eq=False)
class TrafficLights:
    """Traffic light status per controlled lane connector over the time axis.

    Attributes:
        connector_ids: ``(M,)`` lane connector ids.
        status: ``(T, M)`` int8 ``TrafficLightStatus`` codes (UNKNOWN where not reported).
    """

    connector_ids: tuple[str, ...]
    status: npt.NDArray[np.int8]

    @staticmethod
    def empty(num_samples: int) -> TrafficLights:
        """No lights."""
        return TrafficLights((), np.zeros((num_samples, 0), np.int8))

    def at(self, index: int) -> dict[str, TrafficLightStatus]:
        """Status per connector id at one time index (UNKNOWN entries left out)."""
        row = self.status[index]
        return {
            cid: TrafficLightStatus(int(s))
            for cid, s in zip(self.connector_ids, row, strict=True)
            if s != TrafficLightStatus.UNKNOWN
        }

    def red_at(self, index: int) -> list[str]:
        """Ids of connectors with a red light at one time index."""
        row = self.status[index]
        return [c for c, s in zip(self.connector_ids, row, strict=True) if s == TrafficLightStatus.RED]


@dataclass(frozen=True, eq=False)
class Scenario:
    """One driving scenario: everything a closed-loop simulation and its metrics need.

    Attributes:
        token: Unique id of the scenario.
        scenario_type: nuPlan-style scenario type name.
        log_name: Source log (or generator) name.
        map: The semantic map.
        route_roadblock_ids: Mission route, ordered roadblock / roadblock-connector ids.
        mission_goal: Goal rear-axle pose ``(3,)``.
        time_us: ``(T,)`` int64 timestamps [us], strictly increasing.
        ego_states: ``(T, 11)`` logged expert ego, indexed by ``EgoIndex`` (rear axle).
        tracks: Tracked objects over the same time axis.
        traffic_lights: Traffic lights over the same time axis.
        num_history: Samples before iteration 0 (20 = 2 s by default).
        vehicle: Ego vehicle parameters.
        metadata: Free-form JSON-safe details (seed, generator, difficulty, source, ...).
    """

    token: str
    scenario_type: str
    log_name: str
    map: Map
    route_roadblock_ids: tuple[str, ...]
    mission_goal: FloatArray
    time_us: npt.NDArray[np.int64]
    ego_states: FloatArray
    tracks: Tracks
    traffic_lights: TrafficLights
    num_history: int = NUM_HISTORY_SAMPLES
    vehicle: VehicleParameters = PACIFICA
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = len(self.time_us)
        if t < self.num_history + 2:
            raise ValueError(f"scenario {self.token}: needs at least {self.num_history + 2} samples")
        if np.any(np.diff(self.time_us) <= 0):
            raise ValueError(f"scenario {self.token}: time_us must be strictly increasing")
        if self.ego_states.shape != (t, len(EgoIndex)):
            raise ValueError(f"scenario {self.token}: ego_states must have shape ({t}, 11)")
        if not np.all(np.isfinite(self.ego_states)):
            raise ValueError(f"scenario {self.token}: ego_states must be finite")
        if self.tracks.states.shape[0] != t or self.traffic_lights.status.shape[0] != t:
            raise ValueError(f"scenario {self.token}: tracks / lights must cover all {t} samples")
        if self.mission_goal.shape != (3,) or not np.all(np.isfinite(self.mission_goal)):
            raise ValueError(f"scenario {self.token}: mission_goal must be 3 finite numbers")
        for rb in self.route_roadblock_ids:
            if rb not in self.map.roadblocks:
                raise ValueError(f"scenario {self.token}: route references unknown roadblock {rb!r}")

    @property
    def num_samples(self) -> int:
        """Length T of the time axis (history + iterations)."""
        return len(self.time_us)

    @property
    def num_iterations(self) -> int:
        """Closed-loop iterations (150 for a 15 s scenario)."""
        return self.num_samples - self.num_history

    @property
    def dt_s(self) -> float:
        """Sampling interval [s]."""
        return float(np.median(np.diff(self.time_us))) / 1e6 if self.num_samples > 1 else DT_S

    def index(self, iteration: int) -> int:
        """Time index of an iteration (iteration 0 -> ``num_history``)."""
        if not -self.num_history <= iteration < self.num_iterations:
            raise IndexError(f"iteration {iteration} outside the scenario")
        return self.num_history + iteration

    @cached_property
    def expert_iterations(self) -> FloatArray:
        """Expert ego states over the iterations only ``(num_iterations, 11)``."""
        return self.ego_states[self.num_history :]

    @property
    def initial_ego_state(self) -> FloatArray:
        """The logged ego state at iteration 0 ``(11,)``."""
        return self.ego_states[self.num_history].copy()

    def observation(self, iteration: int) -> Observation:
        """Logged tracked objects at an iteration."""
        return self.tracks.observation(self.index(iteration))


def uniform_time_axis(num_samples: int, t0_us: int = 0) -> npt.NDArray[np.int64]:
    """Timestamps for ``num_samples`` samples at 0.1 s starting at ``t0_us``."""
    return t0_us + DT_US * np.arange(num_samples, dtype=np.int64)
