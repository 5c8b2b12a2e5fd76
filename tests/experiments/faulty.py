"""Real planners that fail hard in one scenario: abort, segfault or hang (crash isolation).

They drive like the IDM baseline everywhere else. They declare ``requires_scenario`` only to
learn the scenario token; they never read the future.
"""

from __future__ import annotations

import ctypes
import os
import time
from typing import ClassVar

from llm_assist.planners.baselines import IDMPlanner
from llm_assist.sim.planner import PlannerInitialization, PlannerInput, Trajectory
from llm_assist.world.scenario import Scenario


class FaultyPlanner(IDMPlanner):
    """IDM that aborts (``SIGABRT``), segfaults (``SIGSEGV``), hangs or raises at
    ``at_iteration`` of the scenario named by ``abort_on`` / ``segv_on`` / ``hang_on`` /
    ``raise_on``."""

    name = "faulty"
    requires_scenario: ClassVar[bool] = True

    def __init__(self, abort_on: str = "", segv_on: str = "", hang_on: str = "",
                 raise_on: str = "", at_iteration: int = 3) -> None:
        super().__init__()
        self.abort_on, self.segv_on, self.hang_on = abort_on, segv_on, hang_on
        self.raise_on = raise_on
        self.at_iteration = at_iteration
        self._token = ""

    def initialize(self, initialization: PlannerInitialization,
                   scenario: Scenario | None = None) -> None:
        self._token = scenario.token if scenario is not None else ""
        super().initialize(initialization, None)

    def compute_planner_trajectory(self, planner_input: PlannerInput) -> Trajectory:
        if planner_input.iteration == self.at_iteration:
            if self._token == self.abort_on:
                os.abort()
            if self._token == self.segv_on:
                ctypes.string_at(0)  # reads address 0: SIGSEGV
            if self._token == self.hang_on:
                while True:
                    time.sleep(1.0)
            if self._token == self.raise_on:
                raise RuntimeError(f"raise_on {self._token}")
        return super().compute_planner_trajectory(planner_input)
