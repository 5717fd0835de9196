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


def in_threads(kernel, items: int, *args) -> None:
    """``kernel(first, stop, *args)`` over ``range(items)``, split into one contiguous
    range per numba thread (``numba.get_num_threads()``), each in its own Python thread.
    The items must be independent (each writes only its own outputs), so the result does
    not depend on the threads. The calling thread runs the first range; the call returns
    when every range is done, and re-raises a thread's error."""
    global _pool
    threads = max(1, min(numba.get_num_threads(), items))
    bounds = [items * t // threads for t in range(threads + 1)]
    if threads == 1:  # no pool to wait on (concurrent.futures.wait costs ~60 us a call)
        kernel(bounds[0], bounds[1], *args)
        return
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid():  # a forked child has no threads
            _pool = (os.getpid(), ThreadPoolExecutor(numba.config.NUMBA_NUM_THREADS - 1, "montecarlo"))
    others = [_pool[1].submit(kernel, bounds[t], bounds[t + 1], *args) for t in range(1, threads)]
    try:
        kernel(bounds[0], bounds[1], *args)
    finally:
        wait(others)  # never leave a thread writing into arrays the caller may free or reuse
    for future in others:
        future.result()
