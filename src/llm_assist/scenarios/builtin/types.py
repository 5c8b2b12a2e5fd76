"""One generator per scenario type: each draws a plan (``compose.Spec``) from a numpy Generator.

The 14 Val14 types carry their nuPlan names; the hard long-tail set (``hard_*``) is modelled on
the qualitative cases of the LLM-Assist paper. A generator only uses the Generator it is given,
so a scenario is a pure function of (seed, type, index). Times are seconds from the first
sample (iteration 0 is at ``T0_S`` = 2 s); arc lengths are metres along a vehicle's path.
"""

from __future__ import annotations

# The generator modules register their types on import.
from llm_assist.scenarios.builtin import (  # noqa: F401
    gen_hard,
    gen_junction,
    gen_road,
)
from llm_assist.scenarios.builtin.gen_kit import GENERATORS, HARD, Generator

__all__ = ["GENERATORS", "HARD", "Generator"]
