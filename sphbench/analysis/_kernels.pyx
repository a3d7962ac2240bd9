# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled single-pass sums for month-long runs (Cython, built at install).

Each function is one or two passes over arrays that numpy would walk several times (or
allocate temporaries for); they take and return numpy arrays and floats, SI units as their
callers document. The loops release the GIL: the per-tau loops of the deviations and the
lag-1 sums are dealt to two threads where a series is long enough to pay for them.
"""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from libc.math cimport INFINITY, fabs, floor, fma, log, rint, sqrt

ctypedef long long i64

# a series this long or longer has its per-tau sums dealt to LANES threads
THREADED_POINTS = 1 << 20
LANES = max(1, min(2, os.cpu_count() or 1))
_pool = None


def _executor():
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(LANES, thread_name_prefix="sphbench-sums")
    return _pool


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
        jobs = [_executor().submit(_lane_sums, x, p, ms, which, acc_a, acc_m, acc_h, ends,
                                   g, LANES) for g in range(LANES)]
        for j in jobs:
            j.result()
    else:
        _lane_sums(x, p, ms, which, acc_a, acc_m, acc_h, ends, 0, 1)
    tot = ends + np.where(n - 2 * ms > 0, acc_a, 0.0)
    return ((acc_a, n - 2 * ms), (acc_m, np.maximum(n - 3 * ms + 1, 0)),
            (acc_h, np.maximum(n - 3 * ms, 0)), (tot, np.full(k, max(n - 2, 0))))


# the residual's rms, relative to the largest |z|, below which it is the rounding's alone
cdef double QUIET_RESIDUAL = 1e-14


cdef void _lag1_one(const double *x, Py_ssize_t nx, Py_ssize_t m, int dmax,
                    double *out) noexcept nogil:
    """decimated_lag1 into out[0..2]."""
    cdef Py_ssize_t n = (nx + m - 1) // m if m > 0 else 0, k
    cdef double c = (n - 1) / 2.0
    cdef double inv_h = 1.0 / (c if c > 1.0 else 1.0)
    cdef double s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, b0 = 0.0, b1 = 0.0, b2 = 0.0
    cdef double u, zk, u2, zmax = 0.0, quiet
    cdef double a[3][3]
    cdef double b[3]
    cdef double s[5]
    cdef double c0, c1, c2
    cdef double sv[3]
    cdef double svv[3]
    cdef double slag[3]
    cdef double first[3]
    cdef double last[3]
    cdef double r0, r1, v1, r, w1, w2, pr, pv1, pv2
    cdef double q0, l0, q1, l1, q2, l2, t0, t1, t2
    cdef double mean, den, num
    cdef int d, rr, qq
    cdef Py_ssize_t cnt
    out[0] = out[1] = out[2] = 0.0
    for k in range(n):
        u = (k - c) * inv_h
        zk = x[k * m]
        if fabs(zk) > zmax:
            zmax = fabs(zk)
        u2 = u * u
        s1 += u
        s2 += u2
        s3 += u2 * u
        s4 += u2 * u2
        b0 += zk
        b1 += u * zk
        b2 += u2 * zk
    s[0] = <double>n
    s[1] = s1
    s[2] = s2
    s[3] = s3
    s[4] = s4
    b[0] = b0
    b[1] = b1
    b[2] = b2
    for rr in range(3):
        for qq in range(3):
            a[rr][qq] = s[rr + qq]
    if not _solve3(a, b):
        return
    c0, c1, c2 = b[0], b[1], b[2]
    for d in range(3):
        sv[d] = svv[d] = slag[d] = first[d] = last[d] = 0.0
    u = (0 - c) * inv_h
    r0 = x[0] - c0 - c1 * u - c2 * u * u
    sv[0] = r0
    svv[0] = r0 * r0
    first[0] = r0
    last[0] = r0
    if n > 1:
        u = (1 - c) * inv_h
        r1 = x[m] - c0 - c1 * u - c2 * u * u
        v1 = r1 - r0
        sv[0] += r1
        svv[0] += r1 * r1
        slag[0] += r0 * r1
        sv[1] = v1
        svv[1] = v1 * v1
        first[1] = v1
        last[0] = r1
        last[1] = v1
        t0, q0, l0 = sv[0], svv[0], slag[0]
        t1, q1, l1 = sv[1], svv[1], 0.0
        t2, q2, l2 = 0.0, 0.0, 0.0
        pr, pv1, pv2 = r1, v1, 0.0
        for k in range(2, n):
            u = (k - c) * inv_h
            r = x[k * m] - c0 - c1 * u - c2 * u * u
            w1 = r - pr
            w2 = w1 - pv1
            t0 += r
            q0 += r * r
            l0 += pr * r
            t1 += w1
            q1 += w1 * w1
            l1 += pv1 * w1
            t2 += w2
            q2 += w2 * w2
            l2 += pv2 * w2
            pr, pv1, pv2 = r, w1, w2
        # the second difference's first value has no predecessor: l2 took 0 * v2[0]
        if n > 2:
            u = (2 - c) * inv_h
            first[2] = ((x[2 * m] - c0 - c1 * u - c2 * u * u) - r1) - v1
            last[2] = pv2
        last[0] = pr
        last[1] = pv1
        sv[0], svv[0], slag[0] = t0, q0, l0
        sv[1], svv[1], slag[1] = t1, q1, l1
        sv[2], svv[2], slag[2] = t2, q2, l2
    # a residual no larger than the rounding of z (a series constant to its last digits,
    # such as a rounding with nothing left beside it) has no correlation to measure: its
    # r1 would be the rounding's, anything in [-1, 1], and is taken as 0
    quiet = QUIET_RESIDUAL * zmax
    for d in range((dmax if dmax < 2 else 2) + 1):
        cnt = n - d
        if cnt < 3:
            break
        mean = sv[d] / cnt
        den = svv[d] - cnt * mean * mean
        num = slag[d] - mean * (2.0 * sv[d] - first[d] - last[d]) + (cnt - 1) * mean * mean
        out[d] = num / den if den > cnt * quiet * quiet else 0.0


cdef bint _solve3(double a[3][3], double b[3]) noexcept nogil:
    """Solve a z = b in place (b becomes z) by Gaussian elimination with partial pivoting;
    False for a singular a."""
    cdef int col, row, piv, j
    cdef double best, f, tmp
    for col in range(3):
        piv = col
        best = fabs(a[col][col])
        for row in range(col + 1, 3):
            if fabs(a[row][col]) > best:
                best = fabs(a[row][col])
                piv = row
        if best == 0.0:
            return False
        if piv != col:
            for j in range(3):
                tmp = a[col][j]
                a[col][j] = a[piv][j]
                a[piv][j] = tmp
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        for row in range(col + 1, 3):
            f = a[row][col] / a[col][col]
            for j in range(col, 3):
                a[row][j] -= f * a[col][j]
            b[row] -= f * b[col]
    for col in range(2, -1, -1):
        tmp = b[col]
        for j in range(col + 1, 3):
            tmp -= a[col][j] * b[j]
        b[col] = tmp / a[col][col]
    return True


def decimated_lag1(const double[::1] x, Py_ssize_t m, int dmax):
    """Lag-1 autocorrelations r1[d], d = 0..2, of the d-th differences of z = x[::m]
    after a quadratic in the index is removed from z (Riley & Greenhall's noise
    identification), in two passes and without copying z. ``dmax`` is at most 2."""
    out_arr = np.zeros(3)
    cdef double[::1] out = out_arr
    if x.shape[0] == 0:
        return out_arr
    with nogil:
        _lag1_one(&x[0], x.shape[0], m, dmax, &out[0])
    return out_arr


def _lag1_lane(const double[::1] x, const i64[::1] ms, const i64[::1] lane, i64 g, int dmax,
               double[:, ::1] out):
    cdef Py_ssize_t q
    with nogil:
        for q in range(ms.shape[0]):
            if lane[q] == g:
                _lag1_one(&x[0], x.shape[0], ms[q], dmax, &out[q, 0])


def decimated_lag1_many(x, ms, dmax):
    """decimated_lag1 at every averaging factor of ``ms``, one row each, the factors
    dealt to the threads by their work (n / m points each: m = 1 is half of an octave set)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    ms = np.ascontiguousarray(ms, dtype=np.int64)
    out = np.zeros((ms.size, 3))
    if x.size == 0 or ms.size == 0:
        return out
    lanes = LANES if x.size >= THREADED_POINTS else 1
    lanes = max(1, min(lanes, ms.size))
    lane = np.zeros(ms.size, dtype=np.int64)
    load = np.zeros(lanes)
    for q in np.argsort(ms, kind="stable"):  # the largest jobs first, each to the idlest lane
        g = int(np.argmin(load))
        lane[q] = g
        load[g] += x.shape[0] / max(int(ms[q]), 1)
    if lanes == 1:
        _lag1_lane(x, ms, lane, 0, dmax, out)
    else:
        jobs = [_executor().submit(_lag1_lane, x, ms, lane, g, dmax, out) for g in range(lanes)]
        for j in jobs:
            j.result()
    return out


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


cdef void _weight_forms_c(const double *i, const double *w, const double *poly, bint use_poly,
                          Py_ssize_t n, Py_ssize_t bins, double *wb, double *ib, double *cnt,
                          double *s2_out, double *s_out) noexcept nogil:
    cdef double lo = i[0]
    cdef double width = (i[n - 1] - lo) / bins + 1e-12
    cdef double inv_width = 1.0 / width
    cdef double centre = i[n // 2]
    cdef double mi = poly[0], scale = poly[1], c0 = poly[2], c1 = poly[3], c2 = poly[4]
    cdef double s2 = 0.0, p0 = 0.0, p1 = 0.0, s = 0.0, u, wk, x
    cdef Py_ssize_t k, q
    for k in range(n):
        if use_poly:
            u = (i[k] - mi) / scale
            wk = c0 * u + c1 * u * u + c2
        else:
            wk = w[k]
        x = i[k] - centre
        s2 += wk * wk
        s += wk * (x * p0 - p1)
        p0 += wk
        p1 += wk * x
        q = <Py_ssize_t>((i[k] - lo) * inv_width)
        if q > bins - 1:
            q = bins - 1
        wb[q] += wk
        ib[q] += i[k]
        cnt[q] += 1.0
    for q in range(bins):
        ib[q] = ib[q] / cnt[q] if cnt[q] > 0 else lo + (q + 0.5) * width
    s2_out[0] = s2
    s_out[0] = -s


def _weight_forms(const double[::1] i, const double[::1] w, const double[::1] poly,
                  bint use_poly, Py_ssize_t bins):
    cdef Py_ssize_t n = i.shape[0]
    wb_arr = np.zeros(bins)
    ib_arr = np.zeros(bins)
    cnt_arr = np.zeros(bins)
    if n == 0:
        return 0.0, 0.0, wb_arr, ib_arr
    cdef double[::1] wb = wb_arr
    cdef double[::1] ib = ib_arr
    cdef double[::1] cnt = cnt_arr
    cdef double s2 = 0.0, s = 0.0
    cdef const double *wp = &w[0] if w.shape[0] else NULL
    with nogil:
        _weight_forms_c(&i[0], wp, &poly[0], use_poly, n, bins, &wb[0], &ib[0], &cnt[0],
                        &s2, &s)
    return s2, s, wb_arr, ib_arr


def weight_forms(i, w, bins):
    """For weights ``w`` over cycle indices ``i`` (sorted): sum w^2, -1/2 sum sum w_a w_b
    |i_a - i_b| (the variance of sum w x for a random walk x of unit step when sum w = 0, by
    prefix sums in one pass), and ``w`` summed into ``bins`` equal bins along i with the
    mean i of each bin (for binned_form)."""
    return _weight_forms(np.ascontiguousarray(i, dtype=np.float64),
                         np.ascontiguousarray(w, dtype=np.float64), np.zeros(5), False,
                         int(bins))


def polynomial_weight_forms(i, mi, scale, c0, c1, c2, bins):
    """weight_forms for the polynomial weights w = c0 u + c1 u^2 + c2, u = (i - mi) / scale
    (computed in the pass, never stored)."""
    poly = np.array([mi, scale, c0, c1, c2], dtype=np.float64)
    return _weight_forms(np.ascontiguousarray(i, dtype=np.float64), np.zeros(0), poly, True,
                         int(bins))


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


def lag_forms(const double[::1] centre, const double[::1] wb):
    """(sum_ab w_a w_b d^2 ln d, sum_ab w_a w_b d^3), d = |centre_a - centre_b|: the
    quadratic forms of binned weights under the generalised covariances of flicker and
    random-walk FM (noise.linear_estimate_variance), without the bins-by-bins matrices."""
    cdef Py_ssize_t n = centre.shape[0], a, b
    cdef double f = 0.0, r = 0.0, d, ww, fa, ra
    with nogil:
        for a in range(n):
            fa = 0.0
            ra = 0.0
            for b in range(a + 1, n):
                d = fabs(centre[a] - centre[b])
                if d > 0:
                    fa += wb[b] * d * d * log(d)
                    ra += wb[b] * d * d * d
            f += wb[a] * fa
            r += wb[a] * ra
    return 2.0 * f, 2.0 * r


cdef bint _solve_small(double *g, double *x, int k) noexcept nogil:
    """Solve the k x k system g x = x (g row-major, overwritten; x the right-hand side,
    replaced by the solution) by Gaussian elimination with partial pivoting; False where a
    pivot vanishes."""
    cdef int col, row, piv, j
    cdef double best, f, tmp
    for col in range(k):
        piv = col
        best = fabs(g[col * k + col])
        for row in range(col + 1, k):
            if fabs(g[row * k + col]) > best:
                best = fabs(g[row * k + col])
                piv = row
        if best <= 1e-300:
            return False
        if piv != col:
            for j in range(k):
                tmp = g[col * k + j]
                g[col * k + j] = g[piv * k + j]
                g[piv * k + j] = tmp
            tmp = x[col]
            x[col] = x[piv]
            x[piv] = tmp
        for row in range(col + 1, k):
            f = g[row * k + col] / g[col * k + col]
            for j in range(col, k):
                g[row * k + j] -= f * g[col * k + j]
            x[row] -= f * x[col]
    for col in range(k - 1, -1, -1):
        tmp = x[col]
        for j in range(col + 1, k):
            tmp -= g[col * k + j] * x[j]
        x[col] = tmp / g[col * k + col]
    return True


def nnls_subsets(const double[:, ::1] a, const double[::1] b, const unsigned char[:, ::1] masks):
    """Non-negative least squares of a x = b for a handful of columns (at most 8), exactly:
    the best of the unconstrained fits on each subset of columns (the rows of ``masks``, in
    order) whose coefficients are all >= 0, from the normal equations of the columns scaled
    to unit norm; a subset whose system is singular is passed over (its fitted values are
    some smaller subset's). Zeros where no subset fits better than nothing."""
    cdef Py_ssize_t m = a.shape[0], k = a.shape[1], s, i, j, q, p, ns = masks.shape[0]
    if k > 8:
        raise ValueError("nnls_subsets: at most 8 columns")
    out_arr = np.zeros(k)
    cdef double[::1] out = out_arr
    cdef double norm[8]
    cdef double gram[64]
    cdef double rhs[8]
    cdef double g[64]
    cdef double x[8]
    cdef double c[8]
    cdef int idx[8]
    cdef double bb = 0.0, ssr, best = INFINITY, v
    cdef bint ok
    with nogil:
        for j in range(k):
            v = 0.0
            for i in range(m):
                v += a[i, j] * a[i, j]
            norm[j] = sqrt(v) if v > 0 else 1.0
        for i in range(m):
            bb += b[i] * b[i]
        for j in range(k):
            v = 0.0
            for i in range(m):
                v += a[i, j] / norm[j] * b[i]
            rhs[j] = v
            for q in range(j, k):
                v = 0.0
                for i in range(m):
                    v += (a[i, j] / norm[j]) * (a[i, q] / norm[q])
                gram[j * k + q] = v
                gram[q * k + j] = v
        for s in range(ns):
            p = 0
            for j in range(k):
                if masks[s, j]:
                    idx[p] = <int>j
                    p += 1
            for i in range(p):
                x[i] = rhs[idx[i]]
                for j in range(p):
                    g[i * p + j] = gram[idx[i] * k + idx[j]]
            if not _solve_small(g, x, <int>p):
                continue
            ok = True
            for j in range(k):
                c[j] = 0.0
            for i in range(p):
                c[idx[i]] = x[i]
                if x[i] < 0:
                    ok = False
            if not ok:
                continue
            ssr = bb
            for i in range(k):
                ssr -= 2.0 * c[i] * rhs[i]
                for j in range(k):
                    ssr += c[i] * gram[i * k + j] * c[j]
            if ssr < bb and ssr < best:
                best = ssr
                for j in range(k):
                    out[j] = c[j] / norm[j]
    return out_arr
