"""Equivalent degrees of freedom of the stability estimators, and the expectations used to
identify the noise.

Greenhall's algorithm (C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances
based on finite differences", PTTI 2003) for the estimators built on the d-th difference of
the phase: d = 2 Allan and modified Allan, d = 3 Hadamard; F the filter factor (m, or 1 for
the modified variances), S the stride factor (m for the overlapping estimators). The total
deviation's from NIST SP 1065 table 7, the simple forms from its table 5.

allantools implements the same (allantools.ci); the tests compare the two over every case.
This module exists because importing allantools loads scipy.stats and scipy.signal, 1.4 s
of the 3 s that a month-long analysis may take.
"""

from __future__ import annotations

import functools
import math

import numpy as np

J_MAX = 100

# Greenhall & Riley 2003, tables 1-3: (a0, a1) by alpha (2 .. -4) and d (1 .. 3)
_TABLE1 = {2: [(2 / 3, 1 / 3), (7 / 9, 1 / 2), (22 / 25, 2 / 3)],
           1: [(0.840, 0.345), (0.997, 0.616), (1.141, 0.843)],
           0: [(1.079, 0.368), (1.033, 0.607), (1.184, 0.848)],
           -1: [None, (1.048, 0.534), (1.180, 0.816)],
           -2: [None, (1.302, 0.535), (1.175, 0.777)],
           -3: [None, None, (1.194, 0.703)],
           -4: [None, None, (1.489, 0.702)]}
_TABLE2 = {2: [(3 / 2, 1 / 2), (35 / 18, 1.0), (231 / 100, 3 / 2)],
           1: [(78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)],
           0: [(2 / 3, 1 / 6), (2 / 3, 1 / 3), (7 / 9, 1 / 2)],
           -1: [None, (0.852, 0.375), (0.997, 0.617)],
           -2: [None, (1.079, 0.368), (1.033, 0.607)],
           -3: [None, None, (1.053, 0.553)],
           -4: [None, None, (1.302, 0.535)]}
_TABLE3 = [(6.0, 4.0), (15.23, 12.0), (47.8, 40.0)]  # alpha = 1 only

# binomial weights of the d-th difference, sz(t) = sum_k c_k sx(t + k)
_DIFF = {1: {0: 2.0, 1: -1.0}, 2: {0: 6.0, 1: -4.0, 2: 1.0}, 3: {0: 20.0, 1: -15.0, 2: 6.0, 3: -1.0}}


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Greenhall's generalised autocovariance of the phase for the power law alpha."""
    a = np.abs(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        log = np.where(a > 0, np.log(np.where(a > 0, a, 1.0)), 0.0)
    return {2: -a, 1: t**2 * log, 0: a**3, -1: -(t**4) * log, -2: -(a**5),
            -3: t**6 * log, -4: a**7}[alpha]


def _sx(t: np.ndarray, f: float, alpha: int) -> np.ndarray:
    if math.isinf(f):
        return _sw(t, alpha + 2)
    return f * f * (2.0 * _sw(t, alpha) - _sw(t - 1.0 / f, alpha) - _sw(t + 1.0 / f, alpha))


def _sz(t: np.ndarray, f: float, alpha: int, d: int) -> np.ndarray:
    out = _DIFF[d][0] * _sx(t, f, alpha)
    for k in range(1, d + 1):
        out = out + _DIFF[d][k] * (_sx(t - k, f, alpha) + _sx(t + k, f, alpha))
    return out


def _basic_sum(j: float, m_count: float, s: float, f: float, alpha: int, d: int) -> float:
    """Greenhall's eq. 10: sz(0)^2 + 2 sum_{k<J} (1 - k/M) sz(k/S)^2 + (1 - J/M) sz(J/S)^2."""
    k = np.arange(1, int(j), dtype=float)
    total = float(_sz(np.array(0.0), f, alpha, d)) ** 2
    total += (1.0 - j / m_count) * float(_sz(np.array(j / s), f, alpha, d)) ** 2
    if k.size:
        total += float(np.sum(2.0 * (1.0 - k / m_count) * _sz(k / s, f, alpha, d) ** 2))
    return total


@functools.lru_cache(maxsize=4096)
def greenhall(alpha: int, d: int, m: int, n: int, overlapping: bool = True,
              modified: bool = False) -> float:
    """Equivalent degrees of freedom of a variance of d-th differences at averaging factor
    m on n phase points (Greenhall & Riley 2003, cases 1-4). Raises ValueError where the
    algorithm has no case (white PM with fewer strides than d + 1)."""
    f = 1.0 if modified else float(m)
    s = float(m) if overlapping else 1.0
    if alpha + 2 * d <= 1:
        raise ValueError(f"no edf for alpha {alpha} with d = {d}")
    length = m / f + m * d
    m_count = 1.0 + math.floor(s * (n - length) / m)
    j = min(m_count, (d + 1) * s)
    r = m_count / s
    if modified:  # case 1
        if j <= J_MAX:
            return 1.0 / (_basic_sum(j, m_count, s, 1.0, alpha, d)
                          / (float(_sz(np.array(0.0), 1.0, alpha, d)) ** 2 * m_count))
        if r > d + 1:
            a0, a1 = _TABLE1[alpha][d - 1]
            return 1.0 / ((a0 - a1 / r) / r)
        mp = J_MAX / r
        return 1.0 / (_basic_sum(J_MAX, J_MAX, mp, 1.0, alpha, d)
                      / (float(_sz(np.array(0.0), 1.0, alpha, d)) ** 2 * J_MAX))
    if alpha <= 0:  # case 2
        if j <= J_MAX:
            fp = float(m) if m * (d + 1) <= J_MAX else math.inf
            return 1.0 / (_basic_sum(j, m_count, s, fp, alpha, d)
                          / (float(_sz(np.array(0.0), fp, alpha, d)) ** 2 * m_count))
        if r > d + 1:
            a0, a1 = _TABLE2[alpha][d - 1]
            return 1.0 / ((a0 - a1 / r) / r)
        mp = J_MAX / r
        return 1.0 / (_basic_sum(J_MAX, J_MAX, mp, math.inf, alpha, d)
                      / (float(_sz(np.array(0.0), math.inf, alpha, d)) ** 2 * J_MAX))
    if alpha == 1:  # case 3
        if j <= J_MAX:
            return 1.0 / (_basic_sum(j, m_count, s, float(m), 1, d)
                          / (float(_sz(np.array(0.0), float(m), 1, d)) ** 2 * m_count))
        b0, b1 = _TABLE3[d - 1]
        if r > d + 1:
            a0, a1 = _TABLE2[1][d - 1]
            return 1.0 / ((a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r))
        mp = J_MAX / r
        return 1.0 / (_basic_sum(J_MAX, J_MAX, mp, mp, 1, d)
                      / ((b0 + b1 * math.log(m)) ** 2 * J_MAX))
    # case 4, alpha = 2
    if math.ceil(r) <= d:
        raise ValueError("Greenhall's case 4.1 (white PM, r <= d)")
    a0 = math.comb(4 * d, 2 * d) / math.comb(2 * d, d) ** 2
    return 1.0 / ((a0 - (d / 2.0) / r) / m_count)


def simple(n: int, m: int, alpha: int) -> float:
    """NIST SP 1065 table 5: approximate edf of the overlapping Allan variance."""
    n, m = float(n), float(m)
    if alpha == 2:
        return (n + 1) * (n - 2 * m) / (2 * (n - m))
    if alpha == 1:
        return math.exp(math.sqrt(math.log((n - 1) / (2 * m)) * math.log((2 * m + 1) * (n - 1) / 4)))
    if alpha == 0:
        return (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m * m / (4 * m * m + 5)
    if alpha == -1:
        return 2 * (n - 2) / (2.3 * n - 4.9) if m == 1 else 5 * n * n / (4 * m * (n + 3 * m))
    if alpha == -2:
        return (n - 2) / (m * (n - 3) ** 2) * ((n - 1) ** 2 - 3 * m * (n - 1) + 4 * m * m)
    return n - 1


def total(n: int, m: int, alpha: int) -> float:
    """NIST SP 1065 table 7: edf = b N / m - c of the total variance for white, flicker and
    random-walk FM; the simple Allan forms for the PM noises."""
    bc = {0: (1.50, 0.0), -1: (1.17, 0.22), -2: (0.93, 0.36)}
    if alpha in bc:
        b, c = bc[alpha]
        return b * n / m - c
    return simple(n, m, alpha)


def b1_expected(n: int, mu: int) -> float:
    """Expected B1 ratio of n frequency averages whose Allan variance goes as tau^mu
    (Howe, Beard, Greenhall and Riley 2000, table 3)."""
    n = float(n)
    if mu == 2:
        return n * (n + 1) / 6.0
    if mu == 1:
        return n / 2.0
    if mu == 0:
        return n * math.log(n) / (2.0 * (n - 1) * math.log(2))
    if mu == -1:
        return 1.0
    if mu == -2:
        return (n * n - 1) / (1.5 * n * (n - 1))
    return n * (1 - n**mu) / (2 * (n - 1) * (1 - 2.0**mu))


def rn_expected(m: int, alpha: int) -> float:
    """Expected R(n) = MVAR / AVAR at averaging factor m for white PM (1/m) and flicker PM
    (IEEE 1139, with the bandwidth f_h = 1 / (2 tau0)); white FM gives 1/2."""
    if alpha == 2:
        return 1.0 / m
    if alpha == 1:
        avar = (1.038 + 3 * math.log(2 * math.pi * 0.5 * m)) / (4 * math.pi**2)
        mvar = 3 * math.log(256.0 / 27.0) / (8 * math.pi**2)
        return mvar / avar
    if alpha == 0:
        return 0.5
    return 1.0
