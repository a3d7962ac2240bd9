"""Chronometry (paper section 4.2.1): the best-fit period over all pieces, the time errors
e_i in s/day, the periods, and the trend of the rate.

Each piece is centred on its own means before fitting, and ticks are subtracted as integers
before they become floats, so a month-long run keeps its precision.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from sphbench.analysis.indexing import Indexed
from sphbench.ground.errors import AnalysisError
from sphbench.ground.quantities import SECONDS_PER_DAY


@dataclass
class PieceFit:
    """Local coordinates of one piece: t (s from its first tick: reference seconds when the
    run has a time base, else counter seconds), i (from its first index), and the counter
    session it lies in (None when the time base does not say)."""

    t: np.ndarray
    i: np.ndarray
    t_origin_tick: int
    session: int | None = None


@dataclass
class Chronometry:
    """Results (SI): period (s) and its standard error, intercepts (s, per piece, in each
    piece's local time), residuals (s), time errors e (s/day), duration (s), the periods
    between consecutive passages (s), and the rate trend (s/day per day)."""

    period: float
    period_stderr: float
    intercepts: np.ndarray
    intercept_stderr: np.ndarray
    residuals: list[np.ndarray]
    duration: float
    periods: np.ndarray
    rate_trend: float
    rate_trend_stderr: float
    n: int
    pieces: list[PieceFit]
    trend_row: np.ndarray | None = None  # row of (X'X)^-1 for the u^2 term (rate_trend)
    trend_scale: float = 1.0
    sxx: float = float("nan")  # sum over pieces of (i - mean i)^2

    @property
    def to_rate(self) -> float:
        """s of residual to s/day of e_i: 86400 / the fitted span."""
        return SECONDS_PER_DAY / self.duration

    @functools.cached_property
    def errors_s_per_day(self) -> list[np.ndarray]:
        """e_i = 86400 (t_i - T* i - C_p) / D per piece (s/day): made when first asked for
        (a month's run would hold a second copy of its residuals for a figure or two)."""
        return [self.to_rate * r for r in self.residuals]

    def error_range(self) -> tuple[float, float]:
        """(min, max) of e_i (s/day), from the residuals (86400 / D > 0 keeps their order)."""
        return (float(self.to_rate * min(r.min() for r in self.residuals)),
                float(self.to_rate * max(r.max() for r in self.residuals)))

    def period_weight_coefficients(self) -> list[tuple[float, float, float, float, float]]:
        """Per piece (mean i, scale, c0, c1, c2): T* = sum w t with w = c0 u + c1 u^2 + c2,
        u = (i - mean i) / scale (the least-squares weights of the shared period)."""
        return period_weight_coefficients(self.pieces, self.sxx)

    def trend_weight_coefficients(self) -> list[tuple[float, float, float, float, float]]:
        """The same for the u^2 coefficient of the trend fit (none without a trend fit)."""
        row, scale = self.trend_row, self.trend_scale
        if row is None:
            return []
        return [(float(p.i.mean()), scale, float(row[0]), float(row[1]), float(row[2 + j]))
                for j, p in enumerate(self.pieces)]

    def trend_factor(self) -> float:
        """Converts the u^2 coefficient (s) into a rate trend (s/day per day)."""
        return 2.0 * SECONDS_PER_DAY * SECONDS_PER_DAY / self.period**2 / self.trend_scale**2


def period_weight_coefficients(pieces: list[PieceFit], sxx: float | None = None
                               ) -> list[tuple[float, float, float, float, float]]:
    """(mean i, 1, 1/Sxx, 0, 0) per piece: the shared period's weights (i - mean i) / Sxx."""
    if sxx is None:
        sxx = float(sum(float(((p.i - p.i.mean()) ** 2).sum()) for p in pieces))
    return [(float(p.i.mean()), 1.0, 1.0 / sxx, 0.0, 0.0) for p in pieces]


def piece_coordinates(ix: Indexed, frequency_hz: float, timebase=None) -> list[PieceFit]:
    """Each piece's times (s from its first passage) and cycle indices. With a
    ``timebase`` (sphbench.analysis.timebase.Timebase with a reference) the counter seconds
    become reference seconds: the map's correction relative to the piece's first passage
    is added."""
    from sphbench.analysis._chronometry import piece_times

    out = []
    for p in ix.pieces:
        t, i = piece_times(np.ascontiguousarray(p.ticks, dtype=np.int64),
                           np.ascontiguousarray(p.index, dtype=np.int64), float(frequency_hz))
        session = None
        if timebase is not None and timebase.referenced:
            session = timebase.session_of(p.first_event)
            t = t + timebase.piece_correction(p.ticks, p.first_event)
        out.append(PieceFit(t, i, int(p.ticks[0]), session))
    return out


def _sums(pieces: list[PieceFit], scale: float) -> list[tuple]:
    from sphbench.analysis._chronometry import centred_sums

    return [centred_sums(p.t, p.i, scale) for p in pieces]


def fit_shared_period(pieces: list[PieceFit], sums: list[tuple] | None = None
                      ) -> tuple[float, np.ndarray, np.ndarray, float, float]:
    """Least squares t = T i + C_p: (T, C_p, piece means (i, t), Sxx, degrees of freedom)."""
    sums = sums if sums is not None else _sums(pieces, 1.0)
    sxx = sum(s[2] for s in sums)
    sxy = sum(s[3] for s in sums)
    if sxx <= 0:
        raise AnalysisError("the passages span less than one cycle; nothing to fit")
    period = sxy / sxx
    means = np.array([(s[0], s[1]) for s in sums])
    c = means[:, 1] - period * means[:, 0]
    n = sum(p.t.size for p in pieces)
    return period, c, means, sxx, n - 1 - len(pieces)


def period_and_white_stderr(pieces: list[PieceFit]) -> tuple[float, float]:
    """The shared period of ``pieces`` (s) and its standard error were the residuals white
    (each piece about its own intercept): a segment's or a test day's T*."""
    period, _, _, sxx, dof = fit_shared_period(pieces)
    ssr = 0.0
    for q in pieces:
        r = q.t - period * q.i
        r = r - r.mean()
        ssr += float(r @ r)
    return float(period), float(np.sqrt(ssr / dof / sxx)) if dof > 0 else float("nan")


def rate_trend(pieces: list[PieceFit], period: float, sums: list[tuple]
               ) -> tuple[float, float, np.ndarray | None]:
    """Quadratic term of t = C_p + T u + a u^2 (u centred cycle index), as s/day per day,
    its white-residual standard error, and the row of (X'X)^-1 for the u^2 term (from
    which the weights of the estimate follow).

    Normal equations from per-piece centred sums; ``sums`` must use the scale below.
    """
    p_count = len(pieces)
    m = 2 + p_count
    n = sum(q.t.size for q in pieces)
    if n < m + 1:
        return float("nan"), float("nan"), None
    scale = _trend_scale(pieces)
    xtx = np.zeros((m, m))
    xty = np.zeros(m)
    for j, (q, s) in enumerate(zip(pieces, sums)):
        _, _, _, _, su2, su3, su4, sut, su2t, st = s
        nq = q.t.size
        # columns u, u^2, one-hot piece; t centred on the piece mean (intercepts absorb it)
        xtx[0, 0] += su2
        xtx[0, 1] += su3
        xtx[1, 1] += su4
        xtx[0, 2 + j] = 0.0  # sum of centred u
        xtx[1, 2 + j] = su2
        xtx[2 + j, 2 + j] = nq
        xty[0] += sut
        xty[1] += su2t
        xty[2 + j] = st
    xtx[1, 0] = xtx[0, 1]
    for j in range(p_count):
        xtx[2 + j, 1] = xtx[1, 2 + j]
    try:
        beta = np.linalg.solve(xtx, xty)
        cov = np.linalg.inv(xtx)
    except np.linalg.LinAlgError:
        return float("nan"), float("nan"), None
    from sphbench.analysis._chronometry import quadratic_ssr

    ssr = sum(quadratic_ssr(q.t, q.i, s[0], s[1], scale, beta[0], beta[1], beta[2 + j])
              for j, (q, s) in enumerate(zip(pieces, sums)))
    s2 = ssr / (n - m)
    a = beta[1] / scale**2
    a_se = np.sqrt(max(s2 * cov[1, 1], 0.0)) / scale**2
    factor = 2.0 * SECONDS_PER_DAY * SECONDS_PER_DAY / period**2
    return float(a * factor), float(a_se * factor), cov[1].copy()


def _trend_scale(pieces: list[PieceFit]) -> float:
    return max(max(float(q.i[-1] - q.i[0]) for q in pieces), 1.0) / 2


def chronometry(ix: Indexed, frequency_hz: float, timebase=None) -> Chronometry:
    """The whole fit of the pieces of ``ix``, in reference seconds when ``timebase`` has a
    reference (see piece_coordinates)."""
    pieces = piece_coordinates(ix, frequency_hz, timebase)
    sums = _sums(pieces, _trend_scale(pieces))
    period, c, means, sxx, dof = fit_shared_period(pieces, sums)
    from sphbench.analysis._chronometry import consecutive_periods, linear_residuals

    duration = float(sum(p.t[-1] - p.t[0] for p in pieces))
    if duration <= 0:
        raise AnalysisError("the run lasts no time; nothing to fit")
    fits = [linear_residuals(p.t, p.i, period, cj) for p, cj in zip(pieces, c)]
    residuals = [f[0] for f in fits]
    ssr = float(sum(f[1] for f in fits))
    n = sum(p.t.size for p in pieces)
    s2 = ssr / dof if dof > 0 else float("nan")
    se_t = float(np.sqrt(s2 / sxx)) if dof > 0 else float("nan")
    se_c = np.array([np.sqrt(s2 * (1.0 / p.t.size + mi * mi / sxx)) if dof > 0 else np.nan
                     for p, (mi, _) in zip(pieces, means)])
    per = [consecutive_periods(p.t, p.i) for p in pieces]
    periods = (per[0] if len(per) == 1 else np.concatenate(per)) if per else np.zeros(0)
    trend, trend_se, row = rate_trend(pieces, period, sums)
    return Chronometry(period, se_t, c, se_c, residuals, duration, periods, trend,
                       trend_se, n, pieces, row, _trend_scale(pieces), float(sxx))
