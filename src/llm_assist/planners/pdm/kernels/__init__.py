"""Compiled kernels of PDM-Closed (numba), one module per stage.

Each kernel is a loop-by-loop transcription of a numpy reference function in the stage's module
(``simulation``, ``proposals``, ``scorer``); callers pick the path with
:func:`llm_assist.core.jit.compiled_enabled`. Results agree with the reference to rounding
(``tests/planners/pdm/test_kernels.py``).
"""

DEDUPLICATE = True
"""Where a stage is computed row by row, rows with bitwise-equal inputs (a sweep's policies
often coincide) are computed once and copied: the lead searches of the rollout, the pose fill,
the tracking after the velocity fit's product. False computes every row (the tests compare the
two bit for bit)."""
