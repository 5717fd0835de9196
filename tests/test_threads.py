"""``montecarlo._threads.in_threads``: every item once, in any thread count, ranges claimed
by the threads as they finish, errors kept."""

import threading
import time

import numba
import numpy as np
import pytest

from montecarlo._threads import RANGES_PER_THREAD, in_threads


def _mark(first, stop, counts, names):
    for i in range(first, stop):
        counts[i] += 1
        names[i] = threading.current_thread().name


@pytest.mark.parametrize("items", [0, 1, 2, 3, 17])
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("start", [0, 2])
def test_every_item_runs_once(items, threads, start):
    counts, names = np.zeros(items, dtype=np.int64), [None] * items
    _on_threads(threads, _mark, items, counts, names, start=start)
    np.testing.assert_array_equal(counts, np.arange(items) >= start)  # the items before start: none


def _on_threads(threads, *args, **kwargs):
    """``in_threads(*args, **kwargs)`` with ``threads`` numba threads."""
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(threads)
        in_threads(*args, **kwargs)
    finally:
        numba.set_num_threads(old)


def test_a_slow_thread_runs_fewer_ranges():
    # The caller sleeps 0.2 s in each of its ranges, the pool thread not at all: the pool
    # thread claims the other ranges meanwhile. With one fixed range per thread the
    # caller would run half the items.
    items = 4 * RANGES_PER_THREAD
    caller = threading.current_thread()
    counts, names = np.zeros(items, dtype=np.int64), [None] * items

    def kernel(first, stop, counts, names):
        if threading.current_thread() is caller:
            time.sleep(0.2)
        _mark(first, stop, counts, names)

    _on_threads(2, kernel, items, counts, names)
    np.testing.assert_array_equal(counts, np.ones(items))
    assert names.count(caller.name) < items // 4


def test_after_an_error_no_range_starts_and_the_error_reaches_the_caller():
    # The range at 0 fails at once, the others take 20 ms each: the other thread ends the
    # range it runs (at most one more: it may have claimed it before the error), then
    # stops. With one fixed range per thread it would run half the items.
    items = 4 * RANGES_PER_THREAD  # ranges of 2 items
    started, ended = [], []

    def kernel(first, stop):
        started.append(first)
        if first == 0:
            raise RuntimeError("range 0")
        time.sleep(0.02)
        ended.append((first, stop))

    with pytest.raises(RuntimeError, match="range 0"):
        _on_threads(2, kernel, items)
    assert sorted(started) == sorted([first for first, _ in ended] + [0])  # every range started has ended
    assert sum(stop - first for first, stop in ended) <= 2 * 2


def test_callers_in_several_threads_share_the_pool():
    # two callers at once (as a threaded Dask worker may run two scenes): each gets all its items
    counts = [np.zeros(9, dtype=np.int64) for _ in range(2)]

    def call(c):
        numba.set_num_threads(2)  # numba's thread count is per calling thread
        in_threads(_mark, c.size, c, [None] * c.size)

    callers = [threading.Thread(target=call, args=(c,)) for c in counts]
    for t in callers:
        t.start()
    for t in callers:
        t.join()
    for c in counts:
        np.testing.assert_array_equal(c, np.ones(9))
