"""Engine "rejection_free": the same chain sampled without simulating rejections.

At each visit of a site the walker draws the geometric number of steps it stays
(success probability: the chance of moving in one step) and then the direction of its
move, so a step costs nothing unless the walker moves: far faster than "metropolis"
when acceptance is low (cold scenes), slower when most proposals are accepted.
"""

from __future__ import annotations

import numpy as np

from . import _rejection_free_kernels as kernels
from ._sampling import Sampler, in_blocks, quenched_walker_taps, walker_steps
from ._threads import in_threads
from .descent import acceptance_at_rest, resting_acceptance

__all__ = ["RejectionFree", "MOVES_PER_SECOND", "WALKER_TAPS_PER_SECOND"]

#: Moves per second on 2 threads of a 2-core machine (``benchmarks/throughput.py``, the
#: sampler crossover: 1e4 walkers, 4e4 steps, 2^20 sites): from 4.5e7 at T = 0.01 (every
#: move draws a holding time) to 3.4e8 at T = 1 (many sites accept every proposal, a
#: holding time of one step). The middle value keeps estimates within a factor of 3
#: over that range; the cost does not grow with the steps in which nobody moves.
MOVES_PER_SECOND = 1.2e8
#: The fixed cost of a walker-tap that ends with a quench.
WALKER_TAPS_PER_SECOND = 1.0e8


class RejectionFree(Sampler):
    name = "rejection_free"
    # log_stay and the row (move right, short waits), the basin weights and the move
    # probabilities of the acceptance at rest (kept with the landscape; computed, with their
    # temporaries of 32 B/site, when the run is planned)
    table_bytes_per_site = 8 + 32 + 8 + 8
    extra_bytes_per_walker = 8  # the pending holding time

    def tables(self, ls, walkers):
        table = np.empty((ls.n_sites, 1 + kernels.SHORT_WAITS), dtype=np.uint64)
        return np.empty(ls.n_sites), table, np.empty(walkers)

    def stage(self, tables, ls, temperature, periodic):
        log_stay, table, wait = tables
        in_threads(kernels.tables, ls.n_sites, ls.energy, temperature, periodic, log_stay, table)
        wait[:] = -1.0  # holding times are redrawn at the new temperature (memoryless: exact)
        return acceptance_at_rest(ls, temperature)  # one draw per move (the plan's, kept)

    def advance(self, tables, walkers, blocks, periodic, taps, record, steps_per_tap, quench, ls, scale, acc):
        log_stay, table, wait = tables
        positions, winding, state = walkers
        # the table flattened and periodic True or None: see kernels.advance
        in_blocks(kernels.advance, blocks, positions, winding, state, wait, log_stay, table.reshape(-1),
                  True if periodic else None, taps, record, steps_per_tap, quench, ls.energy, scale, *acc)

    def seconds(self, scene, ls):
        moves = resting_acceptance(scene, ls) * walker_steps(scene)
        return moves / MOVES_PER_SECOND + quenched_walker_taps(scene) / WALKER_TAPS_PER_SECOND
