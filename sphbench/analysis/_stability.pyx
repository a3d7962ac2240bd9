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


# The sums below keep four partial sums (over j mod 4) added at the end in a fixed order:
# the additions no longer wait on one another, so the loops run at the memory's pace (a
# single running sum chains every addition; numba's fastmath reordered them freely), and
# the result is the same on every machine.

cdef double _sq2(const double *x, Py_ssize_t m, Py_ssize_t j0, Py_ssize_t j1) noexcept nogil:
    """sum over j0 <= j < j1 of (x[j+2m] - 2 x[j+m] + x[j])^2."""
    cdef double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, d0, d1, d2, d3
    cdef Py_ssize_t j = j0
    cdef const double *x1 = x + m
    cdef const double *x2 = x + 2 * m
    while j + 4 <= j1:
        d0 = x2[j] - 2.0 * x1[j] + x[j]
        d1 = x2[j + 1] - 2.0 * x1[j + 1] + x[j + 1]
        d2 = x2[j + 2] - 2.0 * x1[j + 2] + x[j + 2]
        d3 = x2[j + 3] - 2.0 * x1[j + 3] + x[j + 3]
        a0 += d0 * d0
        a1 += d1 * d1
        a2 += d2 * d2
        a3 += d3 * d3
        j += 4
    while j < j1:
        d0 = x2[j] - 2.0 * x1[j] + x[j]
        a0 += d0 * d0
        j += 1
    return (a0 + a1) + (a2 + a3)


cdef double _sq3(const double *x, Py_ssize_t m, Py_ssize_t j0, Py_ssize_t j1) noexcept nogil:
    """sum over j0 <= j < j1 of (x[j+3m] - 3 x[j+2m] + 3 x[j+m] - x[j])^2."""
    cdef double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, e0, e1, e2, e3
    cdef Py_ssize_t j = j0
    cdef const double *x1 = x + m
    cdef const double *x2 = x + 2 * m
    cdef const double *x3 = x + 3 * m
    while j + 4 <= j1:
        e0 = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x[j]
        e1 = x3[j + 1] - 3.0 * x2[j + 1] + 3.0 * x1[j + 1] - x[j + 1]
        e2 = x3[j + 2] - 3.0 * x2[j + 2] + 3.0 * x1[j + 2] - x[j + 2]
        e3 = x3[j + 3] - 3.0 * x2[j + 3] + 3.0 * x1[j + 3] - x[j + 3]
        a0 += e0 * e0
        a1 += e1 * e1
        a2 += e2 * e2
        a3 += e3 * e3
        j += 4
    while j < j1:
        e0 = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x[j]
        a0 += e0 * e0
        j += 1
    return (a0 + a1) + (a2 + a3)


cdef void _sq23(const double *x, Py_ssize_t m, Py_ssize_t j1, double *a_out,
                double *h_out) noexcept nogil:
    """_sq2 and _sq3 over j < j1 in one pass (x read once)."""
    cdef double a0 = 0.0, a1 = 0.0, h0 = 0.0, h1 = 0.0, d0, d1, e0, e1
    cdef Py_ssize_t j = 0
    cdef const double *x1 = x + m
    cdef const double *x2 = x + 2 * m
    cdef const double *x3 = x + 3 * m
    while j + 2 <= j1:
        d0 = x2[j] - 2.0 * x1[j] + x[j]
        d1 = x2[j + 1] - 2.0 * x1[j + 1] + x[j + 1]
        e0 = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x[j]
        e1 = x3[j + 1] - 3.0 * x2[j + 1] + 3.0 * x1[j + 1] - x[j + 1]
        a0 += d0 * d0
        a1 += d1 * d1
        h0 += e0 * e0
        h1 += e1 * e1
        j += 2
    while j < j1:
        d0 = x2[j] - 2.0 * x1[j] + x[j]
        e0 = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x[j]
        a0 += d0 * d0
        h0 += e0 * e0
        j += 1
    a_out[0] = a0 + a1
    h_out[0] = h0 + h1


cdef void _sums_one(const double *x, const double *p, Py_ssize_t n, i64 m, int which,
                    double *acc_a, double *acc_m, double *acc_h) noexcept nogil:
    """The Allan (second differences), modified Allan (third differences of the prefix
    sums p) and Hadamard (third differences) sums of squares at factor m."""
    cdef Py_ssize_t end3 = n - 3 * m, end2 = n - 2 * m
    cdef double a = 0.0, h = 0.0
    if end3 < 0:
        end3 = 0
    if (which & 1) and (which & 4) and end3 > 0:
        # one pass for both over j < n - 3m, Allan's last m terms after
        _sq23(x, m, end3, &a, &h)
        acc_a[0] = a + _sq2(x, m, end3, end2)
        acc_h[0] = h
    else:
        if (which & 1) and end2 > 0:
            acc_a[0] = _sq2(x, m, 0, end2)
        if (which & 4) and end3 > 0:
            acc_h[0] = _sq3(x, m, 0, end3)
    if (which & 2) and n - 3 * m >= 0:
        # the last m-sum, at j = n - 3m, reaches p[n]
        acc_m[0] = _sq3(p, m, 0, end3 + 1)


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
