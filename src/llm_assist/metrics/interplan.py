"""interPlan-style extra metrics: did the ego get past the obstacle, did it reach the goal lane.

Optional: reported beside the nuPlan score (a row's ``details["interplan"]``), never inside it.
A scenario opts in through ``metadata["interplan"]`` (written by the ``interplan`` suite):

* ``pass_xy``: a point the ego must get past (the far end of a construction zone, the front of
  a stopped vehicle, a jaywalker's crossing line). Passed when the ego's final rear axle lies
  beyond it along the expert's path (both projected onto it), and the run had no at-fault
  collision (when that is known).
* ``goal_lanes``: lanes the ego must end in (the goal in the neighbouring lane). Reached when
  the final rear-axle point lies in one of them (and no at-fault collision, as above).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from llm_assist.core.path import Path
from llm_assist.world.scenario import Scenario

__all__ = ["PASS_MARGIN_M", "interplan_metrics"]

PASS_MARGIN_M = 1.0
"""The ego's rear axle must be this far beyond the point along the expert's path."""


def interplan_metrics(scenario: Scenario, ego_states: npt.NDArray[np.float64],
                      collision_free: bool | None = None) -> dict[str, float]:
    """The extra metrics a scenario asks for (empty when it asks for none).

    Args:
        scenario: The scenario (its ``metadata["interplan"]``).
        ego_states: ``(H, 11)`` simulated ego states (``EgoIndex``, rear axle).
        collision_free: Whether the run had no at-fault collision (None: not checked).

    Returns:
        ``{metric name: 0.0 or 1.0}``.
    """
    spec: Mapping[str, Any] = scenario.metadata.get("interplan") or {}
    if not spec or len(ego_states) == 0:
        return {}
    out: dict[str, float] = {}
    final = np.asarray(ego_states[-1, :2], dtype=np.float64)
    name = str(spec.get("metric", ""))
    if "pass_xy" in spec and name:
        expert = Path(_dedupe(scenario.ego_states[:, :2]))
        s_ego = float(expert.project(final))
        s_pass = float(expert.project(np.asarray(spec["pass_xy"], dtype=np.float64)))
        ok = s_ego >= s_pass + PASS_MARGIN_M and collision_free is not False
        out[name] = float(ok)
    if "goal_lanes" in spec:
        pt = shapely.Point(float(final[0]), float(final[1]))
        lanes = [scenario.map.lanes[i] for i in spec["goal_lanes"] if i in scenario.map.lanes]
        reached = any(lane.polygon.covers(pt) for lane in lanes)
        out["reached_goal_lane"] = float(reached and collision_free is not False)
    return out


def _dedupe(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Drop repeated points (a standing expert) so the path has no zero-length segments."""
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-3])
    out = xy[keep]
    if len(out) < 2:  # an expert that never moves: a 1 cm stub along its heading
        out = np.vstack([out[:1], out[:1] + [0.01, 0.0]])
    return np.asarray(out, dtype=np.float64)
