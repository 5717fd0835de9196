"""Engine "metropolis": the chain sampled step by step.

Every walker draws one 64-bit number per step: its bit 0 is the proposed direction,
its top 53 bits decide acceptance against a table built once per temperature stage
(``_metropolis_kernels.thresholds``). Walkers advance four at a time (with or without
quench), so the latency of each walker's load-compare-move chain overlaps with the
others'.
"""

from __future__ import annotations

import numpy as np

from . import _metropolis_kernels as kernels
from ._sampling import Sampler, in_blocks, quenched_walker_taps, walker_steps
from ._threads import in_threads

__all__ = ["Metropolis", "WALKER_STEPS_PER_SECOND", "QUENCH_STEPS"]

#: Measured throughput on 2 threads of a 2-core machine (``benchmarks/throughput.py``:
#: 9.7e8 and 1.03e9 walker-steps/s in two runs of 9 rounds on a Sinai landscape of 2^20
#: sites, 1e4 walkers).
WALKER_STEPS_PER_SECOND = 9e8
#: The cost of one walker's quench, in walker-steps at that rate: measured (when quenched
#: walkers went one at a time) 1e5 walkers x 300 quenched taps of one step on 2^16 sites
#: in 0.25 s, about 4 walker-steps per quenched tap in all; interleaved, the quench path
#: is now about 2x faster (kept as an upper estimate).
QUENCH_STEPS = 3


class Metropolis(Sampler):
    name = "metropolis"
    table_bytes_per_site = 16

    def tables(self, ls, walkers):
        return np.empty(2 * ls.n_sites, dtype=np.uint64)

    def stage(self, thresh, ls, temperature, periodic):
        in_threads(kernels.thresholds, ls.n_sites, ls.energy, temperature, periodic, thresh)
        return 1.0  # every step costs a draw

    def advance(self, thresh, walkers, blocks, periodic, taps, record, steps_per_tap, quench, ls, scale, acc):
        # periodic True or None: the kernel compiles only the loop of the boundary (see kernels.advance)
        in_blocks(kernels.advance, blocks, *walkers, thresh, True if periodic else None, taps, record,
                  steps_per_tap, quench, ls.energy, scale, *acc)

    def seconds(self, scene, ls):
        return (walker_steps(scene) + QUENCH_STEPS * quenched_walker_taps(scene)) / WALKER_STEPS_PER_SECOND
