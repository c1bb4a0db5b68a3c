"""Replace the generated section of a doc: the lines between its begin and end markers."""
from __future__ import annotations

import os


def replace_section(doc: str, begin: str, end: str, lines: list[str]) -> None:
    """Write ``lines`` between the markers ``begin`` and ``end`` of ``doc`` (atomically)."""
    with open(doc) as f:
        text = f.read()
    if begin not in text or end not in text:
        raise SystemExit(f"{doc}: no {begin} ... {end} section to replace")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    with open(doc + ".tmp", "w") as f:
        f.write(head + begin + "\n" + "\n".join(lines) + "\n" + end + tail)
    os.replace(doc + ".tmp", doc)
