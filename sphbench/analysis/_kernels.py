"""Compiled single-pass sums for month-long runs (numba, cached on disk)."""

from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange


@njit(cache=True, parallel=True)
def centred_sums(t, i, scale):
    """Two-pass sums of one piece: means, then with u = (i - mean_i) / scale,
    (S_uu, S_ut, S_u3, S_u4, S_u2t, S_u2, S_t) and the raw S_ii, S_it (centred)."""
    n = t.shape[0]
    mi = 0.0
    mt = 0.0
    for k in prange(n):
        mi += i[k]
        mt += t[k]
    mi /= n
    mt /= n
    sii = sit = 0.0
    su2 = su3 = su4 = sut = su2t = st = 0.0
    for k in prange(n):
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


@njit(cache=True)
def moments(x):
    """(mean, sample standard deviation, min, max) in two passes."""
    n = x.shape[0]
    m = 0.0
    lo = np.inf
    hi = -np.inf
    for k in range(n):
        m += x[k]
        lo = min(lo, x[k])
        hi = max(hi, x[k])
    m /= n
    v = 0.0
    for k in range(n):
        v += (x[k] - m) ** 2
    return m, np.sqrt(v / (n - 1)) if n > 1 else 0.0, lo, hi


@njit(cache=True, parallel=True)
def quadratic_ssr(t, i, mi, mt, scale, b0, b1, c):
    """Sum of squared residuals of t - mt = b0 u + b1 u^2 + c, u = (i - mi) / scale."""
    s = 0.0
    for k in prange(t.shape[0]):
        u = (i[k] - mi) / scale
        r = t[k] - mt - b0 * u - b1 * u * u - c
        s += r * r
    return s


@njit(cache=True)
def _kept_before(keep, j):
    j -= 1
    while j >= 0 and not keep[j]:
        j -= 1
    return j


@njit(cache=True)
def index_piece(ticks, period, limit):
    """Cycle indexing of one piece (see indexing.py): returns (keep mask, cycle index of the
    kept passages, missed count). Of two passages closer than ``limit`` ticks, the one
    further from the time predicted by the passage before them is rejected; at the start of
    a piece, where nothing comes before, the one out of phase with the passage after them."""
    n = ticks.shape[0]
    keep = np.ones(n, dtype=np.bool_)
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
                if abs(fp - np.rint(fp)) < abs(fj - np.rint(fj)):
                    keep[j] = False
                else:
                    keep[prev] = False
            else:
                keep[j] = False
            continue
        k = max(1.0, np.rint((ticks[prev] - ticks[anchor]) / period))
        expect = ticks[anchor] + k * period
        if abs(ticks[j] - expect) < abs(ticks[prev] - expect):
            keep[prev] = False
        else:
            keep[j] = False
    kept = 0
    for j in range(n):
        if keep[j]:
            kept += 1
    index = np.empty(kept, dtype=np.int64)
    missed = 0
    last = -1
    q = 0
    for j in range(n):
        if not keep[j]:
            continue
        if last < 0:
            index[q] = 0
        else:
            step = max(1, int(np.rint((ticks[j] - ticks[last]) / period)))
            missed += step - 1
            index[q] = index[q - 1] + step
        last = j
        q += 1
    return keep, index, missed


SCAN_CHUNKS = 16  # the compacting scans below count, then fill, this many chunks in parallel


@njit(cache=True, parallel=True)
def consecutive_periods(t, i):
    """t[k] - t[k-1] wherever the cycle index advanced by exactly one (s)."""
    n = t.shape[0]
    if n < 2:
        return np.empty(0)
    chunks = min(SCAN_CHUNKS, n - 1)
    count = np.zeros(chunks + 1, dtype=np.int64)
    for c in prange(chunks):
        a = 1 + (n - 1) * c // chunks
        b = 1 + (n - 1) * (c + 1) // chunks
        q = 0
        for k in range(a, b):
            if i[k] - i[k - 1] == 1.0:
                q += 1
        count[c + 1] = q
    start = np.cumsum(count)
    out = np.empty(start[chunks])
    for c in prange(chunks):
        a = 1 + (n - 1) * c // chunks
        b = 1 + (n - 1) * (c + 1) // chunks
        q = start[c]
        for k in range(a, b):
            if i[k] - i[k - 1] == 1.0:
                out[q] = t[k] - t[k - 1]
                q += 1
    return out


@njit(cache=True, parallel=True)
def exceeding(d, lo, hi, limit):
    """Positions k in lo..hi-1 where |d[k]| > limit (int64, ascending)."""
    n = max(hi - lo, 0)
    chunks = max(1, min(SCAN_CHUNKS, n))
    count = np.zeros(chunks + 1, dtype=np.int64)
    for c in prange(chunks):
        q = 0
        for k in range(lo + n * c // chunks, lo + n * (c + 1) // chunks):
            if abs(d[k]) > limit:
                q += 1
        count[c + 1] = q
    start = np.cumsum(count)
    out = np.empty(start[chunks], dtype=np.int64)
    for c in prange(chunks):
        q = start[c]
        for k in range(lo + n * c // chunks, lo + n * (c + 1) // chunks):
            if abs(d[k]) > limit:
                out[q] = k
                q += 1
    return out


@njit(cache=True, parallel=True)
def piece_breaks(ticks, session, has_session, long_ticks):
    """(breaks, long): per passage, True where a new piece starts (the first passage, a
    tick that does not move forward, a new counter ``session`` where ``has_session``) and
    where it starts after a jump of more than ``long_ticks`` that is not such a break."""
    n = ticks.shape[0]
    breaks = np.zeros(n, dtype=np.bool_)
    long = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return breaks, long
    breaks[0] = True
    for k in prange(1, n):
        d = ticks[k] - ticks[k - 1]
        b = d <= 0
        if has_session and session[k] != session[k - 1]:
            b = True
        breaks[k] = b
        long[k] = (not b) and d > long_ticks
    return breaks, long


@njit(cache=True, fastmath=True)
def _sum_sq2(x0, x1, x2, n):
    """sum over j < n of (x2[j] - 2 x1[j] + x0[j])^2: the arrays are x offset by 0, m, 2m
    (views, so every index is a plain j >= 0 and the loop vectorises)."""
    a = 0.0
    for j in range(n):
        d = x2[j] - 2.0 * x1[j] + x0[j]
        a += d * d
    return a


@njit(cache=True, fastmath=True)
def _sum_sq3(x0, x1, x2, x3, n):
    """sum over j < n of (x3[j] - 3 x2[j] + 3 x1[j] - x0[j])^2 (views at 0, m, 2m, 3m)."""
    h = 0.0
    for j in range(n):
        e = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x0[j]
        h += e * e
    return h


@njit(cache=True, fastmath=True)
def _sum_sq23(x0, x1, x2, x3, n):
    """(_sum_sq2, _sum_sq3) over j < n in one pass."""
    a = 0.0
    h = 0.0
    for j in range(n):
        d = x2[j] - 2.0 * x1[j] + x0[j]
        a += d * d
        e = x3[j] - 3.0 * x2[j] + 3.0 * x1[j] - x0[j]
        h += e * e
    return a, h


@njit(cache=True, parallel=True)
def _deviation_sums(x, p, ms, which):
    """One pass per m over x (and its prefix sums p, p[k] = sum of x[:k]): the sums of
    squared second differences (Allan, ``which`` bit 1), of squared m-sums of them
    (modified Allan, bit 2; each m-sum a third difference of p) and of squared third
    differences (Hadamard, bit 4)."""
    n = x.shape[0]
    k = ms.shape[0]
    acc_a = np.zeros(k)
    acc_m = np.zeros(k)
    acc_h = np.zeros(k)
    do_a = (which & 1) != 0
    do_m = (which & 2) != 0
    do_h = (which & 4) != 0
    for q in prange(k):
        m = ms[q]
        end3 = max(n - 3 * m, 0)
        if do_a and do_h and end3 > 0:
            # one pass for both over j < n - 3m (x read once), Allan's last m terms after
            a, h = _sum_sq23(x, x[m:], x[2 * m:], x[3 * m:], end3)
            acc_a[q] = a + _sum_sq2(x[end3:], x[end3 + m:], x[end3 + 2 * m:], n - 2 * m - end3)
            acc_h[q] = h
        else:
            if do_a and n - 2 * m > 0:
                acc_a[q] = _sum_sq2(x, x[m:], x[2 * m:], n - 2 * m)
            if do_h and end3 > 0:
                acc_h[q] = _sum_sq3(x, x[m:], x[2 * m:], x[3 * m:], end3)
        if do_m and n - 3 * m >= 0:
            # the last m-sum, at j = n - 3m, reaches p[n]
            acc_m[q] = _sum_sq3(p, p[m:], p[2 * m:], p[3 * m:], end3 + 1)
    return acc_a, acc_m, acc_h


@njit(cache=True)
def _reflected_term(x, i, m):
    n = x.shape[0]
    lo = i - m
    hi = i + m
    xl = x[lo] if lo >= 0 else 2.0 * x[0] - x[-lo]
    xh = x[hi] if hi < n else 2.0 * x[n - 1] - x[2 * (n - 1) - hi]
    d = xl - 2.0 * x[i] + xh
    return d * d


@njit(cache=True, parallel=True)
def _reflected_ends(x, ms):
    """The part of the total-deviation sum (NIST SP 1065 eq. 25) that reaches beyond the
    record, where x is extended by reflection: centres i in 1..m-1 and n-m..n-2."""
    n = x.shape[0]
    out = np.zeros(ms.shape[0])
    for q in prange(ms.shape[0]):
        m = ms[q]
        a = 0.0
        first_end = min(m, n - 1)
        for i in range(1, first_end):
            a += _reflected_term(x, i, m)
        for i in range(max(n - m, first_end), n - 1):
            a += _reflected_term(x, i, m)
        out[q] = a
    return out


@njit(cache=True, parallel=True)
def prefix_sums(x):
    """p[k] = sum of x[:k], k = 0..n (n + 1 values), the chunks summed in parallel and then
    offset by the chunks before them."""
    n = x.shape[0]
    p = np.empty(n + 1)
    p[0] = 0.0
    chunks = max(1, min(SCAN_CHUNKS, n))
    total = np.zeros(chunks + 1)
    for c in prange(chunks):
        a = 0.0
        for k in range(n * c // chunks, n * (c + 1) // chunks):
            a += x[k]
            p[k + 1] = a
        total[c + 1] = a
    offset = np.cumsum(total)
    for c in prange(1, chunks):
        o = offset[c]
        for k in range(n * c // chunks, n * (c + 1) // chunks):
            p[k + 1] += o
    return p


def deviation_sums(x, ms, which=7):
    """For each averaging factor m: (Allan sum, count), (modified Allan sum, count),
    (Hadamard sum, count), (total sum, count); the interior of the total sum is the Allan
    sum itself. ``which``: bit 1 Allan and total, 2 modified, 4 Hadamard (zeros if unset)."""
    n = x.shape[0]
    if which & 2:
        p = prefix_sums(x)
    else:
        p = x[:1]
    a, mo, h = _deviation_sums(x, p, ms, which)
    # the reflected ends only where the total deviation is asked for (ohdev alone is
    # called dozens of times a run: the noise model's calibrated factors, the thermal
    # fit's leak draws)
    ends = _reflected_ends(x, ms) if which & 1 else np.zeros(ms.shape[0])
    tot = ends + np.where(n - 2 * ms > 0, a, 0.0)
    return ((a, n - 2 * ms), (mo, np.maximum(n - 3 * ms + 1, 0)), (h, np.maximum(n - 3 * ms, 0)),
            (tot, np.full(ms.shape[0], max(n - 2, 0))))


@njit(cache=True, fastmath=True)
def decimated_lag1(x, m, dmax):
    """Lag-1 autocorrelations r1[d], d = 0..2, of the d-th differences of z = x[::m]
    after a quadratic in the index is removed from z (Riley & Greenhall's noise
    identification), in two passes and without copying z. ``dmax`` is at most 2."""
    z = x[::m]  # a view: plain indices k >= 0, which the compiler need not wrap
    n = z.shape[0]
    c = (n - 1) / 2.0
    inv_h = 1.0 / max(c, 1.0)
    s1 = s2 = s3 = s4 = 0.0
    b0 = b1 = b2 = 0.0
    for k in range(n):
        u = (k - c) * inv_h
        zk = z[k]
        u2 = u * u
        s1 += u
        s2 += u2
        s3 += u2 * u
        s4 += u2 * u2
        b0 += zk
        b1 += u * zk
        b2 += u2 * zk
    s = np.array([float(n), s1, s2, s3, s4])
    b = np.array([b0, b1, b2])
    a = np.empty((3, 3))
    for r in range(3):
        for q in range(3):
            a[r, q] = s[r + q]
    coef = np.linalg.solve(a, b)
    # sums of v, v^2 and v[k] v[k+1] for the 0th, 1st and 2nd differences v of the residual
    # (scalar accumulators, no branch in the loop: the d-th difference starts at k = d)
    c0, c1, c2 = coef[0], coef[1], coef[2]

    def resid(k):
        u = (k - c) * inv_h
        return z[k] - c0 - c1 * u - c2 * u * u

    sv = np.zeros(3)
    svv = np.zeros(3)
    slag = np.zeros(3)
    first = np.zeros(3)
    last = np.zeros(3)
    r0 = resid(0)
    sv[0] = r0
    svv[0] = r0 * r0
    first[0] = r0
    last[0] = r0
    if n > 1:
        r1 = resid(1)
        v1 = r1 - r0
        sv[0] += r1
        svv[0] += r1 * r1
        slag[0] += r0 * r1
        sv[1] = v1
        svv[1] = v1 * v1
        first[1] = v1
        last[0] = r1
        last[1] = v1
        s0, q0, l0 = sv[0], svv[0], slag[0]
        s1, q1, l1 = sv[1], svv[1], 0.0
        s2, q2, l2 = 0.0, 0.0, 0.0
        pr, pv1, pv2 = r1, v1, 0.0
        for k in range(2, n):
            r = resid(k)
            w1 = r - pr
            w2 = w1 - pv1
            s0 += r
            q0 += r * r
            l0 += pr * r
            s1 += w1
            q1 += w1 * w1
            l1 += pv1 * w1
            s2 += w2
            q2 += w2 * w2
            l2 += pv2 * w2
            pr, pv1, pv2 = r, w1, w2
        # the second difference's first value has no predecessor: l2 took 0 * v2[0]
        if n > 2:
            first[2] = (resid(2) - r1) - v1
            last[2] = pv2
        last[0] = pr
        last[1] = pv1
        sv[0], svv[0], slag[0] = s0, q0, l0
        sv[1], svv[1], slag[1] = s1, q1, l1
        sv[2], svv[2], slag[2] = s2, q2, l2
    out = np.zeros(3)
    for d in range(min(dmax, 2) + 1):
        cnt = n - d
        if cnt < 3:
            break
        mean = sv[d] / cnt
        den = svv[d] - cnt * mean * mean
        num = slag[d] - mean * (2.0 * sv[d] - first[d] - last[d]) + (cnt - 1) * mean * mean
        out[d] = num / den if den > 0 else 0.0
    return out


@njit(cache=True, parallel=True)
def _lag1_lanes(x, ms, lane, lanes, dmax):
    out = np.zeros((ms.shape[0], 3))
    for g in prange(lanes):
        for q in range(ms.shape[0]):
            if lane[q] == g:
                out[q] = decimated_lag1(x, ms[q], dmax)
    return out


def decimated_lag1_many(x, ms, dmax):
    """decimated_lag1 at every averaging factor of ``ms``, one row each, the factors
    dealt to the cores by their work (n / m points each: m = 1 is half of an octave set)."""
    ms = np.asarray(ms, dtype=np.int64)
    lanes = max(1, min(get_num_threads(), ms.size))
    lane = np.zeros(ms.size, dtype=np.int64)
    load = np.zeros(lanes)
    for q in np.argsort(ms, kind="stable"):  # the largest jobs first, each to the idlest lane
        g = int(np.argmin(load))
        lane[q] = g
        load[g] += x.shape[0] / max(int(ms[q]), 1)
    return _lag1_lanes(x, ms, lane, lanes, dmax)


@njit(cache=True, fastmath=True, parallel=True)
def linear_residuals(t, i, period, c, to_rate):
    """r = t - period i - c (s), e = to_rate r (s/day) and the sum of r^2, in one pass."""
    n = t.shape[0]
    r = np.empty(n)
    e = np.empty(n)
    s = 0.0
    for k in prange(n):
        v = t[k] - period * i[k] - c
        r[k] = v
        e[k] = to_rate * v
        s += v * v
    return r, e, s


FORM_CHUNKS = 8  # weight_forms' prefix sums run in this many chunks, shared between the cores


@njit(cache=True, fastmath=True)
def _forms_chunk(i, w, poly, use_poly, lo_k, hi_k, centre, lo, inv_width, bins, wb, ib,
                 cnt):
    """weight_forms over passages lo_k..hi_k-1 with prefix sums started at zero: (sum w^2,
    sum w (x p0 - p1), sum w, sum w x), the bins accumulated into wb, ib, cnt. The weights
    are ``w``, or with ``use_poly`` the polynomial ``poly`` = (mi, scale, c0, c1, c2)."""
    mi, scale, c0, c1, c2 = poly[0], poly[1], poly[2], poly[3], poly[4]
    s2 = 0.0
    p0 = 0.0
    p1 = 0.0
    s = 0.0
    for k in range(lo_k, hi_k):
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
        q = min(int((i[k] - lo) * inv_width), bins - 1)
        wb[q] += wk
        ib[q] += i[k]
        cnt[q] += 1.0
    return s2, s, p0, p1


@njit(cache=True, parallel=True)
def _weight_forms(i, w, poly, use_poly, bins):
    n = i.shape[0]
    wb = np.zeros(bins)
    ib = np.zeros(bins)
    cnt = np.zeros(bins)
    if n == 0:
        return 0.0, 0.0, wb, ib
    lo = i[0]
    width = (i[n - 1] - lo) / bins + 1e-12
    inv_width = 1.0 / width
    centre = i[n // 2]
    chunks = FORM_CHUNKS if n >= 65536 else 1
    part = np.zeros((chunks, 4))
    cwb = np.zeros((chunks, bins))
    cib = np.zeros((chunks, bins))
    ccnt = np.zeros((chunks, bins))
    for c in prange(chunks):
        a = n * c // chunks
        b = n * (c + 1) // chunks
        r = _forms_chunk(i, w, poly, use_poly, a, b, centre, lo, inv_width, bins, cwb[c], cib[c],
                         ccnt[c])
        part[c, 0], part[c, 1], part[c, 2], part[c, 3] = r
    # each chunk's prefix sums start where the chunks before it end:
    # sum w (x (P0 + p0) - (P1 + p1)) = s_chunk + P0 sum w x - P1 sum w
    s2 = 0.0
    s = 0.0
    p0 = 0.0
    p1 = 0.0
    for c in range(chunks):
        s2 += part[c, 0]
        s += part[c, 1] + p0 * part[c, 3] - p1 * part[c, 2]
        p0 += part[c, 2]
        p1 += part[c, 3]
    for c in range(chunks):
        for q in range(bins):
            wb[q] += cwb[c, q]
            ib[q] += cib[c, q]
            cnt[q] += ccnt[c, q]
    for q in range(bins):
        ib[q] = ib[q] / cnt[q] if cnt[q] > 0 else lo + (q + 0.5) * width
    return s2, -s, wb, ib


def weight_forms(i, w, bins):
    """For weights ``w`` over cycle indices ``i`` (sorted): sum w^2, -1/2 sum sum w_a w_b
    |i_a - i_b| (the variance of sum w x for a random walk x of unit step when sum w = 0, by
    prefix sums in one pass), and ``w`` summed into ``bins`` equal bins along i with the
    mean i of each bin (for binned_form)."""
    return _weight_forms(i, w, np.zeros(5), False, bins)


def polynomial_weight_forms(i, mi, scale, c0, c1, c2, bins):
    """weight_forms for the polynomial weights w = c0 u + c1 u^2 + c2, u = (i - mi) / scale
    (computed in the pass, never stored)."""
    poly = np.array([mi, scale, c0, c1, c2], dtype=np.float64)
    return _weight_forms(i, np.zeros(0), poly, True, bins)


@njit(cache=True, parallel=True)
def piece_times(ticks, index, frequency_hz):
    """(t, i) of a piece as float64: seconds from its first tick, and the cycle index."""
    n = ticks.shape[0]
    t = np.empty(n)
    i = np.empty(n)
    t0 = ticks[0]
    inv = 1.0 / frequency_hz
    for k in prange(n):
        t[k] = (ticks[k] - t0) * inv
        i[k] = index[k]
    return t, i


@njit(cache=True, parallel=True)
def displacements(t, i):
    """d_k = t_k - (the passage interpolated from its two neighbours) of one piece (ticks,
    float64), for int64 ticks ``t`` and cycle indices ``i``; the ends extrapolated from
    the next two (outliers.displacements)."""
    n = t.shape[0]
    d = np.zeros(n)
    if n < 3:
        return d
    for k in prange(1, n - 1):
        g1 = float(i[k] - i[k - 1])
        g2 = float(i[k + 1] - i[k])
        d[k] = (float(t[k] - t[k - 1]) * g2 - float(t[k + 1] - t[k]) * g1) / (g1 + g2)
    g1 = float(i[1] - i[0])
    g2 = float(i[2] - i[1])
    d[0] = -(float(t[1] - t[0]) - float(t[2] - t[1]) * g1 / g2)
    h1 = float(i[n - 2] - i[n - 3])
    h2 = float(i[n - 1] - i[n - 2])
    d[n - 1] = float(t[n - 1] - t[n - 2]) - float(t[n - 2] - t[n - 3]) * h2 / h1
    return d
