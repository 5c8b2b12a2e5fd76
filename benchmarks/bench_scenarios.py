"""Built-in suite generation speed: CPU seconds per scenario by type, file size, and the
projected wall time of the default suite (20 per type) on two cores.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_scenarios.py [per_type]
"""

from __future__ import annotations

import os
import sys
import time

from llm_assist.scenarios import ALL_TYPES, generate_scenario
from llm_assist.world.files import scenario_to_bytes


def main() -> None:
    per_type = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
          f"(CPU times below are process times; a loaded machine inflates them)")
    print(f"{'type':56s} {'gen s':>7s} {'save s':>7s} {'kB':>6s} {'tracks':>6s}")
    total_cpu = 0.0
    total_bytes = 0
    for name in ALL_TYPES:
        gen = save = 0.0
        size = tracks = 0
        for i in range(per_type):
            t0 = time.process_time()
            s = generate_scenario(name, i, 0)
            t1 = time.process_time()
            data = scenario_to_bytes(s)
            t2 = time.process_time()
            gen += t1 - t0
            save += t2 - t1
            size += len(data)
            tracks += s.tracks.num_tracks
        total_cpu += gen + save
        total_bytes += size
        print(f"{name:56s} {gen / per_type:7.3f} {save / per_type:7.3f} "
              f"{size / per_type / 1e3:6.0f} {tracks / per_type:6.1f}")
    n = per_type * len(ALL_TYPES)
    per = total_cpu / n
    print(f"mean CPU per scenario {per:.3f} s (generate + serialise), "
          f"mean file {total_bytes / n / 1e3:.0f} kB")
    default = 20 * len(ALL_TYPES)
    print(f"projected default suite ({default} scenarios, 2 workers): {default * per / 2:.0f} s")


if __name__ == "__main__":
    main()
