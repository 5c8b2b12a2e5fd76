"""The evaluation context: one history, its scenario and everything metrics share.

nuPlan's metric engine passes intermediate results between metric objects (the lane-change
metric caches the driven route and the corner routes; the collision metric caches every
collision for TTC). Here they are lazily computed, cached properties of one context object, and
metric results themselves are cached by name, so each is computed at most once per scenario.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import numpy.typing as npt

from llm_assist.core.indices import EgoIndex
from llm_assist.metrics import registry
from llm_assist.metrics.collisions import Collision, find_collisions
from llm_assist.metrics.config import CLOSED_LOOP, MetricsConfig
from llm_assist.metrics.kinematics import EgoKinematics
from llm_assist.metrics.result import MetricResult
from llm_assist.metrics.route import (
    CornersEntry,
    LaneChange,
    MapQueries,
    RouteEntry,
    common_or_connected_per_sample,
    extract_corners_route,
    find_lane_changes,
    get_route,
    map_queries,
)
from llm_assist.sim.history import SimulationHistory
from llm_assist.world.scenario import Scenario

MIN_HISTORY_SAMPLES = 4
"""Shortest history the metrics accept (the cubic yaw-acceleration fit needs 4 samples)."""


class EvaluationError(ValueError):
    """A history / scenario pair that cannot be evaluated (with the reason)."""


class EvaluationContext:
    """Inputs and shared intermediates of one scenario evaluation.

    Args:
        history: The evaluated run (H samples).
        scenario: Its scenario (map, expert).
        config: Metric parameters.
    """

    def __init__(self, history: SimulationHistory, scenario: Scenario,
                 config: MetricsConfig = CLOSED_LOOP) -> None:
        _validate(history, scenario)
        self.history = history
        self.scenario = scenario
        self.config = config
        self._results: dict[str, MetricResult] = {}
        self._in_progress: set[str] = set()

    # --------------------------------------------------------------------------- results
    def result(self, name: str) -> MetricResult:
        """The named metric's result on this scenario (computed once)."""
        if name in self._results:
            return self._results[name]
        if name in self._in_progress:
            raise RuntimeError(f"metric dependency cycle through {name!r}")
        self._in_progress.add(name)
        try:
            res = registry.get(name).compute(self)
        finally:
            self._in_progress.discard(name)
        self._results[name] = res
        return res

    # ------------------------------------------------------------------------------ inputs
    @property
    def time_us(self) -> npt.NDArray[np.int64]:
        """``(H,)`` history timestamps."""
        return self.history.time_us

    @cached_property
    def queries(self) -> MapQueries:
        """Cached map lookups."""
        return map_queries(self.scenario.map)

    @cached_property
    def ego(self) -> EgoKinematics:
        """Kinematics of the evaluated ego."""
        return EgoKinematics(np.asarray(self.history.ego_states, dtype=np.float64),
                             np.asarray(self.history.time_us, dtype=np.int64),
                             self.scenario.vehicle)

    @cached_property
    def expert(self) -> EgoKinematics:
        """Kinematics of the logged expert over the scenario iterations."""
        n0 = self.scenario.num_history
        return EgoKinematics(np.asarray(self.scenario.expert_iterations, dtype=np.float64),
                             np.asarray(self.scenario.time_us[n0:], dtype=np.int64),
                             self.scenario.vehicle)

    # ---------------------------------------------------------------- shared intermediates
    @cached_property
    def ego_driven_route(self) -> list[RouteEntry]:
        """Lanes / connectors under the ego centre per sample (nuPlan's ``ego_driven_route``)."""
        return get_route(self.queries, self.ego.center[:, :2])

    @cached_property
    def corners_route(self) -> list[CornersEntry]:
        """Lanes / connectors of each footprint corner per sample."""
        return extract_corners_route(self.queries, self.ego.corners,
                                     seed_index=self.config.corners_seed_index)

    @cached_property
    def common_or_connected(self) -> list[frozenset[str] | None]:
        """Per sample: the corners' common or connected lanes (empty: off-lane; None: straddling)."""
        return common_or_connected_per_sample(self.queries, self.corners_route)

    @cached_property
    def in_common_lane(self) -> npt.NDArray[np.bool_]:
        """``(H,)`` sample is in nuPlan's ``timestamps_in_common_or_connected_route_objs``."""
        return np.array([bool(c) for c in self.common_or_connected], dtype=bool)

    @cached_property
    def lane_changes(self) -> list[LaneChange]:
        """Lane changes of the ego."""
        return find_lane_changes(self.queries, self.time_us, self.common_or_connected)

    @cached_property
    def collisions(self) -> list[Collision]:
        """Every ego collision (at fault or not), in time order."""
        return find_collisions(self.ego, self.history.tracks, self.in_common_lane,
                               self.config.stopped_speed_threshold_mps)

    @cached_property
    def at_fault_indices(self) -> frozenset[int]:
        """History samples with an at-fault collision."""
        return frozenset(c.index for c in self.collisions if c.at_fault)


def _validate(history: SimulationHistory, scenario: Scenario) -> None:
    h = history.num_samples
    if h < MIN_HISTORY_SAMPLES:
        raise EvaluationError(f"history of {history.scenario_token!r} has {h} samples; the metrics "
                              f"need at least {MIN_HISTORY_SAMPLES}")
    states = np.asarray(history.ego_states)
    if states.shape != (h, len(EgoIndex)):
        raise EvaluationError(f"history ego_states must have shape ({h}, {len(EgoIndex)}), "
                              f"got {states.shape}")
    if not np.all(np.isfinite(states)):
        raise EvaluationError("history ego_states contain non-finite values")
    if np.any(np.diff(history.time_us) <= 0):
        raise EvaluationError("history timestamps must be strictly increasing")
    if history.tracks.states.shape[0] != h:
        raise EvaluationError(f"history tracks cover {history.tracks.states.shape[0]} samples, "
                              f"ego {h}")
    if scenario.num_iterations < 2:
        raise EvaluationError("scenario has fewer than 2 expert iterations")
    if history.scenario_token and scenario.token and history.scenario_token != scenario.token:
        raise EvaluationError(f"history is of scenario {history.scenario_token!r}, "
                              f"not {scenario.token!r}")
