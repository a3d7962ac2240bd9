# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled loops of the chronometry fit (sphbench.analysis.chronometry): a piece's times,
its centred sums, the residuals and their sum of squares, the consecutive periods; and the
moments of a series.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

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


def consecutive_periods(const double[::1] t, const double[::1] i):
    """t[k] - t[k-1] wherever the cycle index advanced by exactly one (s)."""
    cdef Py_ssize_t n = t.shape[0], k, q = 0
    if n < 2:
        return np.empty(0)
    with nogil:
        for k in range(1, n):
            if i[k] - i[k - 1] == 1.0:
                q += 1
    out_arr = np.empty(q)
    cdef double[::1] out = out_arr
    q = 0
    with nogil:
        for k in range(1, n):
            if i[k] - i[k - 1] == 1.0:
                out[q] = t[k] - t[k - 1]
                q += 1
    return out_arr


def linear_residuals(const double[::1] t, const double[::1] i, double period, double c,
                     double to_rate):
    """r = t - period i - c (s), e = to_rate r (s/day) and the sum of r^2, in one pass."""
    cdef Py_ssize_t n = t.shape[0], k
    r_arr = np.empty(n)
    e_arr = np.empty(n)
    cdef double[::1] r = r_arr
    cdef double[::1] e = e_arr
    cdef double s = 0.0, v
    with nogil:
        for k in range(n):
            # the product and the difference rounded once: at a month's t ~ 3e6 s the
            # product alone would round by 3e-10 s, a thousandth of the counter's tick
            v = fma(-period, i[k], t[k]) - c
            r[k] = v
            e[k] = to_rate * v
            s += v * v
    return r_arr, e_arr, s


def piece_times(const i64[::1] ticks, const i64[::1] index, double frequency_hz):
    """(t, i) of a piece as float64: seconds from its first tick, and the cycle index."""
    cdef Py_ssize_t n = ticks.shape[0], k
    t_arr = np.empty(n)
    i_arr = np.empty(n)
    if n == 0:
        return t_arr, i_arr
    cdef double[::1] t = t_arr
    cdef double[::1] i = i_arr
    cdef i64 t0 = ticks[0]
    cdef double inv = 1.0 / frequency_hz
    with nogil:
        for k in range(n):
            t[k] = (ticks[k] - t0) * inv
            i[k] = index[k]
    return t_arr, i_arr
