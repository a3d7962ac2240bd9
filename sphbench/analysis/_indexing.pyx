# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled loops of cycle indexing (sphbench.analysis.indexing): a piece's double-trigger
rule and cycle numbers, and where pieces break.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from libc.math cimport fabs, rint

ctypedef long long i64


cdef inline Py_ssize_t _kept_before(const unsigned char[::1] keep, Py_ssize_t j) noexcept nogil:
    j -= 1
    while j >= 0 and not keep[j]:
        j -= 1
    return j


def index_piece(const i64[::1] ticks, double period, double limit):
    """Cycle indexing of one piece (see indexing.py): returns (keep mask, cycle index of the
    kept passages, missed count). Of two passages closer than ``limit`` ticks, the one
    further from the time predicted by the passage before them is rejected; at the start of
    a piece, where nothing comes before, the one out of phase with the passage after them."""
    cdef Py_ssize_t n = ticks.shape[0], j, prev, anchor, nxt, kept = 0, q = 0, last = -1
    keep_arr = np.ones(n, dtype=np.bool_)
    cdef unsigned char[::1] keep = keep_arr.view(np.uint8)
    cdef double fp, fj, k, expect
    cdef i64 step, missed = 0
    with nogil:
        for j in range(1, n):
            if ticks[j] - ticks[j - 1] >= limit:
                continue
            prev = _kept_before(keep, j)
            if prev < 0 or ticks[j] - ticks[prev] >= limit:
                continue
            anchor = _kept_before(keep, prev)
            if anchor < 0:
                # the pair opens the piece: keep the one in phase with the passage after them
                nxt = j + 1
                if nxt < n and ticks[nxt] - ticks[j] >= limit:
                    fp = (ticks[nxt] - ticks[prev]) / period
                    fj = (ticks[nxt] - ticks[j]) / period
                    if fabs(fp - rint(fp)) < fabs(fj - rint(fj)):
                        keep[j] = 0
                    else:
                        keep[prev] = 0
                else:
                    keep[j] = 0
                continue
            k = rint((ticks[prev] - ticks[anchor]) / period)
            if k < 1.0:
                k = 1.0
            expect = ticks[anchor] + k * period
            if fabs(ticks[j] - expect) < fabs(ticks[prev] - expect):
                keep[prev] = 0
            else:
                keep[j] = 0
        for j in range(n):
            if keep[j]:
                kept += 1
    index_arr = np.empty(kept, dtype=np.int64)
    cdef i64[::1] index = index_arr
    with nogil:
        for j in range(n):
            if not keep[j]:
                continue
            if last < 0:
                index[q] = 0
            else:
                step = <i64>rint((ticks[j] - ticks[last]) / period)
                if step < 1:
                    step = 1
                missed += step - 1
                index[q] = index[q - 1] + step
            last = j
            q += 1
    return keep_arr, index_arr, missed


def piece_breaks(const i64[::1] ticks, const i64[::1] session, bint has_session,
                 double long_ticks):
    """(breaks, long): per passage, True where a new piece starts (the first passage, a
    tick that does not move forward, a new counter ``session`` where ``has_session``) and
    where it starts after a jump of more than ``long_ticks`` that is not such a break."""
    cdef Py_ssize_t n = ticks.shape[0], k
    breaks_arr = np.zeros(n, dtype=np.bool_)
    long_arr = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return breaks_arr, long_arr
    cdef unsigned char[::1] breaks = breaks_arr.view(np.uint8)
    cdef unsigned char[::1] lng = long_arr.view(np.uint8)
    cdef i64 d
    cdef bint b
    with nogil:
        breaks[0] = 1
        for k in range(1, n):
            d = ticks[k] - ticks[k - 1]
            b = d <= 0
            if has_session and session[k] != session[k - 1]:
                b = True
            breaks[k] = b
            lng[k] = (not b) and d > long_ticks
    return breaks_arr, long_arr
