"""Non-reactive observations: every tracked object replayed from the log (nuPlan's
``TracksObservation``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from llm_assist.sim.agents.base import AgentsModel
from llm_assist.world.scenario import Observation, Scenario, Tracks

FloatArray = npt.NDArray[np.float64]


class LogReplayAgents(AgentsModel):
    """The logged objects of the current iteration, whatever the ego does."""

    name = "log_replay"

    def __init__(self) -> None:
        self._scenario: Scenario | None = None
        self._iteration = 0
        self._cache: dict[int, Observation] = {}

    def reset(self, scenario: Scenario) -> None:
        """Start at iteration 0 of ``scenario``."""
        self._scenario = scenario
        self._iteration = 0
        self._cache = {}

    def _require(self) -> Scenario:
        if self._scenario is None:
            raise RuntimeError("LogReplayAgents.reset(scenario) must be called first")
        return self._scenario

    def observation(self) -> Observation:
        """Logged objects at the current iteration."""
        obs = self._cache.get(self._iteration)
        if obs is None:
            obs = self._require().observation(self._iteration)
            self._cache[self._iteration] = obs
        return obs

    def update(self, iteration: int, next_iteration: int, ego_state: FloatArray) -> None:
        """Move to ``next_iteration`` (the ego is ignored)."""
        del iteration, ego_state
        self._iteration = next_iteration

    def tracks(self, num_samples: int) -> Tracks:
        """The log's tracks over iterations ``0 .. num_samples - 1`` (objects never seen there are
        dropped)."""
        s = self._require()
        lo = s.num_history
        valid = s.tracks.valid[lo : lo + num_samples]
        keep = np.flatnonzero(valid.any(axis=0))
        return Tracks(
            tuple(s.tracks.tokens[i] for i in keep),
            s.tracks.types[keep].copy(),
            s.tracks.states[lo : lo + num_samples][:, keep].copy(),
            valid[:, keep].copy(),
        )
