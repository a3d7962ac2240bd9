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


def halves(n: int) -> list[tuple[int, int]]:
    """The ranges a loop over n points is split into: LANES of them for n >= THREADED_POINTS,
    else the one."""
    if n < THREADED_POINTS or LANES < 2:
        return [(0, n)]
    edges = [n * k // LANES for k in range(LANES + 1)]
    return list(zip(edges[:-1], edges[1:]))


def over(fn, ranges: list[tuple[int, int]]) -> list:
    """fn(lo, hi) for each range, the first in this thread and the others in the pool (fn's
    loop releases the GIL): their results in order."""
    if len(ranges) == 1:
        return [fn(*ranges[0])]
    jobs = [executor().submit(fn, lo, hi) for lo, hi in ranges[1:]]
    first = fn(*ranges[0])
    return [first, *(j.result() for j in jobs)]
