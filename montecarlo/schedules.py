"""Sample schedules: which taps a run records, and the plan of kernel segments that
reaches them.

A protocol says what happens at each tap (``montecarlo.protocols``); a schedule says
when the state is recorded. The sample at tap k is the state after k taps; tap 0 is
the initial state.
"""

from __future__ import annotations

import numpy as np

from _mesocompaction.checks import check_integer

__all__ = ["DEFAULT_SAMPLES", "log_spaced_taps", "sample_taps", "segments", "kernel_calls", "stage_ends"]

#: Number of log-spaced sample taps when a scene gives no ``samples``.
DEFAULT_SAMPLES = 50


def log_spaced_taps(n: int, last: int) -> tuple[int, ...]:
    """``n`` distinct taps from 0 to ``last`` (both included), log-spaced in between.

    Each next tap is the nearest integer to the geometric progression that
    still reaches ``last`` with the taps left, and at least one more than the
    previous, so early taps are consecutive where the log grid is finer than 1.

    >>> log_spaced_taps(6, 1000)
    (0, 1, 6, 33, 182, 1000)
    """
    n = check_integer("samples", n, minimum=2, maximum=last + 1)
    taps = [0, 1]
    while len(taps) < n:
        left = n - len(taps)
        prev = taps[-1]
        ratio = (last / prev) ** (1.0 / left)
        taps.append(min(last - left + 1, max(prev + 1, round(prev * ratio))))
    return tuple(taps)


def stage_ends(stages) -> tuple[int, ...]:
    """Tap 0 and the last tap of every stage: the default samples of staged protocols."""
    ends, tap = [0], 0
    for s in stages:
        tap += s.taps
        ends.append(tap)
    return tuple(ends)


def sample_taps(samples, last: int, protocol_default=None) -> tuple[int, ...]:
    """The sorted sample taps of a scene's ``samples`` field (see ``Scene``), checked."""
    if samples is None:
        if protocol_default is not None:
            return tuple(protocol_default)
        return log_spaced_taps(min(DEFAULT_SAMPLES, last + 1), last)
    if isinstance(samples, (int, np.integer, float, np.floating)) and not isinstance(samples, bool):
        samples = check_integer("samples", samples)  # a count: 50 or 5e1
        if not 2 <= samples <= last + 1:
            raise ValueError(f"samples must be between 2 and taps + 1 = {last + 1} when an int, got {samples}")
        return log_spaced_taps(int(samples), last)
    try:
        taps = [check_integer("samples[]", t) for t in samples]
    except TypeError as exc:
        raise TypeError(f"samples must be an int or a sequence of integer taps: {exc}") from None
    if not taps:
        raise ValueError("samples must not be empty")
    bad = [t for t in taps if not 0 <= t <= last]
    if bad:
        raise ValueError(f"samples must lie in 0..taps = 0..{last}, got {bad[:5]}")
    if len(set(taps)) != len(taps):
        raise ValueError(f"samples must be distinct taps, got duplicates in {taps[:10]}")
    return tuple(sorted(taps))


def segments(scene):
    """The run's plan: per stage, ``(stage, taps, record)``, and the step count of each sample.

    A segment is a run of taps within one stage ending either at a sample
    (``record`` = its index) or at the stage's end (``record`` = -1).
    """
    index = {t: j for j, t in enumerate(scene.sample_taps)}
    plan, sample_steps = [], [0] * len(index)
    tap, step = 0, 0
    for number, stage in enumerate(scene.protocol.stages()):
        # The initial state is recorded by an empty first segment of the first stage.
        taps, record = ([0], [index[0]]) if number == 0 and 0 in index else ([], [])
        end = tap + stage.taps
        cuts = [t for t in scene.sample_taps if tap < t <= end]
        for t in cuts + ([] if end in index else [end]):
            taps.append(t - tap)
            record.append(index.get(t, -1))
            step += taps[-1] * stage.steps_per_tap
            tap = t
            if record[-1] >= 0:
                sample_steps[record[-1]] = step
        plan.append((stage, taps, record))
    return plan, sample_steps


def kernel_calls(taps, record, stage, walkers: int, per_call: int):
    """One stage's segments cut into kernel calls of at most ``per_call`` walker-steps
    (at least one step), so every call is short whatever the stage's length: yields
    ``(taps, record, steps_per_tap, quench)`` with lists ``taps`` and ``record`` (the
    call's segments, recording only at a segment's end).

    Without a quench a tap is nothing but steps, so segments are cut at any step (as
    taps of one step); with a quench whole taps go together, and a tap longer than a
    call runs its steps in pieces with the quench after the last. Consecutive short
    pieces of the same kind share a call (the early samples of a log-spaced schedule
    are a few steps apart: one call each would pay a call's fixed cost, about 0.4 ms
    on 2 threads, for a few steps). Each walker's draws come in the same order however
    the calls are cut, so results never change.

    >>> from montecarlo import Stage
    >>> list(kernel_calls([5], [0], Stage(1.0, 5, 4, quench=True), walkers=10, per_call=100))
    [([2], [-1], 4, True), ([2], [-1], 4, True), ([1], [0], 4, True)]
    >>> list(kernel_calls([1, 1, 2, 6], [0, 1, 2, 3], Stage(1.0, 10, 1), walkers=10, per_call=50))
    [([1, 1, 2], [0, 1, 2], 1, False), ([5], [-1], 1, False), ([1], [3], 1, False)]
    """
    max_steps = max(1, per_call // walkers)
    call, call_steps = None, 0
    for n, r, spt, quench in _pieces(taps, record, stage, max_steps):
        if call is not None and call[2:] == (spt, quench) and call_steps + n * spt <= max_steps:
            call[0].append(n)
            call[1].append(r)
        else:
            if call is not None:
                yield call
            call, call_steps = ([n], [r], spt, quench), 0
        call_steps += n * spt
    if call is not None:
        yield call


def _pieces(taps, record, stage, max_steps: int):
    """``kernel_calls``' pieces, one segment or part of one each: ``(taps, record,
    steps_per_tap, quench)``, at most ``max_steps`` steps."""
    spt = stage.steps_per_tap
    for n, r in zip(taps, record):
        if n == 0:  # the initial sample: no steps (of the kind of the stage's other pieces)
            yield 0, r, spt if stage.quench else 1, stage.quench
        elif not stage.quench:
            steps = n * spt
            while steps > max_steps:
                yield max_steps, -1, 1, False
                steps -= max_steps
            yield steps, r, 1, False
        elif spt <= max_steps:
            per = max_steps // spt
            while n > per:
                yield per, -1, spt, True
                n -= per
            yield n, r, spt, True
        else:
            for k in range(n):
                left = spt
                while left > max_steps:
                    yield max_steps, -1, 1, False
                    left -= max_steps
                yield 1, r if k == n - 1 else -1, left, True
