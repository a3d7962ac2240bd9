"""Chronometry (paper section 4.2.1): the best-fit period over all pieces, the time errors
e_i in s/day, the periods, and the trend of the rate.

Each piece is centred on its own means before fitting, and ticks are subtracted as integers
before they become floats, so a month-long run keeps its precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.analysis.indexing import Indexed
from sphbench.errors import AnalysisError

DAY = 86400.0


@dataclass
class PieceFit:
    """Local coordinates of one piece: t (s from its first tick), i (from its first index)."""

    t: np.ndarray
    i: np.ndarray
    t_origin_tick: int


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
    errors_s_per_day: list[np.ndarray]
    duration: float
    periods: np.ndarray
    rate_trend: float
    rate_trend_stderr: float
    n: int
    pieces: list[PieceFit]


def piece_coordinates(ix: Indexed, frequency_hz: float) -> list[PieceFit]:
    out = []
    for p in ix.pieces:
        t0 = int(p.ticks[0])
        out.append(PieceFit((p.ticks - t0).astype(np.float64) / frequency_hz,
                            p.index.astype(np.float64), t0))
    return out


def fit_shared_period(pieces: list[PieceFit]) -> tuple[float, np.ndarray, np.ndarray, float, float]:
    """Least squares t = T i + C_p: (T, C_p, residual sum of squares, Sxx, dof)."""
    sxx = sxy = 0.0
    means = []
    for p in pieces:
        mi, mt = float(np.mean(p.i)), float(np.mean(p.t))
        di = p.i - mi
        sxx += float(di @ di)
        sxy += float(di @ (p.t - mt))
        means.append((mi, mt))
    if sxx <= 0:
        raise AnalysisError("the passages span less than one cycle; nothing to fit")
    period = sxy / sxx
    c = np.array([mt - period * mi for mi, mt in means])
    n = sum(p.t.size for p in pieces)
    return period, c, np.array(means), sxx, n - 1 - len(pieces)


def rate_trend(pieces: list[PieceFit], period: float) -> tuple[float, float]:
    """Quadratic term of t = C_p + T u + a u^2 (u centred cycle index), as s/day per day."""
    p_count = len(pieces)
    m = 2 + p_count
    xtx = np.zeros((m, m))
    xty = np.zeros(m)
    scale = max(float(np.ptp(np.concatenate([q.i for q in pieces]))), 1.0) / 2
    n = 0
    rows = []
    for j, q in enumerate(pieces):
        u = (q.i - q.i.mean()) / scale
        u2 = u * u
        cols = [u, u2]
        for a in range(2):
            for b in range(2):
                xtx[a, b] += float(cols[a] @ cols[b])
            xtx[a, 2 + j] += float(cols[a].sum())
            xtx[2 + j, a] = xtx[a, 2 + j]
            xty[a] += float(cols[a] @ q.t)
        xtx[2 + j, 2 + j] = q.t.size
        xty[2 + j] = float(q.t.sum())
        n += q.t.size
        rows.append((u, u2, q.t))
    if n < m + 1:
        return float("nan"), float("nan")
    try:
        beta = np.linalg.solve(xtx, xty)
        cov = np.linalg.inv(xtx)
    except np.linalg.LinAlgError:
        return float("nan"), float("nan")
    ssr = 0.0
    for j, (u, u2, t) in enumerate(rows):
        r = t - beta[0] * u - beta[1] * u2 - beta[2 + j]
        ssr += float(r @ r)
    s2 = ssr / (n - m)
    a = beta[1] / scale**2
    a_se = np.sqrt(max(s2 * cov[1, 1], 0.0)) / scale**2
    factor = 2.0 * DAY * DAY / period**2
    return float(a * factor), float(a_se * factor)


def chronometry(ix: Indexed, frequency_hz: float) -> Chronometry:
    pieces = piece_coordinates(ix, frequency_hz)
    period, c, means, sxx, dof = fit_shared_period(pieces)
    residuals = [p.t - period * p.i - cj for p, cj in zip(pieces, c)]
    ssr = float(sum(r @ r for r in residuals))
    n = sum(p.t.size for p in pieces)
    s2 = ssr / dof if dof > 0 else float("nan")
    se_t = float(np.sqrt(s2 / sxx)) if dof > 0 else float("nan")
    se_c = np.array([np.sqrt(s2 * (1.0 / p.t.size + mi * mi / sxx)) if dof > 0 else np.nan
                     for p, (mi, _) in zip(pieces, means)])
    duration = float(sum(p.t[-1] - p.t[0] for p in pieces))
    if duration <= 0:
        raise AnalysisError("the run lasts no time; nothing to fit")
    errors = [DAY / duration * r for r in residuals]
    per = [np.diff(p.t)[np.diff(p.i) == 1] for p in pieces]
    periods = np.concatenate(per) if per else np.zeros(0)
    trend, trend_se = rate_trend(pieces, period)
    return Chronometry(period, se_t, c, se_c, residuals, errors, duration, periods, trend,
                       trend_se, n, pieces)
