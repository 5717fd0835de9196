"""Print a benchmark's table and, when asked, write it into README.md between its markers;
and how much CPU the machine's hypervisor took meanwhile."""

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


def cpu_times() -> tuple[int, int]:
    """(steal, total) CPU ticks of the machine so far (Linux ``/proc/stat``; (0, 0) elsewhere):
    steal is time the hypervisor gave the virtual CPUs to other guests, which the load
    average does not show and which stalls threads that wait for each other."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:]]
    except OSError:
        return 0, 0
    return ticks[7] if len(ticks) > 7 else 0, sum(ticks[:8])


def steal_share(before: tuple[int, int], after: tuple[int, int]) -> float:
    """The share of CPU time stolen between two ``cpu_times`` readings."""
    total = after[1] - before[1]
    return (after[0] - before[0]) / total if total > 0 else 0.0
