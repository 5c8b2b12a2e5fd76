"""Closed-loop simulation: planner interface, simulator, controller, agents, history, observers.

Public names are imported lazily (``from llm_assist.sim import run_simulation`` works), so that
``llm_assist.sim.planner`` stays cheap to import for planners. See ``docs/simulator.md``.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Simulator": "llm_assist.sim.simulator",
    "SimulationResult": "llm_assist.sim.simulator",
    "run_simulation": "llm_assist.sim.simulator",
    "SimConfig": "llm_assist.sim.config",
    "SimMode": "llm_assist.sim.config",
    "ControllerKind": "llm_assist.sim.config",
    "IDMAgentsConfig": "llm_assist.sim.config",
    "CLOSED_LOOP_NONREACTIVE": "llm_assist.sim.config",
    "CLOSED_LOOP_REACTIVE": "llm_assist.sim.config",
    "LQRConfig": "llm_assist.sim.controller",
    "BicycleConfig": "llm_assist.sim.controller",
    "TwoStageController": "llm_assist.sim.controller",
    "PerfectTrackingController": "llm_assist.sim.controller",
    "IDMAgents": "llm_assist.sim.agents.idm",
    "LogReplayAgents": "llm_assist.sim.agents.log_replay",
    "SimObserver": "llm_assist.sim.observers",
    "HistoryWriter": "llm_assist.sim.observers",
    "SimulationHistory": "llm_assist.sim.history",
    "save_history": "llm_assist.sim.history",
    "load_history": "llm_assist.sim.history",
    "load_history_scenario": "llm_assist.sim.history",
    "Planner": "llm_assist.sim.planner",
    "PlannerInitialization": "llm_assist.sim.planner",
    "PlannerInput": "llm_assist.sim.planner",
    "Trajectory": "llm_assist.sim.planner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'llm_assist.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
