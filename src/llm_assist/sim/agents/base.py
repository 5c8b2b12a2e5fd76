"""The interface of the simulator's observation models (the other road users)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import numpy.typing as npt

from llm_assist.world.scenario import Observation, Scenario, Tracks

FloatArray = npt.NDArray[np.float64]


class AgentsModel(ABC):
    """Produces the observation at each iteration and advances it (nuPlan's
    ``AbstractObservation``).

    Protocol, as nuPlan's simulation loop: ``reset(scenario)``; read ``observation()`` for
    iteration 0; then for each step ``update(i, i + 1, ego_state_i)`` followed by ``observation()``.
    """

    name: str = "agents"

    @abstractmethod
    def reset(self, scenario: Scenario) -> None:
        """Start over on a scenario at iteration 0."""

    @abstractmethod
    def observation(self) -> Observation:
        """The observed objects at the current iteration."""

    @abstractmethod
    def update(self, iteration: int, next_iteration: int, ego_state: FloatArray) -> None:
        """Advance from ``iteration`` to ``next_iteration``; ``ego_state`` is the ego at
        ``iteration`` (``(11,)``, rear axle), as nuPlan hands it to the observation."""

    @abstractmethod
    def tracks(self, num_samples: int) -> Tracks:
        """Observations of iterations ``0 .. num_samples - 1`` as one ``Tracks`` (union of tokens)."""
