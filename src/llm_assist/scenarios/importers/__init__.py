"""Importers of real driving logs into our scenario model.

* ``scenarionet``: ScenarioNet scenario descriptions (Waymo, nuScenes, ...), read with the
  restricted unpickler of ``pickle_safe``;
* ``nuplan_db`` / ``nuplan_map``: nuPlan log databases and GeoPackage maps through sqlite3 only
  (no nuplan-devkit);
* ``commonroad``: CommonRoad XML scenarios (``commonroad-io``, the ``commonroad`` extra).

All of them build maps with ``lanegraph.build_lane_graph`` (nuPlan semantics: lanes, lane
connectors, roadblocks, roadblock connectors) and raise ``ScenarioImportError`` for bad input.
The heavy parts are imported lazily, so importing this package is cheap.
"""

from __future__ import annotations

from llm_assist.scenarios.importers.errors import ScenarioImportError
from llm_assist.scenarios.importers.pickle_safe import UnsafePickleError

__all__ = ["ScenarioImportError", "UnsafePickleError"]
