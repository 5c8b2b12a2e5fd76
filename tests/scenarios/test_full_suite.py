"""The default suite: 20 per type (280 Val14 + 120 hard) generated with 2 workers."""

from __future__ import annotations

import os
import resource
import time

import pytest

from llm_assist.scenarios import (
    ALL_TYPES,
    HARD_TYPES,
    SCENARIO_TYPES,
    generate_scenario,
    write_suite,
)
from llm_assist.world.files import load_folder, load_scenario, scenario_equal, scenario_to_bytes

BUDGET_S = 120.0
"""Done-when: the default suite in under 2 minutes on 2 cores."""


@pytest.mark.slow
def test_default_suite_generates_fast_reloads_and_is_reproducible(tmp_path) -> None:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    paths = write_suite(tmp_path, per_type=20, seed=0, workers=2)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    n = 20 * (len(SCENARIO_TYPES) + len(HARD_TYPES))
    assert len(paths) == len(set(paths)) == n >= 280 + 6 * 20
    # CPU seconds over two cores: what the wall time is on two otherwise idle cores. (This
    # machine may be shared; the wall time is checked only when it is not overloaded.)
    print(f"\ndefault suite: {n} scenarios, wall {wall:.1f} s, worker CPU {cpu:.1f} s "
          f"({cpu / n:.3f} s per scenario)")
    assert cpu / 2 < BUDGET_S
    if os.getloadavg()[0] < 1.5:
        assert wall < BUDGET_S
    report = load_folder(tmp_path)
    assert not report.errors
    assert sorted(s.scenario_type for s in report.scenarios) == sorted(
        t for t in ALL_TYPES for _ in range(20))
    # Same seed, same bytes; and the files reload to equal objects.
    for name, index in (("changing_lane", 17), ("hard_cross_traffic_running_red", 3),
                        ("stationary_in_traffic", 11)):
        fresh = generate_scenario(name, index, 0)
        path = tmp_path / f"{fresh.token}.scn.npz"
        assert path.read_bytes() == scenario_to_bytes(fresh)
        assert scenario_equal(load_scenario(path), fresh)
