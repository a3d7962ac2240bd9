# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled search of the counter's rounding (sphbench.analysis.rounding): the scatter a
sawtooth of each phase leaves in a residual.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from libc.math cimport floor, sqrt

ctypedef long long i64


def sawtooth_rms(const double[::1] frac, const double[::1] r, const double[::1] phis):
    """For each phase phi of ``phis`` (ticks): the rms about its mean of r - s, where
    s = floor(frac + phi) - (frac + phi) is the counter's rounding for that phase (the
    scatter a sawtooth of that phase leaves in the residual r, ticks)."""
    cdef Py_ssize_t n = frac.shape[0], k, q
    out_arr = np.empty(phis.shape[0])
    cdef double[::1] out = out_arr
    cdef double phi, v, fl, d, s1, s2, shift
    if n == 0:
        out_arr[:] = np.nan
        return out_arr
    with nogil:
        for q in range(phis.shape[0]):
            phi = phis[q]
            # one pass, about a shift near the values (d is O(1) tick, its variance of
            # order 0.01: no cancellation to speak of)
            v = frac[0] + phi
            shift = r[0] - (floor(v) - v)
            s1 = 0.0
            s2 = 0.0
            for k in range(n):
                v = frac[k] + phi
                fl = <double>(<long long>v)  # floor by truncation, corrected below zero
                if fl > v:
                    fl -= 1.0
                d = r[k] - (fl - v) - shift
                s1 += d
                s2 += d * d
            s1 /= n
            d = s2 / n - s1 * s1
            out[q] = sqrt(d) if d > 0 else 0.0
    return out_arr
