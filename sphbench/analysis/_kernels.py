"""Compiled single-pass sums for month-long runs (numba, cached on disk)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True)
def centred_sums(t, i, scale):
    """Two-pass sums of one piece: means, then with u = (i - mean_i) / scale,
    (S_uu, S_ut, S_u3, S_u4, S_u2t, S_u2, S_t) and the raw S_ii, S_it (centred)."""
    n = t.shape[0]
    mi = 0.0
    mt = 0.0
    for k in range(n):
        mi += i[k]
        mt += t[k]
    mi /= n
    mt /= n
    sii = sit = 0.0
    su2 = su3 = su4 = sut = su2t = st = 0.0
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


@njit(cache=True, parallel=True, fastmath=True)
def _oadev_sums(x, ms):
    n = x.shape[0]
    acc = np.zeros(ms.shape[0])
    for q in prange(ms.shape[0]):
        m = ms[q]
        a = 0.0
        for j in range(n - 2 * m):
            d = x[j + 2 * m] - 2.0 * x[j + m] + x[j]
            a += d * d
        acc[q] = a
    return acc


@njit(cache=True, parallel=True)
def _mdev_sums(x, ms):
    n = x.shape[0]
    acc = np.zeros(ms.shape[0])
    for q in prange(ms.shape[0]):
        m = ms[q]
        count = n - 3 * m + 1
        if count <= 0:
            continue
        v = 0.0
        for j in range(m):
            v += x[j + 2 * m] - 2.0 * x[j + m] + x[j]
        s = v * v
        for j in range(count - 1):
            v += x[j + 3 * m] - 3.0 * x[j + 2 * m] + 3.0 * x[j + m] - x[j]
            s += v * v
        acc[q] = s
    return acc


def allan_sums(x, ms):
    """For each averaging factor m: the sum of squared second differences (overlapping
    Allan) and of squared m-long sums of them (modified Allan), with their counts."""
    n = x.shape[0]
    return (_oadev_sums(x, ms), n - 2 * ms, _mdev_sums(x, ms), np.maximum(n - 3 * ms + 1, 0))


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


@njit(cache=True)
def quadratic_ssr(t, i, mi, mt, scale, b0, b1, c):
    """Sum of squared residuals of t - mt = b0 u + b1 u^2 + c, u = (i - mi) / scale."""
    s = 0.0
    for k in range(t.shape[0]):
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


@njit(cache=True)
def consecutive_periods(t, i):
    """t[k] - t[k-1] wherever the cycle index advanced by exactly one (s)."""
    n = t.shape[0]
    out = np.empty(max(n - 1, 0))
    q = 0
    for k in range(1, n):
        if i[k] - i[k - 1] == 1.0:
            out[q] = t[k] - t[k - 1]
            q += 1
    return out[:q]
