"""Scenarios: the built-in procedural suite (``builtin``) and importers of external formats.

>>> from llm_assist.scenarios import generate_scenario
>>> s = generate_scenario("following_lane_with_lead", index=0, seed=0)
>>> s.num_samples
170
"""

from llm_assist.scenarios.builtin.suite import (
    ALL_TYPES,
    GENERATOR_VERSION,
    HARD_TYPES,
    INTERPLAN_TYPES,
    SCENARIO_TYPES,
    SUITES,
    GenerationError,
    builtin_suite_dir,
    generate_scenario,
    generate_suite,
    scenario_token,
    suite_plan,
    suite_types,
    write_suite,
)

__all__ = [
    "ALL_TYPES",
    "GENERATOR_VERSION",
    "HARD_TYPES",
    "INTERPLAN_TYPES",
    "SCENARIO_TYPES",
    "SUITES",
    "GenerationError",
    "builtin_suite_dir",
    "generate_scenario",
    "generate_suite",
    "scenario_token",
    "suite_plan",
    "suite_types",
    "write_suite",
]
