"""Print a benchmark's table and, when asked, write it into README.md between its markers."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def write_table(name: str, text: str) -> None:
    """Replace the block between ``<!-- name:start -->`` and ``<!-- name:end -->``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    readme = README.read_text()
    if start not in readme or end not in readme:
        raise SystemExit(f"README.md has no {start} ... {end} block")
    block = f"{start}\n{text.strip()}\n{end}"
    README.write_text(re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _: block, readme, flags=re.S))


def report(name: str, table: str, readme: bool) -> None:
    """Print ``table``; with ``readme`` also write it into README.md's ``name`` block."""
    print(table)
    if readme:
        write_table(name, table)
