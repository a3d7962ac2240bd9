"""Frequency stability of a time-error series: the five statistics of a Stable32 run, each
with its noise-dependent 68.3 % confidence interval.

Phase data x (s) sampled every tau0 (s), averaging factors m at octaves (tau = m tau0).
The sums are compiled loops (analysis/_stability.pyx), one pass per averaging time, the taus in
parallel. At each tau the dominant power-law noise is identified (analysis/noise.py), its
exponent alpha sets Greenhall's equivalent degrees of freedom (analysis/edf.py), and the
interval is chi-square with those degrees of freedom (NIST SP 1065 eq. 45):

    sigma_lo = sigma sqrt(edf / chi2(0.8413, edf)),  sigma_hi = sigma sqrt(edf / chi2(0.1587, edf)).

Each function takes the phase series and returns the deviation at each m (NaN where the
series is too short), in the form of NIST SP 1065 (section 5.2):

- overlapping Allan, eq. 14:  sigma_y^2 = sum (x[j+2m] - 2x[j+m] + x[j])^2 / (2 tau^2 (N-2m))
- modified Allan, eq. 15:     Mod sigma_y^2 = sum_j (sum_{i=j}^{j+m-1} x[i+2m] - 2x[i+m] + x[i])^2
                                              / (2 m^2 tau^2 (N-3m+1))
- overlapping Hadamard, eq. 18: H sigma_y^2 = sum (x[j+3m] - 3x[j+2m] + 3x[j+m] - x[j])^2
                                              / (6 tau^2 (N-3m))
- time deviation, eq. 16:     sigma_x = tau Mod sigma_y / sqrt(3)   (seconds)
- total, eq. 25:              Tot sigma_y^2 = sum_{i=2}^{N-1} (x*[i-m] - 2x*[i] + x*[i+m])^2
                                              / (2 tau^2 (N-2)),  x* reflected at both ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ONE_SIGMA = 0.6826894921370859
TICK_DOMINATES = 2.0  # ADEV below this many times the tick's floor: the tick dominates
# HDEV / ADEV below which a frequency drift carries more than half of the Allan variance,
# whatever the noise beneath: every power law has HDEV / ADEV of 1/sqrt(2) (random-walk FM)
# to sqrt(10/9) (white PM), the Hadamard variance being blind to a linear drift
DRIFT_DOMINATES = 0.5
DRIFT_LABEL = "drift (HDEV)"  # the noise column where a frequency drift is most of the ADEV


@dataclass
class Deviation:
    """One statistic at every tau: value, 68.3 % interval (lo, hi) and the equivalent
    degrees of freedom. Fractional frequency, except TDEV (s). NaN where undefined."""

    value: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    edf: np.ndarray

    def as_json(self) -> dict:
        return {k: [None if not np.isfinite(v) else float(v) for v in getattr(self, k)]
                for k in ("value", "lo", "hi", "edf")}


@dataclass
class Stability:
    """A stability analysis at octave averaging factors m (tau = m tau0, s): the noise
    exponent alpha of y at each tau (2 white PM, 1 flicker PM, 0 white FM, -1 flicker FM,
    -2 random-walk FM; NaN where not identified) and the five statistics."""

    tau0: float
    m: np.ndarray
    alpha: np.ndarray
    adev: Deviation
    mdev: Deviation
    hdev: Deviation
    tdev: Deviation
    totdev: Deviation
    n: int
    tick_s: float | None = None  # the counter's resolution (s), when known
    alpha_reason: list | None = None  # why alpha is None at a tau (str), or None where named

    @property
    def tick_floor(self) -> np.ndarray | None:
        """ADEV of the counter's rounding taken as white PM, tick / (2 tau) (sigma_x^2 =
        tick^2 / 12, sigma_y^2 = 3 sigma_x^2 / tau^2): no deviation of a counter's series
        falls far below it, except where the rounding beats against the period."""
        return None if self.tick_s is None else self.tick_s / (2.0 * self.tau)

    @property
    def tick_dominated(self) -> np.ndarray:
        """True at the taus where the rounding carries a quarter or more of the Allan
        variance (ADEV below twice the floor): the deviation there says how the tick falls
        on the period, not how the oscillator moves."""
        floor = self.tick_floor
        if floor is None:
            return np.zeros(self.m.size, dtype=bool)
        v = self.adev.value
        return np.isfinite(v) & (v < TICK_DOMINATES * floor)

    @property
    def drift_dominated(self) -> np.ndarray:
        """True at the taus where a frequency drift carries more than half of the Allan
        variance: HDEV's upper 68.3 % bound below DRIFT_DOMINATES times ADEV's lower one
        (the tick's taus excepted). There the ADEV rises as tau^+1 with the drift (a
        warming lab over a few hours, the daily swing over one) whatever noise the
        identification names beneath it (it takes a quadratic out of the series first);
        HDEV is the deviation to read. On data_samples/lab-3h.h5 the ADEV rises as tau
        from 118 to 1887 s, where the identification reads flicker and random-walk FM."""
        a, h = self.adev, self.hdev
        ok = np.isfinite(a.lo) & np.isfinite(h.hi) & (a.lo > 0)
        return ok & (h.hi < DRIFT_DOMINATES * np.where(ok, a.lo, 0.0)) & ~self.tick_dominated

    @property
    def noise_labels(self) -> list[str]:
        """The noise column of the stability table at each tau, as the summary, the report,
        the JSON and the plot write it: the noise identified, or why none is ("counter
        tick", "too few points"), or DRIFT_LABEL where a frequency drift is most of the ADEV
        (the name beneath would contradict the ADEV's slope: read the HDEV)."""
        from sphbench.analysis.noise import NOISE_NAMES

        reasons = self.alpha_reason or [None] * len(self.alpha)
        out = []
        for a, why, d in zip(self.alpha, reasons, self.drift_dominated):
            if d:
                out.append(DRIFT_LABEL)
            elif np.isfinite(a):
                out.append(NOISE_NAMES.get(int(a), "n/a"))
            else:
                out.append(why or "n/a")
        return out

    @property
    def tau(self) -> np.ndarray:
        return self.m * self.tau0

    # the fields of the older AllanResult, read by plots and the `adev` JSON key
    @property
    def adev_lo(self) -> np.ndarray:
        return self.adev.lo

    @property
    def adev_hi(self) -> np.ndarray:
        return self.adev.hi


def octave_factors(n: int) -> np.ndarray:
    """m = 1, 2, 4, ... while at least four independent samples remain (4m < n)."""
    out = []
    m = 1
    while 4 * m < n:
        out.append(m)
        m *= 2
    return np.array(out, dtype=np.int64)


def total_factors(n: int) -> np.ndarray:
    """Octave factors for the total deviation, whose reflected series reaches m <= (N-1)/2."""
    out = []
    m = 1
    while m <= (n - 1) // 2:
        out.append(m)
        m *= 2
    return np.array(out, dtype=np.int64)


def chi2_ppf(q: float, k: np.ndarray) -> np.ndarray:
    """Chi-square quantile (scipy.special, lighter to import than scipy.stats)."""
    from scipy.special import gammaincinv

    return 2.0 * gammaincinv(np.asarray(k, dtype=float) / 2.0, q)


def intervals(dev: np.ndarray, edf: np.ndarray, ci: float = ONE_SIGMA
              ) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square confidence interval of a deviation with ``edf`` degrees of freedom."""
    edf = np.asarray(edf, dtype=float)
    ok = np.isfinite(edf) & (edf > 0)
    e = np.where(ok, edf, 1.0)
    tail = (1.0 - ci) / 2.0
    lo = dev * np.sqrt(e / chi2_ppf(1.0 - tail, e))
    hi = dev * np.sqrt(e / chi2_ppf(tail, e))
    return np.where(ok, lo, np.nan), np.where(ok, hi, np.nan)


def _sums(x: np.ndarray, ms: np.ndarray, which: int = 7):
    from sphbench.analysis._stability import deviation_sums

    return deviation_sums(np.ascontiguousarray(x, dtype=np.float64), np.asarray(ms, np.int64),
                          which)


def _deviations(sums, tau0: float, ms: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    (a, ca), (mo, cm), (h, ch), (t, ct) = sums
    tau = ms * tau0
    mf = ms.astype(float)
    tot = np.where(ms <= (n - 1) // 2, _root(t, 2.0 * tau**2 * ct), np.nan)
    return (_root(a, 2.0 * tau**2 * ca), _root(mo, 2.0 * mf**4 * tau0 * tau0 * cm),
            _root(h, 6.0 * tau**2 * ch), tot)


def oadev(x: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation (NIST SP 1065 eq. 14) at each averaging factor."""
    return _deviations(_sums(x, ms, 1), tau0, np.asarray(ms), len(x))[0]


def mdev(x: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Modified Allan deviation (NIST SP 1065 eq. 15) at each averaging factor."""
    return _deviations(_sums(x, ms, 2), tau0, np.asarray(ms), len(x))[1]


def ohdev(x: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Overlapping Hadamard deviation (NIST SP 1065 eq. 18), blind to a linear drift."""
    return _deviations(_sums(x, ms, 4), tau0, np.asarray(ms), len(x))[2]


def tdev(x: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Time deviation (NIST SP 1065 eq. 16), seconds: tau MDEV / sqrt(3)."""
    return np.asarray(ms) * tau0 * mdev(x, tau0, ms) / np.sqrt(3.0)


def totdev(x: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Total deviation (NIST SP 1065 eq. 25) from the series reflected at both ends."""
    return _deviations(_sums(x, ms, 1), tau0, np.asarray(ms), len(x))[3]


def _root(acc: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, np.sqrt(acc / np.where(den > 0, den, 1.0)), np.nan)


def greenhall_edf(alpha: np.ndarray, ms: np.ndarray, n: int, d: int, modified: bool
                  ) -> np.ndarray:
    """Greenhall's equivalent degrees of freedom (analysis/edf.py) of an overlapping
    estimator: d = 2 Allan, d = 3 Hadamard; ``modified`` for MDEV/TDEV. Where Greenhall's
    algorithm has no case (white PM with fewer than d + 1 strides), the simple
    approximation of NIST SP 1065 table 5."""
    from sphbench.analysis import edf

    out = np.full(ms.size, np.nan)
    for k, (a, m) in enumerate(zip(alpha, ms)):
        if not np.isfinite(a) or a + 2 * d <= 1 or n - (m / (1 if modified else m) + m * d) < 1:
            continue
        try:
            out[k] = edf.greenhall(int(a), d, int(m), int(n), overlapping=True,
                                   modified=modified)
        except ValueError:
            out[k] = edf.simple(int(n), int(m), int(a))
    return out


def total_edf(alpha: np.ndarray, ms: np.ndarray, n: int) -> np.ndarray:
    """Degrees of freedom of the total deviation (NIST SP 1065 table 7)."""
    from sphbench.analysis import edf

    return np.array([edf.total(n, int(m), int(a)) if np.isfinite(a) else np.nan
                     for a, m in zip(alpha, ms)])


def stability(x: np.ndarray, tau0: float, factors: np.ndarray | None = None,
              tick_s: float | None = None) -> Stability:
    """The five statistics of the phase series x (s) sampled every tau0 (s), at octave
    factors (or the given ones), with the noise identified at each tau and the intervals
    from it. With the counter's ``tick_s`` (s), a tau where the rounding dominates gets no
    noise type (``alpha`` NaN, ``alpha_reason`` "counter tick"): power-law noise cannot
    explain a deviation that follows how the tick falls on the period."""
    from sphbench.analysis.noise import identify_alpha

    x = np.ascontiguousarray(x, dtype=np.float64)
    n = x.size
    ms = total_factors(n) if factors is None else np.asarray(factors, dtype=np.int64)
    allan_max = octave_factors(n).max(initial=0) if factors is None else (n - 1) // 3
    ad_all, md_all, hd, tot = _deviations(_sums(x, ms), tau0, ms, n)
    beyond = ms > allan_max  # the total deviation reaches further than the others
    ad, md, hd = (np.where(beyond, np.nan, v) for v in (ad_all, md_all, hd))
    td = ms * tau0 * md / np.sqrt(3.0)
    alpha = identify_alpha(x, ms, adev=ad_all, mdev=md_all, tau0=tau0)
    reason = [None if np.isfinite(a) else "too few points" for a in alpha]
    if tick_s is not None:
        tick_dom = np.isfinite(ad_all) & (ad_all < TICK_DOMINATES * tick_s / (2.0 * ms * tau0))
        for k in np.flatnonzero(tick_dom):
            alpha[k] = np.nan
            reason[k] = "counter tick"
    # the intervals where the tick dominates: its rounding is (close to) white PM
    a_edf = np.where([r == "counter tick" for r in reason], 2.0, alpha)
    e_a = greenhall_edf(np.where(beyond, np.nan, a_edf), ms, n, 2, modified=False)
    e_m = greenhall_edf(np.where(beyond, np.nan, a_edf), ms, n, 2, modified=True)
    e_h = greenhall_edf(np.where(beyond, np.nan, a_edf), ms, n, 3, modified=False)
    e_t = total_edf(a_edf, ms, n)

    def dev(v: np.ndarray, e: np.ndarray) -> Deviation:
        lo, hi = intervals(v, e)
        return Deviation(v, lo, hi, e)

    return Stability(tau0, ms, alpha, dev(ad, e_a), dev(md, e_m), dev(hd, e_h), dev(td, e_m),
                     dev(tot, e_t), n, tick_s, reason)


def regular_phase(residual: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, int]:
    """Time error (s) on the regular cycle grid i[0]..i[-1], missed cycles filled linearly,
    from the fit residuals at cycle indices ``i``. Returns the series and the filled count."""
    count = int(i[-1] - i[0]) + 1
    if count == i.size:
        return residual, 0
    filled = np.interp(np.arange(count) + i[0], i, residual)
    return filled, int(count - i.size)
