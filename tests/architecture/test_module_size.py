"""No source module over 600 lines: a module that mixes two jobs is split by concern.

``OVERSIZE`` lists the modules still over the limit with their present length; it may only
shrink: a listed module must not grow, and one that drops under the limit must leave the list.
"""

from __future__ import annotations

from tests.architecture.graph import modules

LIMIT = 600

OVERSIZE: dict[str, int] = {}
"""Modules still to split, with their line count when listed (a ceiling)."""


def test_no_module_over_the_limit() -> None:
    sizes = {m.name: len(m.path.read_text().splitlines()) for m in modules()}
    over = {name: n for name, n in sizes.items() if n > LIMIT}
    grown = {name: n for name, n in over.items() if n > OVERSIZE.get(name, LIMIT)}
    assert not grown, f"modules over {LIMIT} lines (split them by concern): {grown}"
    done = sorted(name for name in OVERSIZE if sizes.get(name, 0) <= LIMIT)
    assert not done, f"under the limit now: remove from OVERSIZE: {done}"
