"""Compiled kernels of PDM-Closed (numba), one module per stage.

Each kernel is a loop-by-loop transcription of a numpy reference function in the stage's module
(``simulation``, ``proposals``, ``scorer``); callers pick the path with
:func:`llm_assist.core.jit.compiled_enabled`. Results agree with the reference to rounding
(``tests/planners/pdm/test_kernels.py``).
"""
