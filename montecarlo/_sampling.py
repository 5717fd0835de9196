"""What the two sampling engines share: the loop over stages and kernel calls, the
accumulators, and their cost and memory."""

from __future__ import annotations

import numba
import numpy as np

from _mesocompaction.progress import progress_bar

from . import rg
from ._engine import (POSITION_OBSERVABLES, VALLEY_OBSERVABLES, Engine, decimation_memory, energy_observables,
                      initial_state, keeps_positions, position_memory, position_observables)
from ._sampling_kernels import BLOCK
from ._threads import in_threads
from .results import merge_blocks
from .schedules import kernel_calls, segments

#: Draws per kernel call (walker-steps for metropolis, moves for rejection_free): at the
#: measured rates about 0.02 s for metropolis and 0.06-0.4 s for rejection_free on 2 threads
#: (``WALKER_STEPS_PER_SECOND``, ``MOVES_PER_SECOND``), so progress moves; an interrupt is
#: answered when the range a thread runs ends (``_threads.in_threads``). Splitting never
#: changes the result.
CHUNK_WALKER_STEPS = 2 * 10**7
#: Blocks of walkers a kernel call advances, per thread: the walkers go through each stage
#: a group of blocks at a time, so a call's steps are shared among fewer walkers and each
#: walker runs longer stretches with its part of the tables in cache. T = 1, 2^20 sites,
#: 2e8 walker-steps, medians of 7 alternating runs in one process, all walkers per call ->
#: groups of 4 blocks per thread: 1e4 walkers, metropolis 0.367 -> 0.342 s on 1 thread,
#: 0.244 -> 0.230 s on 2, rejection_free 0.653 -> 0.594 s and 0.487 -> 0.463 s; 1e5 walkers,
#: metropolis 0.677 -> 0.503 s and 0.365 -> 0.265 s, rejection_free 1.251 -> 0.802 s and
#: 0.728 -> 0.572 s. 4 per thread leaves the threads blocks to share out.
CALL_BLOCKS_PER_THREAD = 4


def in_blocks(kernel, blocks: range, *args) -> None:
    """``kernel(first_block, stop_block, *args)`` over ``blocks`` (of ``BLOCK`` walkers
    each), in threads (``_threads.in_threads``): a block's walkers and accumulators are
    its own."""
    in_threads(kernel, blocks.stop, *args, start=blocks.start)


def walker_steps(scene) -> int:
    """Walker-steps of the whole protocol."""
    return scene.walkers * sum(s.taps * s.steps_per_tap for s in scene.protocol.stages())


def quenched_walker_taps(scene) -> int:
    """Walker-taps that end with a quench."""
    return scene.walkers * sum(s.taps for s in scene.protocol.stages() if s.quench)


class Sampler(Engine):
    """A sampling engine: per-walker streams, per-stage tables, kernels that advance the
    walkers through segments and record at the samples."""

    observables = ("energy", "density") + POSITION_OBSERVABLES + VALLEY_OBSERVABLES
    #: Bytes per site of the per-stage tables.
    table_bytes_per_site = 0
    #: Bytes per walker beyond the shared state (position, start, winding, stream).
    extra_bytes_per_walker = 0

    def tables(self, ls, walkers: int):
        """The engine's per-landscape arrays."""
        raise NotImplementedError

    def stage(self, tables, ls, temperature: float, periodic: bool) -> float:
        """Prepare ``tables`` for a stage; returns the share of walker-steps that cost work
        (a draw), which sizes the kernel calls."""
        raise NotImplementedError

    def advance(self, tables, walkers, blocks, periodic, taps, record, steps_per_tap, quench, ls, scale, acc):
        """One kernel call (see ``schedules.kernel_calls``) for the walkers of ``blocks`` (a
        range); ``quench`` is True or None (see ``_metropolis_kernels.advance``)."""
        raise NotImplementedError

    def memory(self, scene) -> int:
        """The walkers' state, the tables, the accumulators, the recorded positions and
        what the observables build from them, with what the decimation keeps when valley
        observables are asked; or, if larger, the decimation's own peak, which comes after
        the accumulators and recorded positions only (counted allocation by allocation)."""
        w, s, n = scene.walkers, len(scene.sample_taps), scene.n_sites
        early = 2 * 8 * -(-w // BLOCK) * s + (8 * w * s if keeps_positions(scene) else 0)
        total = early + w * (8 + 8 + 8 + 32 + self.extra_bytes_per_walker) + self.table_bytes_per_site * n
        if keeps_positions(scene):
            total += position_memory(scene)
        if any(o in scene.observables for o in VALLEY_OBSERVABLES):
            peak, kept = decimation_memory(scene)
            return max(early + peak, total + kept)
        return total

    def run(self, scene, ls, key, progress: bool):
        periodic = ls.boundary == "periodic"
        n_samples = len(scene.sample_taps)
        n_blocks = -(-scene.walkers // BLOCK)
        mean_acc = np.zeros((n_blocks, n_samples))
        m2_acc = np.zeros((n_blocks, n_samples))
        keep = keeps_positions(scene)
        valleys = any(o in scene.observables for o in VALLEY_OBSERVABLES)
        decimation = rg.decimate(ls) if valleys else None  # first: a landscape it refuses fails before any work
        positions_out = np.empty((n_samples if keep else 0, scene.walkers), dtype=np.int64)
        scale = ls.energy_scale
        positions, state = initial_state(scene, key)
        start = positions.copy()
        winding = np.zeros(scene.walkers, dtype=np.int64)
        tables = self.tables(ls, scene.walkers)
        plan, sample_steps = segments(scene)
        group = CALL_BLOCKS_PER_THREAD * numba.get_num_threads()
        groups = [range(b, min(b + group, n_blocks)) for b in range(0, n_blocks, group)]
        with progress_bar(walker_steps(scene), self.name, progress) as bar:
            for stage, taps, record in plan:
                working = self.stage(tables, ls, stage.temperature, periodic)
                per_call = int(min(CHUNK_WALKER_STEPS / max(working, 1e-9), 2.0**62))
                for blocks in groups:  # each group through the whole stage: the results never change
                    group_walkers = min(blocks.stop * BLOCK, scene.walkers) - blocks.start * BLOCK
                    for call_taps, call_record, steps_per_tap, quench in kernel_calls(taps, record, stage,
                                                                                      group_walkers, per_call):
                        self.advance(tables, (positions, winding, state), blocks, periodic,
                                     np.array(call_taps, dtype=np.int64), np.array(call_record, dtype=np.int64),
                                     steps_per_tap, True if quench else None, ls, scale,
                                     (mean_acc, m2_acc, positions_out))
                        bar.update(sum(call_taps) * steps_per_tap * group_walkers)
        counts = np.full(n_blocks, BLOCK)
        counts[-1] = scene.walkers - BLOCK * (n_blocks - 1)
        data = energy_observables(scene, ls, *merge_blocks(mean_acc, m2_acc, counts))
        attrs = {}
        if keep:
            data.update(position_observables(scene, start, positions_out, periodic))
        if valleys:  # at the RG's default t0: the samplers have no option for it
            valley_data, attrs = rg.valley_observables(scene, ls, positions_out, sample_steps,
                                                       decimation=decimation)
            data.update(valley_data)
        return data, sample_steps, attrs
