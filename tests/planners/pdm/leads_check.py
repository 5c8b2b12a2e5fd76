"""Shared check of the corridor lead candidates: the compiled path against the numpy one."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from llm_assist.core.jit import numpy_reference
from llm_assist.planners.pdm import FAITHFUL
from llm_assist.planners.pdm.corridor_leads import CorridorLeads


def compare_candidates(leads: Callable[[], CorridorLeads], num_paths: int) -> tuple[int, int]:
    """Candidates of every path at every lead-search step, compiled and numpy, must be equal.

    Returns:
        ``(boxes found, red lights found)`` over all paths and steps.
    """
    fast, ref = leads(), leads()
    rate = FAITHFUL.idm.leading_agent_update_rate
    steps = [t for t in range(1, FAITHFUL.sampling.trajectory_num_poses + 1) if t % rate == 0]
    found = red_found = 0
    for p in range(num_paths):
        for t in steps:
            a = fast.candidates(p, t)
            with numpy_reference():
                b = ref.candidates(p, t)
            np.testing.assert_array_equal(a.box_idx, b.box_idx)
            np.testing.assert_array_equal(a.red_idx, b.red_idx)
            np.testing.assert_array_equal(a.progress, b.progress)
            found += len(a.box_idx)
            red_found += int(np.count_nonzero(a.red_idx >= 0))
    return found, red_found
