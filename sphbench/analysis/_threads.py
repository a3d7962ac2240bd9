"""The two threads the compiled sums of a long series are dealt to (their loops release the
GIL): one pool for the process, made when first needed. Threads, not processes: a study's
Dask workers fork, and a fork inherits no running OpenMP runtime to deadlock on."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

THREADED_POINTS = 1 << 20  # a series this long or longer has its per-tau sums dealt to LANES
LANES = max(1, min(2, os.cpu_count() or 1))
_pool: ThreadPoolExecutor | None = None


def executor() -> ThreadPoolExecutor:
    """The process's pool of LANES threads."""
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(LANES, thread_name_prefix="sphbench-sums")
    return _pool
