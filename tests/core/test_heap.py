"""The collector freeze of long-running processes (in a fresh interpreter: it is per process)."""

from __future__ import annotations

import subprocess
import sys

_SCRIPT = """
import gc
from llm_assist.core.heap import freeze_long_lived
class Node:
    pass
keep = Node()
keep.me = keep  # a live cycle: frozen, still reachable
assert gc.get_freeze_count() == 0
assert freeze_long_lived() is True
frozen = gc.get_freeze_count()
assert frozen > 0
assert any(o is keep for o in gc.get_objects(generation=None)) is False  # out of the scans
assert freeze_long_lived() is False
assert gc.get_freeze_count() == frozen
junk = Node()
junk.me = junk  # cycles made afterwards are still collected
del junk
assert gc.collect() >= 1
print("ok")
"""


def test_freeze_long_lived_freezes_once_and_later_cycles_are_still_collected() -> None:
    out = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                         check=False, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
