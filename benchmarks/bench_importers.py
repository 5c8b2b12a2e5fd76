"""Import time of the real scenes in ``../shared/data`` (ScenarioNet, CommonRoad) and of the
generated nuPlan fixture.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_importers.py`` from the project root.
Prints wall and CPU seconds per file (CPU time is what counts on a shared machine: the import is
single-threaded).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def _timed(fn, *args):  # type: ignore[no-untyped-def]
    w, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    from llm_assist.scenarios.importers.scenarionet import import_scenarionet_file

    rows = []
    for path in sorted((DATA / "scenarionet").glob("*.pkl.gz")):
        scenarios, wall, cpu = _timed(import_scenarionet_file, path)
        s = scenarios[0]
        rows.append((path.name, wall, cpu, f"{len(s.map.lanes)} lanes+connectors, "
                     f"{s.tracks.num_tracks} objects, {s.num_iterations} iterations"))
    try:
        from llm_assist.scenarios.importers.commonroad import import_commonroad_file

        for path in sorted((DATA / "commonroad").glob("*.xml.gz")):
            scenarios, wall, cpu = _timed(import_commonroad_file, path)
            rows.append((path.name, wall, cpu, f"{len(scenarios)} scenario(s), "
                         f"{len(scenarios[0].map.lanes)} lanes+connectors"))
    except ImportError:
        print("commonroad-io not installed: CommonRoad files skipped")
    sys.path.insert(0, str(ROOT))
    from tests.importers.nuplan_fixtures import write_fixture

    from llm_assist.scenarios.importers.nuplan_db import import_nuplan

    with tempfile.TemporaryDirectory() as tmp:
        fx = write_fixture(Path(tmp))
        out, wall, cpu = _timed(lambda: list(import_nuplan([fx.db], fx.maps_root)))
        rows.append(("nuplan fixture (generated)", wall, cpu, f"{len(out)} scenario(s)"))
    if not rows:
        print(f"no data under {DATA}")
        return
    width = max(len(r[0]) for r in rows)
    print(f"{'file':<{width}}  wall [s]  cpu [s]  content")
    for name, wall, cpu, what in rows:
        print(f"{name:<{width}}  {wall:8.2f}  {cpu:7.2f}  {what}")


if __name__ == "__main__":
    main()
