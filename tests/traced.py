"""The traced peak memory of a run, against which the engines' estimates are tested."""

import tracemalloc

import montecarlo


def traced_peak(scene, engine: str, warm_up) -> tuple[int, object]:
    """Peak bytes traced while ``scene`` runs with ``engine``, and the result.

    ``warm_up`` (a small scene) runs first so that numba's compilation, whose own
    allocations are not the run's, is done. tracemalloc sees numpy's arrays and numba's
    (its runtime allocates through Python's raw allocator).
    """
    montecarlo.run(warm_up, engine=engine, progress=False)
    tracemalloc.start()
    try:
        result = montecarlo.run(scene, engine=engine, progress=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak, result
