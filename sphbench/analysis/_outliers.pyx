# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled loops of the outlier test (sphbench.analysis.outliers): each passage's
displacement from its neighbours, and those beyond a limit.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from libc.math cimport fabs

ctypedef long long i64


def exceeding(const double[::1] d, Py_ssize_t lo, Py_ssize_t hi, double limit):
    """Positions k in lo..hi-1 where |d[k]| > limit (int64, ascending)."""
    cdef Py_ssize_t k, q = 0
    with nogil:
        for k in range(lo, hi):
            if fabs(d[k]) > limit:
                q += 1
    out_arr = np.empty(q, dtype=np.int64)
    cdef i64[::1] out = out_arr
    q = 0
    with nogil:
        for k in range(lo, hi):
            if fabs(d[k]) > limit:
                out[q] = k
                q += 1
    return out_arr


def displacements(const i64[::1] t, const i64[::1] i):
    """d_k = t_k - (the passage interpolated from its two neighbours) of one piece (ticks,
    float64), for int64 ticks ``t`` and cycle indices ``i``; the ends extrapolated from
    the next two (outliers.displacements)."""
    cdef Py_ssize_t n = t.shape[0], k
    d_arr = np.zeros(n)
    if n < 3:
        return d_arr
    cdef double[::1] d = d_arr
    cdef double g1, g2, h1, h2
    with nogil:
        for k in range(1, n - 1):
            g1 = <double>(i[k] - i[k - 1])
            g2 = <double>(i[k + 1] - i[k])
            d[k] = (<double>(t[k] - t[k - 1]) * g2 - <double>(t[k + 1] - t[k]) * g1) / (g1 + g2)
        g1 = <double>(i[1] - i[0])
        g2 = <double>(i[2] - i[1])
        d[0] = -(<double>(t[1] - t[0]) - <double>(t[2] - t[1]) * g1 / g2)
        h1 = <double>(i[n - 2] - i[n - 3])
        h2 = <double>(i[n - 1] - i[n - 2])
        d[n - 1] = <double>(t[n - 1] - t[n - 2]) - <double>(t[n - 2] - t[n - 3]) * h2 / h1
    return d_arr
