"""The threads that run the segments of multiple shooting (created on first use).

The compiled flow of a segment is one ctypes call, which releases the GIL, so segments run in
parallel; the Python step Jacobians hold it, and handing out tiny segments costs more than it
saves, hence :data:`THREADED_SEGMENT_SECONDS`.
"""

from __future__ import annotations

import os

__all__ = ["POOL_SIZE", "THREADED_SEGMENT_SECONDS", "pool"]

#: multiple-shooting segments run on threads when one segment's compiled flow takes at least this
#: (seconds). Measured on 2 cores: the park in 4 segments (20 steps, ~50 us each) 47 ms serial
#: and 72 ms on threads; the diff-drive cart's arc in 4 segments (~1 ms each) 124 ms serial and
#: 105 ms on threads
THREADED_SEGMENT_SECONDS = 3e-4
#: threads of the pool
POOL_SIZE = max(2, os.cpu_count() or 1)
_POOL = []


def pool():
    """The process's thread pool for segments (a ThreadPoolExecutor of :data:`POOL_SIZE` threads)."""
    from concurrent.futures import ThreadPoolExecutor

    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=POOL_SIZE, thread_name_prefix="geomech-shoot"))
    return _POOL[0]
