"""Registry factory: build a ``PDMClosedPlanner`` from JSON-safe keyword arguments.

``make_planner("pdm_closed", preset="fixed", params={"accel_max": 2.0},
quirks={"lead_buffer_leak": False}, sweep="paper_8505")`` - every argument optional.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from llm_assist.planners.pdm.config import PDMClosedConfig
from llm_assist.planners.pdm.params import PDMParams
from llm_assist.planners.pdm.planner import PDMClosedPlanner
from llm_assist.planners.pdm.sweep import SweepSpec, resolve_sweep

__all__ = ["make_pdm_closed"]


def make_pdm_closed(
    preset: str = "faithful",
    params: Mapping[str, Any] | PDMParams | None = None,
    sweep: SweepSpec | str | Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | PDMClosedConfig | None = None,
    quirks: Mapping[str, bool] | None = None,
) -> PDMClosedPlanner:
    """A PDM-Closed planner.

    Args:
        preset: ``faithful`` (reference behaviour) or ``fixed`` (harmful quirks off).
        params: Parameter changes (``PDMParams`` fields) over the preset's defaults.
        sweep: A sweep name (``paper_8505``), a mapping of ``SweepSpec`` fields, or a spec.
        config: Further config overrides (``PDMClosedConfig.from_mapping`` layout) or a config.
        quirks: Quirk flags to change.

    Raises:
        ValueError: on unknown names, keys or invalid values.
    """
    if isinstance(config, PDMClosedConfig):
        cfg = config
    else:
        cfg = PDMClosedConfig.from_mapping({"preset": preset, **dict(config or {})})
    if quirks:
        cfg = cfg.with_quirks(**dict(quirks))
    if isinstance(params, PDMParams):
        p = params
    else:
        p = PDMParams.from_mapping(dict(params or {}), base=cfg.params)
    return PDMClosedPlanner(cfg, p, sweep=None if sweep is None else resolve_sweep(sweep))
