"""Kernels run in Python threads (private): a numba kernel releases the GIL
(``_jit.kernel``), so contiguous ranges of independent work items run side by side.

The engines split their work this way instead of with a numba parallel loop: about 1.1 s
less cold compile per kernel, which a parallel loop spends on lowering its region. The
speed is about the same where a call runs long (the samplers' calls, 20-100 ms); waking
the pool thread costs about 0.4 ms a call on the 2-core VM this was measured on, where
OpenMP's spinning threads start at once, which shows on small exact runs (the default
scene on 2 threads: 0.12 s before, 0.13-0.14 s after).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait

import numba

_pool: tuple[int, ThreadPoolExecutor] | None = None  # (the process it belongs to, the pool)
_pool_lock = threading.Lock()  # two threads calling at once make one pool


#: Ranges per thread: the threads claim them in turn, each as it finishes one, so a thread
#: slowed by the host (a shared VM) or given heavier items (walkers that move more) runs
#: fewer. Against one range per thread, on 2 threads (the throughput benchmark's scene,
#: medians of 5 runs in 3 alternating processes): rejection_free 0.53 -> 0.47-0.50 s,
#: metropolis 0.25-0.31 -> 0.22-0.25 s; small scenes (4096 sites, 1000 walkers) unchanged.
RANGES_PER_THREAD = 8


def in_threads(kernel, stop: int, *args, start: int = 0) -> None:
    """``kernel(first, last, *args)`` over ``range(start, stop)`` in contiguous ranges
    ``[first, last)`` (about ``RANGES_PER_THREAD`` per thread), run by up to
    ``numba.get_num_threads()`` Python threads, the calling thread one of them. The items
    must be independent (each writes only its own outputs), so the result does not depend
    on which thread runs which range. The call returns when every range started has
    ended; after an error no range starts, and the error is raised."""
    global _pool
    items = max(stop - start, 0)
    threads = max(1, min(numba.get_num_threads(), items))
    if threads == 1:  # no pool to wait on (concurrent.futures.wait costs ~60 us a call)
        kernel(start, stop, *args)
        return
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid():  # a forked child has no threads
            _pool = (os.getpid(), ThreadPoolExecutor(numba.config.NUMBA_NUM_THREADS - 1, "montecarlo"))
    size = -(-items // (threads * RANGES_PER_THREAD))
    firsts = iter(range(start, stop, size))
    claim = threading.Lock()
    failed = []

    def work():
        try:
            while True:
                with claim:
                    first = None if failed else next(firsts, None)
                if first is None:
                    return
                kernel(first, min(first + size, stop), *args)
        except BaseException:  # an error or an interrupt, wherever it comes: no range starts
            failed.append(True)
            raise

    others = [_pool[1].submit(work) for _ in range(1, threads)]
    try:
        work()
    finally:
        wait(others)  # never leave a thread writing into arrays the caller may free or reuse
    for future in others:
        future.result()
