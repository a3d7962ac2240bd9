# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled sums of the deviations (sphbench.analysis.stability): one pass per averaging
factor for the Allan, modified Allan and Hadamard sums (NIST SP 1065 eq. 14, 15, 18), the total
deviation's reflected ends (eq. 25), the prefix sums; the factors dealt to two threads for a
long series.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from sphbench.analysis._threads import LANES, THREADED_POINTS, executor

ctypedef long long i64


cdef void _sums_one(const double *x, const double *p, Py_ssize_t n, i64 m, int which,
                    double *acc_a, double *acc_m, double *acc_h) noexcept nogil:
    """The Allan (second differences), modified Allan (third differences of the prefix
    sums p) and Hadamard (third differences) sums of squares at factor m."""
    cdef Py_ssize_t end3 = n - 3 * m, end2 = n - 2 * m, j
    cdef double a = 0.0, h = 0.0, s = 0.0, d, e
    if end3 < 0:
        end3 = 0
    if (which & 1) and (which & 4) and end3 > 0:
        # one pass for both over j < n - 3m (x read once), Allan's last m terms after
        for j in range(end3):
            d = x[j + 2 * m] - 2.0 * x[j + m] + x[j]
            a += d * d
            e = x[j + 3 * m] - 3.0 * x[j + 2 * m] + 3.0 * x[j + m] - x[j]
            h += e * e
        for j in range(end3, end2):
            d = x[j + 2 * m] - 2.0 * x[j + m] + x[j]
            s += d * d
        acc_a[0] = a + s
        acc_h[0] = h
        s = 0.0
    else:
        if (which & 1) and end2 > 0:
            for j in range(end2):
                d = x[j + 2 * m] - 2.0 * x[j + m] + x[j]
                a += d * d
            acc_a[0] = a
        if (which & 4) and end3 > 0:
            for j in range(end3):
                e = x[j + 3 * m] - 3.0 * x[j + 2 * m] + 3.0 * x[j + m] - x[j]
                h += e * e
            acc_h[0] = h
    if (which & 2) and n - 3 * m >= 0:
        # the last m-sum, at j = n - 3m, reaches p[n]
        for j in range(end3 + 1):
            e = p[j + 3 * m] - 3.0 * p[j + 2 * m] + 3.0 * p[j + m] - p[j]
            s += e * e
        acc_m[0] = s


cdef inline double _reflected_term(const double *x, Py_ssize_t n, Py_ssize_t i,
                                   Py_ssize_t m) noexcept nogil:
    cdef Py_ssize_t lo = i - m, hi = i + m
    cdef double xl, xh, d
    xl = x[lo] if lo >= 0 else 2.0 * x[0] - x[-lo]
    xh = x[hi] if hi < n else 2.0 * x[n - 1] - x[2 * (n - 1) - hi]
    d = xl - 2.0 * x[i] + xh
    return d * d


cdef double _reflected_one(const double *x, Py_ssize_t n, Py_ssize_t m) noexcept nogil:
    """The part of the total-deviation sum (NIST SP 1065 eq. 25) that reaches beyond the
    record, where x is extended by reflection: centres i in 1..m-1 and n-m..n-2."""
    cdef double a = 0.0
    cdef Py_ssize_t i, first_end = m if m < n - 1 else n - 1, second
    for i in range(1, first_end):
        a += _reflected_term(x, n, i, m)
    second = n - m if n - m > first_end else first_end
    for i in range(second, n - 1):
        a += _reflected_term(x, n, i, m)
    return a


def prefix_sums(const double[::1] x):
    """p[k] = sum of x[:k], k = 0..n (n + 1 values)."""
    cdef Py_ssize_t n = x.shape[0], k
    p_arr = np.empty(n + 1)
    cdef double[::1] p = p_arr
    cdef double a = 0.0
    with nogil:
        p[0] = 0.0
        for k in range(n):
            a += x[k]
            p[k + 1] = a
    return p_arr


def _lane_sums(const double[::1] x, const double[::1] p, const i64[::1] ms, int which,
               double[::1] acc_a, double[::1] acc_m, double[::1] acc_h, double[::1] ends,
               Py_ssize_t lane, Py_ssize_t lanes):
    """_sums_one (and the reflected ends where ``which`` has bit 1) for the factors
    ms[lane::lanes]."""
    cdef Py_ssize_t n = x.shape[0], q
    cdef const double *pp = &p[0] if p.shape[0] else NULL
    q = lane
    with nogil:
        while q < ms.shape[0]:
            _sums_one(&x[0], pp, n, ms[q], which, &acc_a[q], &acc_m[q], &acc_h[q])
            if which & 1:
                ends[q] = _reflected_one(&x[0], n, ms[q])
            q += lanes


def deviation_sums(x, ms, which=7):
    """For each averaging factor m: (Allan sum, count), (modified Allan sum, count),
    (Hadamard sum, count), (total sum, count); the interior of the total sum is the Allan
    sum itself. ``which``: bit 1 Allan and total, 2 modified, 4 Hadamard (zeros if unset)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    ms = np.ascontiguousarray(ms, dtype=np.int64)
    n = x.shape[0]
    k = ms.shape[0]
    p = prefix_sums(x) if which & 2 else np.zeros(0)
    acc_a, acc_m, acc_h, ends = np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k)
    if n == 0 or k == 0:
        pass
    elif n >= THREADED_POINTS and LANES > 1 and k > 1:
        # the short taus cost as much as the long: deal them alternately
        jobs = [executor().submit(_lane_sums, x, p, ms, which, acc_a, acc_m, acc_h, ends,
                                   g, LANES) for g in range(LANES)]
        for j in jobs:
            j.result()
    else:
        _lane_sums(x, p, ms, which, acc_a, acc_m, acc_h, ends, 0, 1)
    tot = ends + np.where(n - 2 * ms > 0, acc_a, 0.0)
    return ((acc_a, n - 2 * ms), (acc_m, np.maximum(n - 3 * ms + 1, 0)),
            (acc_h, np.maximum(n - 3 * ms, 0)), (tot, np.full(k, max(n - 2, 0))))
