"""Test configuration: two numba threads so thread-independence is exercised."""

import os

# Must be set before numba is first imported; CI runs on 2 cores.
os.environ.setdefault("NUMBA_NUM_THREADS", "2")
