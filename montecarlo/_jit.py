"""The numba decorators of the kernels (private).

``kernel``: a function called from Python; ``helper``: one called only from other
kernels, compiled without the CPython wrapper (the entry point Python calls: calling a
helper from Python crashes the interpreter with a segmentation fault, so a helper must
never be called, tested or benchmarked from Python: make it a ``kernel`` first) and
without the C-callback wrapper (only for first-class function use, which no kernel
makes). Each wrapper is generated, optimised and compiled to machine code at every
compile of the function: without them the cold compile is shorter and the code the
kernels run is the same. Kernels release the GIL, so the engines run ranges of their work in
Python threads (``_threads.in_threads``).
"""

from numba import njit

kernel = njit(cache=True, nogil=True, no_cfunc_wrapper=True)
helper = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
