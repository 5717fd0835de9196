"""``montecarlo._threads.in_threads``: every item once, in any thread count, errors kept."""

import threading

import numba
import numpy as np
import pytest

from montecarlo._threads import in_threads


def _mark(first, stop, counts, names):
    for i in range(first, stop):
        counts[i] += 1
        names[i] = threading.current_thread().name


@pytest.mark.parametrize("items", [0, 1, 2, 3, 17])
@pytest.mark.parametrize("threads", [1, 2])
def test_every_item_runs_once(items, threads):
    counts, names = np.zeros(items, dtype=np.int64), [None] * items
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(threads)
        in_threads(_mark, items, counts, names)
    finally:
        numba.set_num_threads(old)
    np.testing.assert_array_equal(counts, np.ones(items))
    # the calling thread takes the first range; with two threads and two or more items the
    # second range runs in a pool thread
    used = set(names)
    assert len(used) == min(threads, max(items, 1)) or items == 0


def test_an_error_in_a_pool_thread_reaches_the_caller_after_every_range_ends():
    done = []

    def kernel(first, stop):
        if first > 0:
            raise RuntimeError("range %d" % first)
        done.append((first, stop))

    old = numba.get_num_threads()
    try:
        numba.set_num_threads(2)
        with pytest.raises(RuntimeError, match="range 5"):
            in_threads(kernel, 10)
    finally:
        numba.set_num_threads(old)
    assert done == [(0, 5)]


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
