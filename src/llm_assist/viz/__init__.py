"""Visualisation: static top-down drawings of maps, scenarios and runs (matplotlib, Agg)."""

from llm_assist.viz.draw import (
    COLORS,
    draw_ego,
    draw_map,
    draw_objects,
    draw_path,
    plot_scenario,
    scenario_bounds,
)

__all__ = [
    "COLORS",
    "draw_ego",
    "draw_map",
    "draw_objects",
    "draw_path",
    "plot_scenario",
    "scenario_bounds",
]
