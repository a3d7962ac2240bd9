# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled loops of the chronometry fit (sphbench.analysis.chronometry): a piece's times,
its centred sums, the residuals and their sum of squares, the consecutive periods; and the
moments of a series.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from sphbench.analysis._threads import halves, over

from libc.math cimport INFINITY, fma, sqrt

ctypedef long long i64


def centred_sums(const double[::1] t, const double[::1] i, double scale):
    """Two-pass sums of one piece: means, then with u = (i - mean_i) / scale,
    (S_uu, S_ut, S_u3, S_u4, S_u2t, S_u2, S_t) and the raw S_ii, S_it (centred)."""
    cdef Py_ssize_t n = t.shape[0], k
    cdef double mi = 0.0, mt = 0.0
    cdef double sii = 0.0, sit = 0.0
    cdef double su2 = 0.0, su3 = 0.0, su4 = 0.0, sut = 0.0, su2t = 0.0, st = 0.0
    cdef double di, dt, u, u2
    with nogil:
        for k in range(n):
            mi += i[k]
            mt += t[k]
        mi /= n
        mt /= n
        for k in range(n):
            di = i[k] - mi
            dt = t[k] - mt
            sii += di * di
            sit += di * dt
            u = di / scale
            u2 = u * u
            su2 += u2
            su3 += u2 * u
            su4 += u2 * u2
            sut += u * dt
            su2t += u2 * dt
            st += dt
    return mi, mt, sii, sit, su2, su3, su4, sut, su2t, st


def moments(const double[::1] x):
    """(mean, sample standard deviation, min, max) in two passes."""
    cdef Py_ssize_t n = x.shape[0], k
    cdef double m = 0.0, lo = INFINITY, hi = -INFINITY, v = 0.0
    if n == 0:
        raise ZeroDivisionError("moments of an empty series")
    with nogil:
        for k in range(n):
            m += x[k]
            if x[k] < lo:
                lo = x[k]
            if x[k] > hi:
                hi = x[k]
        m /= n
        for k in range(n):
            v += (x[k] - m) * (x[k] - m)
    return m, (sqrt(v / (n - 1)) if n > 1 else 0.0), lo, hi


def quadratic_ssr(const double[::1] t, const double[::1] i, double mi, double mt,
                  double scale, double b0, double b1, double c):
    """Sum of squared residuals of t - mt = b0 u + b1 u^2 + c, u = (i - mi) / scale."""
    cdef double s = 0.0, u, r
    cdef Py_ssize_t k
    with nogil:
        for k in range(t.shape[0]):
            u = (i[k] - mi) / scale
            r = t[k] - mt - b0 * u - b1 * u * u - c
            s += r * r
    return s


def _count_periods(const double[::1] i, Py_ssize_t lo, Py_ssize_t hi):
    """The periods ending at k in [max(lo, 1), hi): where the index advanced by one."""
    cdef Py_ssize_t k, q = 0
    with nogil:
        for k in range(lo if lo > 1 else 1, hi):
            if i[k] - i[k - 1] == 1.0:
                q += 1
    return q


def _fill_periods(const double[::1] t, const double[::1] i, double[::1] out, Py_ssize_t at,
                  Py_ssize_t lo, Py_ssize_t hi):
    cdef Py_ssize_t k, q = at
    with nogil:
        for k in range(lo if lo > 1 else 1, hi):
            if i[k] - i[k - 1] == 1.0:
                out[q] = t[k] - t[k - 1]
                q += 1


def consecutive_periods(const double[::1] t, const double[::1] i):
    """t[k] - t[k-1] wherever the cycle index advanced by exactly one (s): counted, then
    filled in place, the halves of a long piece in two threads."""
    cdef Py_ssize_t n = t.shape[0]
    if n < 2:
        return np.empty(0)
    ranges = halves(n)
    counts = over(lambda lo, hi: _count_periods(i, lo, hi), ranges)
    out = np.empty(sum(counts))
    at = {lo: int(sum(counts[:j])) for j, (lo, _) in enumerate(ranges)}
    over(lambda lo, hi: _fill_periods(t, i, out, at[lo], lo, hi), ranges)
    return out


def _residuals_into(const double[::1] t, const double[::1] i, double period, double c,
                    double[::1] r, Py_ssize_t lo, Py_ssize_t hi):
    cdef Py_ssize_t k
    cdef double s = 0.0, v
    with nogil:
        for k in range(lo, hi):
            # the product and the difference rounded once: at a month's t ~ 3e6 s the
            # product alone would round by 3e-10 s, a thousandth of the counter's tick
            v = fma(-period, i[k], t[k]) - c
            r[k] = v
            s += v * v
    return s


def linear_residuals(const double[::1] t, const double[::1] i, double period, double c):
    """r = t - period i - c (s) and the sum of r^2, in one pass (the halves of a long piece
    in two threads, their sums added in order)."""
    cdef Py_ssize_t n = t.shape[0]
    r_arr = np.empty(n)
    sums = over(lambda lo, hi: _residuals_into(t, i, period, c, r_arr, lo, hi), halves(n))
    return r_arr, float(sum(sums))


def _times_into(const i64[::1] ticks, const i64[::1] index, double frequency_hz,
                double[::1] t, double[::1] i, Py_ssize_t lo, Py_ssize_t hi):
    cdef Py_ssize_t k
    cdef i64 t0 = ticks[0]
    cdef double inv = 1.0 / frequency_hz
    with nogil:
        for k in range(lo, hi):
            t[k] = (ticks[k] - t0) * inv
            i[k] = index[k]


def piece_times(const i64[::1] ticks, const i64[::1] index, double frequency_hz):
    """(t, i) of a piece as float64: seconds from its first tick, and the cycle index."""
    cdef Py_ssize_t n = ticks.shape[0]
    t_arr = np.empty(n)
    i_arr = np.empty(n)
    if n == 0:
        return t_arr, i_arr
    over(lambda lo, hi: _times_into(ticks, index, frequency_hz, t_arr, i_arr, lo, hi), halves(n))
    return t_arr, i_arr
