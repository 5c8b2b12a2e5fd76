"""Planners: the baselines here, PDM-Closed in ``pdm``, the LLM planners in ``assist``.

Look planners up by name with ``llm_assist.planners.registry.make_planner``.
"""

from __future__ import annotations
