"""Generated blocks in hand-written pages: text between two markers that a command
rewrites, so that a number on the front page is always the one its command measured.

    <!-- begin generated: NAME -->
    ...written by the command...
    <!-- end generated: NAME -->
"""

from __future__ import annotations

import re
from pathlib import Path


def markers(name: str) -> tuple[str, str]:
    return f"<!-- begin generated: {name} -->", f"<!-- end generated: {name} -->"


def _span(text: str, name: str, where: str) -> tuple[int, int]:
    """The start and end of the body of block ``name`` in ``text``."""
    begin, end = markers(name)
    found = [m.start() for m in re.finditer(re.escape(begin), text)]
    if len(found) != 1 or text.count(end) != 1:
        raise ValueError(f"{where}: expected one '{begin}' and one '{end}', found "
                         f"{len(found)} and {text.count(end)}")
    lo, hi = found[0] + len(begin), text.index(end)
    if hi < lo:
        raise ValueError(f"{where}: '{end}' comes before '{begin}'")
    return lo, hi


def _page_text(path: Path, name: str) -> str:
    if not path.is_file():
        raise ValueError(f"{path}: no such page (block '{name}' is written into a page that "
                         f"holds its two markers)")
    return path.read_text()


def read_block(path, name: str) -> str:
    """The body of block ``name`` of the page at ``path``."""
    text = _page_text(Path(path), name)
    lo, hi = _span(text, name, str(path))
    return text[lo:hi]


def block_body(lines: list[str]) -> str:
    """The body that :func:`write_block` puts between the markers for ``lines``."""
    return "\n" + "\n".join(lines) + "\n"


def write_block(path, name: str, lines: list[str]) -> None:
    """Replace the body of block ``name`` of the page at ``path`` by ``lines``."""
    path = Path(path)
    text = _page_text(path, name)
    lo, hi = _span(text, name, str(path))
    path.write_text(text[:lo] + block_body(lines) + text[hi:])
