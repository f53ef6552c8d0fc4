"""`pdnsm bench`: PD bond-force throughput on a square particle grid (docs/design.md §4.1)."""

from __future__ import annotations

from typing import Optional

from pdnsm_rs import _core


def bench(nx: int = 300, ny: int = 300, steps: int = 200, threads: Optional[int] = None) -> dict:
    """Run the bond-force benchmark: horizon 3 dx, constant kernel, all bonds intact.

    Returns particles, bonds (unique pairs, 14 per bulk particle), steps, seconds_per_step,
    bond_updates_per_second (= bonds x steps / seconds) and threads.
    """
    return dict(_core.bond_throughput(int(nx), int(ny), int(steps), int(threads or 0)))
