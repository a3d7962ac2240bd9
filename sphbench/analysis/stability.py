"""Overlapping Allan deviation and modified Allan deviation of a time-error series.

Phase data x (s) sampled every tau0 (s), averaging factors m at octaves. Fused compiled
loops make one pass per averaging time. Confidence intervals: chi-square with the
equivalent degrees of freedom of white phase noise estimates (Greenhall and Riley's
simple formulas are not used; see docs/analysis.md), 68 % (1 sigma).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True)
def _oadev_sum(x, m):
    n = x.shape[0]
    acc = 0.0
    for j in range(n - 2 * m):
        d = x[j + 2 * m] - 2.0 * x[j + m] + x[j]
        acc += d * d
    return acc, n - 2 * m


@njit(cache=True)
def _mdev_sum(x, m):
    n = x.shape[0]
    count = n - 3 * m + 1
    if count <= 0:
        return 0.0, 0
    v = 0.0
    for i in range(m):
        v += x[i + 2 * m] - 2.0 * x[i + m] + x[i]
    acc = v * v
    for j in range(count - 1):
        v += x[j + 3 * m] - 3.0 * x[j + 2 * m] + 3.0 * x[j + m] - x[j]
        acc += v * v
    return acc, count


@dataclass
class AllanResult:
    """tau (s), deviations (dimensionless), and their 68 % intervals, per octave."""

    tau: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    adev_lo: np.ndarray
    adev_hi: np.ndarray
    mdev: np.ndarray
    mdev_lo: np.ndarray
    mdev_hi: np.ndarray
    n: np.ndarray


def octave_factors(n: int) -> np.ndarray:
    """m = 1, 2, 4, ... while at least four independent samples remain (3m < n - m)."""
    out = []
    m = 1
    while 4 * m < n:
        out.append(m)
        m *= 2
    return np.array(out, dtype=np.int64)


def oadev(x: np.ndarray, tau0: float, m: int) -> float:
    acc, count = _oadev_sum(np.ascontiguousarray(x, dtype=np.float64), int(m))
    return float(np.sqrt(acc / (2.0 * m * m * tau0 * tau0 * count)))


def mdev(x: np.ndarray, tau0: float, m: int) -> float:
    acc, count = _mdev_sum(np.ascontiguousarray(x, dtype=np.float64), int(m))
    return float(np.sqrt(acc / (2.0 * m**4 * tau0 * tau0 * count)))


def _interval(dev: float, edf: float) -> tuple[float, float]:
    from scipy.stats import chi2

    edf = max(edf, 1.0)
    lo = dev * np.sqrt(edf / chi2.ppf(0.84, edf))
    hi = dev * np.sqrt(edf / chi2.ppf(0.16, edf))
    return float(lo), float(hi)


def allan(x: np.ndarray, tau0: float, factors: np.ndarray | None = None) -> AllanResult:
    x = np.ascontiguousarray(x, dtype=np.float64)
    ms = octave_factors(x.size) if factors is None else np.asarray(factors, dtype=np.int64)
    ad, md, lo_a, hi_a, lo_m, hi_m = [], [], [], [], [], []
    for m in ms:
        a, b = oadev(x, tau0, m), mdev(x, tau0, m)
        ad.append(a)
        md.append(b)
        # white-PM style edf: independent second differences in the record
        edf = max((x.size - 2 * m) / m, 1.0)
        la, ha = _interval(a, edf)
        lm, hm = _interval(b, max((x.size - 3 * m + 1) / m, 1.0))
        lo_a.append(la)
        hi_a.append(ha)
        lo_m.append(lm)
        hi_m.append(hm)
    return AllanResult(ms * tau0, ms, np.array(ad), np.array(lo_a), np.array(hi_a),
                       np.array(md), np.array(lo_m), np.array(hi_m),
                       np.full(ms.size, x.size))


def regular_phase(t: np.ndarray, i: np.ndarray, period: float) -> tuple[np.ndarray, int]:
    """Time error on the regular cycle grid 0..i_max (s), missed cycles filled linearly.

    Returns the series and how many points were filled.
    """
    x = t - period * i
    full = np.arange(int(i[-1]) + 1)
    if full.size == i.size:
        return x - x.mean(), 0
    filled = np.interp(full, i, x)
    return filled - filled.mean(), int(full.size - i.size)
