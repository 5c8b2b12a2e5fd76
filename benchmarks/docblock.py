"""Write a benchmark's output into a doc between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``
(one place for the table scripts' ``--write-doc``)."""

from __future__ import annotations

import re
from pathlib import Path


def write_block(path: Path, name: str, body: str, *, append_missing: bool = False) -> bool:
    """Replace the text between the markers of ``name`` in ``path`` with ``body`` (which carries
    its own trailing newline). A doc without the markers gets the block appended when
    ``append_missing``; otherwise it is left alone and False is returned."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    doc = path.read_text(encoding="utf-8")
    block = f"{begin}\n{body}{end}"
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if pattern.search(doc):
        path.write_text(pattern.sub(lambda _: block, doc), encoding="utf-8")  # body is literal
    elif append_missing:
        path.write_text(doc + "\n" + block + "\n", encoding="utf-8")
    else:
        return False
    return True
