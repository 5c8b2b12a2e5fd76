"""Garbage-collector housekeeping for processes that run many scenarios (pool and Ray workers,
the ``simulate`` loop)."""

from __future__ import annotations

import gc

__all__ = ["freeze_long_lived"]

_state = {"frozen": False}


def freeze_long_lived() -> bool:
    """Collect once, then move every surviving object into the collector's permanent generation.

    Call it after a process's first scenario, when what lives on (modules, loaded numba kernels,
    map indices) is built. PDM-Closed collects at every ``initialize`` (as the reference does),
    and a full collection traverses every tracked object: ~90,000 of them in a worker after one
    scenario, ~40-80 ms a scenario of ~0.75 s CPU. Frozen objects are still freed by reference
    counting; only a reference cycle among them that became garbage later would stay (at most
    the objects alive at this one call). Returns False after the first call (nothing done).
    """
    if _state["frozen"]:
        return False
    gc.collect()
    gc.freeze()
    _state["frozen"] = True
    return True
