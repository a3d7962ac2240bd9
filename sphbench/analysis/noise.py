"""Power-law noise of a run's phase: its types (white PM to random-walk FM), their identification at
each averaging time (lag-1 autocorrelation, B1 and R(n): Riley & Greenhall 2004, Barnes 1969), the
levels of a model fitted to a variance (``NoiseModel``, ``fit_noise_model``) and phase series
simulated from it."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from sphbench.sim.model.powerlaw import flicker_noise

MAX_LEVEL_FACTOR = 5.0


LAG1_MIN_POINTS = 30  # points of x[::m] from which alpha is read by the lag-1 method (Stable32)


NOISE_NAMES = {2: "white PM", 1: "flicker PM", 0: "white FM", -1: "flicker FM",
               -2: "random-walk FM"}


def lag1_alpha(x: np.ndarray, m: int, dmax: int = 2) -> tuple[int, float]:
    """Noise exponent alpha at averaging factor m by the lag-1 autocorrelation method.

    The phase series is decimated by m and its quadratic removed; it is differenced d times
    until delta = r1 / (1 + r1) < 0.25 (r1 the lag-1 autocorrelation), then
    p = -2 (delta + d) and alpha = p + 2 (Riley & Greenhall 2004, eq. 3-4). Returns the
    rounded alpha and the fractional estimate."""
    from sphbench.analysis._noise import decimated_lag1

    r1 = decimated_lag1(np.ascontiguousarray(x, dtype=np.float64), int(m), dmax)
    return _lag1_decision(r1, dmax)


def _lag1_decision(r1: np.ndarray, dmax: int) -> tuple[int, float]:
    """lag1_alpha's rule from the lag-1 autocorrelations r1[d] of the d-th differences."""
    for d in range(dmax + 1):
        delta = r1[d] / (1.0 + r1[d])
        if delta < 0.25 or d >= dmax:
            p = -2.0 * (delta + d)
            # the exponents of y this analysis knows, white PM (2) to random-walk FM (-2)
            return int(np.clip(-round(2.0 * delta) - 2 * d + 2, -2, 2)), p + 2.0
    raise AssertionError("unreachable")


def b1_alpha(x: np.ndarray, m: int, adev_m: float, mdev_m: float, tau0: float) -> int:
    """Noise exponent alpha at averaging factor m by the B1 ratio (Barnes 1969, Howe et al.
    2000): B1 = (N-1 sample variance of the M non-overlapping m-averages of y) / (overlapping
    Allan variance at m tau0, ``adev_m`` squared), as Stable32 forms it, compared with its
    expectation B1(M, mu) for each mu (edf.b1_expected), the boundaries at geometric
    means. mu = -2 (PM) is split by R(n) = MVAR / AVAR."""
    from sphbench.analysis.edf import b1_expected, rn_expected

    count = (x.size - 1) // m
    if count < 3:
        return 2 if count < 2 else 0
    # the m-averages of y, fractional frequency like the Allan variance they are divided
    # by: the ratio is then a property of the series, whatever the unit of tau0
    ybar = np.diff(x[:count * m + 1:m]) / (m * tau0)
    avar = adev_m * adev_m
    if not avar > 0:
        return 2
    ratio = np.var(ybar, ddof=1) / avar
    mus = [-2, -1, 0, 1]
    theory = [b1_expected(count, mu) for mu in mus]
    mu = mus[-1]
    for q in range(len(mus) - 1):
        if ratio < np.sqrt(theory[q] * theory[q + 1]):
            mu = mus[q]
            break
    if mu == -2 and m > 1:
        # R(n) tells white PM (1/m) from flicker PM and both from white FM (1/2), whose B1
        # it resembles on a few points; boundaries at geometric means
        rn = (mdev_m / adev_m) ** 2 if adev_m > 0 else 1.0
        wpm, fpm, wfm = (rn_expected(m, a) for a in (2, 1, 0))
        if rn < np.sqrt(wpm * fpm):
            return 2
        return 1 if rn < np.sqrt(fpm * wfm) else 0
    return {-2: 2, -1: 0, 0: -1, 1: -2}[mu]


def identify_alpha(x: np.ndarray, ms: np.ndarray, adev: np.ndarray, mdev: np.ndarray,
                   tau0: float) -> np.ndarray:
    """alpha at each averaging factor (float array, NaN where the series is too short):
    lag-1 autocorrelation where x[::m] has 30 points or more, B1 and R(n) below."""
    out = np.full(ms.size, np.nan)
    ms = np.asarray(ms, dtype=np.int64)
    lag1 = ms[x.size // np.maximum(ms, 1) >= LAG1_MIN_POINTS]
    r1 = {}
    if lag1.size:
        from sphbench.analysis._noise import decimated_lag1_many

        r1 = dict(zip(lag1.tolist(), decimated_lag1_many(
            np.ascontiguousarray(x, dtype=np.float64), lag1, 2)))
    for k, m in enumerate(ms):
        m = int(m)
        if m in r1:
            out[k] = _lag1_decision(r1[m], 2)[0]
        elif x.size // m >= 3:
            a, mv = adev[k], mdev[k]
            out[k] = b1_alpha(x, m, a, mv, tau0)
    return out


@dataclass
class NoiseModel:
    """Levels of four power-law noises, in the form of the Allan variance (fitted to the
    Hadamard variance by fit_noise_model, with each component's Hadamard/Allan factor):

        sigma_y^2(m tau0) = wpm / m^2 + wfm / m + ffm + rwfm m   (dimensionless)

    tau0 (s) is the sampling interval, the period. In phase terms: white PM of variance
    sigma_x^2 = wpm tau0^2 / 3 (s^2), white FM a random walk of the phase with step variance
    q = wfm tau0^2 (s^2 a cycle)."""

    tau0: float
    wpm: float
    wfm: float
    ffm: float
    rwfm: float
    # degrees of freedom behind the flicker and random-walk levels (the taus where each is
    # most of the model): their variances are scaled by nu / (nu - 2), the mean of 1/chi2
    # (a level read from a few long taus is as often low as high, and a low one under-quotes)
    edf: dict = field(default_factory=dict)
    # the factor on the flicker and random-walk parts of each estimate's variance ("slope"
    # for T*, "trend" for the rate trend), calibrated by simulating the model through the
    # same fit and estimate (uncertainty.calibrated_factors); absent, few_dof_factor
    factors: dict = field(default_factory=dict)

    def level_factor(self, name: str, kind: str = "slope") -> float:
        """The factor on the variance from level ``name`` ("ffm", "rwfm") in an estimate
        of ``kind``: the calibrated one where computed, else :func:`few_dof_factor` of the
        level's degrees of freedom."""
        if kind in self.factors:
            return self.factors[kind]
        return few_dof_factor(self.edf.get(name))


def simulate_phase(model: NoiseModel, n: int, rng: np.random.Generator, draws: int = 1
                   ) -> np.ndarray:
    """``draws`` phase series x (s, one a row) of n samples every model.tau0 with the
    model's Allan levels: x = tau0 sum y plus white PM, y the fractional frequency of each
    interval. White FM: y white of variance wfm (sigma_y^2 = wfm / m); flicker FM: y
    flicker scaled by sqrt(ffm pi / (2 ln 2)); random-walk FM: y a random walk of step
    variance 3 rwfm (sigma_y^2 = rwfm m for m >> 1); white PM: x white of variance
    wpm tau0^2 / 3. The frequency starts at 0: the walk's and the flicker's excursion
    from the first period is what T*'s uncertainty covers."""
    y = np.zeros((draws, n))
    if model.wfm > 0:
        y += np.sqrt(model.wfm) * rng.standard_normal((draws, n))
    if model.ffm > 0:
        y += np.sqrt(model.ffm * np.pi / (2.0 * np.log(2.0))) * flicker_noise(n, rng, draws)
    if model.rwfm > 0:
        y += np.cumsum(np.sqrt(3.0 * model.rwfm) * rng.standard_normal((draws, n)), axis=1)
    x = np.zeros((draws, n))
    x[:, 1:] = model.tau0 * np.cumsum(y[:, :-1], axis=1)
    if model.wpm > 0:
        x += model.tau0 * np.sqrt(model.wpm / 3.0) * rng.standard_normal((draws, n))
    return x


def few_dof_factor(nu: float | None) -> float:
    """nu / (nu - 2), the mean of nu / chi2 with nu degrees of freedom, by which a variance
    read from few of them is raised so that the errors it scales have unit variance; at
    most MAX_LEVEL_FACTOR (which also serves nu <= 2.5, where the mean is infinite or
    nearly); 1 where nu is unknown."""
    if nu is None or not np.isfinite(nu):
        return 1.0
    return float(min(nu / (nu - 2.0), MAX_LEVEL_FACTOR)) if nu > 2.5 else MAX_LEVEL_FACTOR


# sigma^2(m) of each component for the Allan and the Hadamard variance, in the levels of
# NoiseModel (its Allan form): from the generalised covariances of linear_estimate_variance,
# Hadamard / Allan = 10/9 (white PM), 1 (white FM), ln(256/27) / (4 ln 2) (flicker FM),
# 1/2 (random-walk FM)
_SHAPES = {"allan": (1.0, 1.0, 1.0, 1.0),
           "hadamard": (10.0 / 9.0, 1.0, np.log(256.0 / 27.0) / (4.0 * np.log(2.0)), 0.5)}


def fit_noise_model(m: np.ndarray, dev: np.ndarray, n: int, tau0: float,
                    allowed: set[str] | None = None, statistic: str = "hadamard",
                    edf: np.ndarray | None = None) -> NoiseModel:
    """Non-negative least squares of the levels to the variance ``dev``^2 at factors m
    (the overlapping Hadamard by default: a linear frequency drift, which the rate trend
    measures, does not pass for noise), in log-ratio terms (iterated), each tau weighted by
    the square root of its independent samples, the measured variances raised by the
    chi-square log bias of their ``edf`` (Greenhall's; the count of samples where NaN).
    ``allowed`` limits the components (names of NoiseModel's levels); the others stay 0."""
    names = ["wpm", "wfm", "ffm", "rwfm"]
    shape = dict(zip(names, _SHAPES[statistic]))
    use = [k for k in names if allowed is None or k in allowed]
    m = np.asarray(m, dtype=float)
    ok = np.isfinite(dev) & (dev > 0)
    e = np.full(m.size, np.nan) if edf is None else np.asarray(edf, dtype=float)
    m, var, e = m[ok], dev[ok] ** 2, e[ok]
    levels = dict.fromkeys(names, 0.0)
    if m.size and use:
        cols = {"wpm": 1 / m**2, "wfm": 1 / m, "ffm": np.ones_like(m), "rwfm": m}
        basis = np.column_stack([shape[k] * cols[k] for k in use])
        # relative residuals, each tau weighted by the square root of its independent
        # samples (the variance of a variance estimate is about 2 var^2 / edf): the few
        # points at the longest taus cannot pull a level in alone
        # residuals relative to the geometric mean of the measured and the model variance,
        # close to the log of their ratio: weighting by the measured variance alone favours
        # the points that came out low (and biases every level down), by the model's alone
        # makes a model far above a measured point cost little (a level fitted to a bump at
        # short taus then runs away at the long ones); iterated from the measured start
        nu = edf_or_count(e, n, m)
        dof = np.sqrt(np.maximum(n / m - 3.0, 1.0))
        var = var * log_bias(nu)
        model = var
        for _ in range(6):
            w = dof / np.sqrt(var * model)
            coef = nnls_small(basis * w[:, None], var * w)
            fitted = basis @ coef
            if not np.all(fitted > 0):
                break
            model = fitted
        levels.update({k: float(c) for k, c in zip(use, coef)})
    return NoiseModel(tau0, **levels)


def edf_or_count(edf: np.ndarray, n: int, m: np.ndarray) -> np.ndarray:
    """The degrees of freedom of each variance: Greenhall's where known, else the count of
    independent samples (at least 1)."""
    m = np.asarray(m, dtype=float)
    return np.where(np.isfinite(edf) & (edf > 0), edf, np.maximum(n / m - 3.0, 1.0))


def log_bias(nu: np.ndarray) -> np.ndarray:
    """The factor by which the geometric mean of a variance estimate with ``nu`` degrees of
    freedom (chi-square) falls below its mean, exp(ln(nu/2) - psi(nu/2)) (1.78 for nu = 2,
    1.01 for nu = 100): a fit in log-ratio terms divides the measured variances by it, or
    the few points at the longest taus, which fix the noises that move T* most, pull every
    level down."""
    from scipy.special import digamma

    nu = np.asarray(nu, dtype=float)
    return np.exp(np.log(nu / 2.0) - digamma(nu / 2.0))


def model_variance(model: NoiseModel, m: np.ndarray, statistic: str = "hadamard") -> np.ndarray:
    """The variance (``statistic``: "allan" or "hadamard") that ``model`` gives at factors m."""
    m = np.asarray(m, dtype=float)
    wp, wf, ff, rw = _SHAPES[statistic]
    return (wp * model.wpm / m**2 + wf * model.wfm / m + ff * model.ffm
            + rw * model.rwfm * m)


def nnls_small(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Non-negative least squares for a handful of columns, exactly: the best of the
    unconstrained fits on every subset of columns whose coefficients are all >= 0 (the
    solution of the constrained problem is one of them), from the normal equations of the
    columns scaled to unit norm (compiled: the dozens of fits a run's noise calibration
    makes cost microseconds each, where numpy's calls on 4 x 4 systems cost more)."""
    from sphbench.analysis._noise import nnls_subsets

    a = np.ascontiguousarray(a, dtype=np.float64)
    return nnls_subsets(a, np.ascontiguousarray(b, dtype=np.float64), _subset_masks(a.shape[1]))


@functools.cache
def _subset_masks(k: int) -> np.ndarray:
    """Every non-empty subset of k columns as a row of 0/1, smallest subsets first."""
    from itertools import combinations

    rows = [[c in cols for c in range(k)] for size in range(1, k + 1)
            for cols in combinations(range(k), size)]
    return np.array(rows, dtype=np.uint8)
