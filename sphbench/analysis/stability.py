"""Overlapping Allan deviation and modified Allan deviation of a time-error series.

Phase data x (s) sampled every tau0 (s), averaging factors m at octaves. The sums are
compiled loops (analysis/_kernels.py), one pass per averaging time, the taus in parallel.
Confidence intervals (68 %): chi-square with the degrees of freedom of white phase noise,
a simple approximation (see docs/analysis.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


def chi2_ppf(q: float, k: np.ndarray) -> np.ndarray:
    """Chi-square quantile (scipy.special, lighter to import than scipy.stats)."""
    from scipy.special import gammaincinv

    return 2.0 * gammaincinv(np.asarray(k) / 2.0, q)


def _intervals(dev: np.ndarray, edf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edf = np.maximum(edf, 1.0)
    return dev * np.sqrt(edf / chi2_ppf(0.84, edf)), dev * np.sqrt(edf / chi2_ppf(0.16, edf))


def allan(x: np.ndarray, tau0: float, factors: np.ndarray | None = None) -> AllanResult:
    """Both deviations at every factor m (tau = m tau0), one parallel pass per m."""
    from sphbench.analysis._kernels import allan_sums

    x = np.ascontiguousarray(x, dtype=np.float64)
    ms = octave_factors(x.size) if factors is None else np.asarray(factors, dtype=np.int64)
    acc_a, cnt_a, acc_m, cnt_m = allan_sums(x, ms)
    mf = ms.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ad = np.sqrt(acc_a / (2.0 * mf**2 * tau0 * tau0 * cnt_a))
        md = np.sqrt(acc_m / (2.0 * mf**4 * tau0 * tau0 * cnt_m))
    # white-PM style edf: independent second differences in the record (docs/analysis.md)
    lo_a, hi_a = _intervals(ad, (x.size - 2 * mf) / mf)
    lo_m, hi_m = _intervals(md, (x.size - 3 * mf + 1) / mf)
    return AllanResult(ms * tau0, ms, ad, lo_a, hi_a, md, lo_m, hi_m, np.full(ms.size, x.size))


def regular_phase(residual: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, int]:
    """Time error (s) on the regular cycle grid i[0]..i[-1], missed cycles filled linearly,
    from the fit residuals at cycle indices ``i``. Returns the series and the filled count."""
    count = int(i[-1] - i[0]) + 1
    if count == i.size:
        return residual, 0
    filled = np.interp(np.arange(count) + i[0], i, residual)
    return filled, int(count - i.size)
