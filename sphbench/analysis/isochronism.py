"""Isochronism (paper section 4.3): rate of each constant-drive segment against the
relative energy E% = 100 dE / E, with E proportional to the maintaining torque k_t I.

The nominal rate reference T0* comes from the segments at the nominal (first) current; with
two or more of them it is interpolated linearly in time, so a drift of the oscillator over
the sweep is not mistaken for an energy effect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import period_and_white_stderr, piece_coordinates
from sphbench.analysis.indexing import Indexed
from sphbench.errors import AnalysisError
from sphbench.runfile import Table
from sphbench.sim.model.quantities import daily_rate

LOW_CHI2_P = 0.01  # a chi2/dof this improbably small says the points' errors are too big


@dataclass
class SegmentResult:
    """One segment after settling: set and measured current (A), torque (N m), period (s)."""

    index: int
    set_current_a: float
    current_a: float
    torque_nm: float
    period_s: float
    period_stderr_s: float
    events: int
    rate_s_per_day: float = float("nan")
    energy_percent: float = float("nan")
    energy_percent_e0: float = float("nan")
    nominal: bool = False
    compliance: bool = False
    period_stderr_white_s: float = float("nan")
    pieces: list | None = None  # the segment's PieceFit parts after settling
    temperature_c: float = float("nan")  # mean lab temperature over the segment (C)
    period_uncorrected_s: float = float("nan")  # T* before the thermal correction (s)


@dataclass
class LineFit:
    """A weighted straight line rate = slope x + intercept (s/day against %): the slope's
    standard error, scaled by sqrt(chi2/dof) when the points scatter beyond their own
    errors (``scaled``), chi2/dof itself, and the rms residual (s/day)."""

    slope: float
    slope_stderr: float
    intercept: float
    chi2_dof: float
    residual_rms: float
    scaled: bool
    dof: int

    @property
    def errors_too_large(self) -> bool:
        """Whether chi2/dof lies below its LOW_CHI2_P quantile for ``dof`` degrees of
        freedom: the points scatter so much less than their errors that those errors (and
        the slope's) are likely upper bounds."""
        from scipy.special import chdtri

        if not (self.dof > 0 and np.isfinite(self.chi2_dof)):
            return False
        return bool(self.chi2_dof < chdtri(self.dof, 1.0 - LOW_CHI2_P) / self.dof)


@dataclass
class Isochronism:
    """The fits of rate (s/day) against energy: the headline ``e0`` against 100 dE/E0 (the
    maintaining torque relative to the nominal segment's), and ``paper`` against the
    paper's 100 dE/E (each segment's own E); ``rate_stderr`` of each point (s/day)."""

    segments: list[SegmentResult]
    e0: LineFit
    paper: LineFit
    rate_stderr: np.ndarray


def segment_fits(ix: Indexed, session_of_piece: list[int | None], frequency_hz: float,
                 segments: Table, drive: Table | None, torque_constant: float,
                 settle_ticks: np.ndarray | None = None, timebase=None) -> list[SegmentResult]:
    """T* of each segment of ``segments`` (the run file's table) from its settle tick to its
    end, with the mean measured current of ``drive`` over the same span (A) and the torque
    k_t I (N m). ``settle_ticks`` overrides the table's own column."""
    seg_start, seg_end = segments["start_tick"], segments["end_tick"]
    seg_current, seg_session = segments["current_a"], segments.get("session")
    if settle_ticks is None:
        settle_ticks = segments["settle_tick"]
    drive_ticks = drive.get("ticks") if drive is not None else None
    drive_current = drive.get("current_a") if drive is not None else None
    drive_session = drive.get("session") if drive is not None else None
    drive_tripped = drive.get("tripped") if drive is not None else None
    out = []
    pieces = piece_coordinates(ix, frequency_hz, timebase)
    for k in range(len(seg_start)):
        start = int(settle_ticks[k])
        end = int(seg_end[k]) if int(seg_end[k]) >= 0 else np.iinfo(np.int64).max
        sess = None if seg_session is None else int(seg_session[k])
        sub = []
        for p, q, ps in zip(ix.pieces, pieces, session_of_piece):
            if sess is not None and ps is not None and ps != sess:
                continue
            sel = (p.ticks >= start) & (p.ticks <= end)
            if np.count_nonzero(sel) >= 1:
                sub.append(type(q)(q.t[sel], q.i[sel], q.t_origin_tick, q.session))
        n = sum(s.t.size for s in sub)
        if n < 3:
            raise AnalysisError(f"segment {k + 1} ({seg_current[k] * 1e3:g} mA) has {n} passages "
                                "after settling; shorten --settle or check the run")
        period, se = period_and_white_stderr(sub)
        cur, tripped = float(seg_current[k]), False
        if drive_ticks is not None and drive_current is not None and drive_ticks.size:
            sel = (drive_ticks >= start) & (drive_ticks < end)
            if drive_session is not None and sess is not None:
                sel &= drive_session == sess
            if np.any(sel):
                cur = float(np.mean(drive_current[sel]))
                if drive_tripped is not None:
                    tripped = bool(np.any(drive_tripped[sel]))
        out.append(SegmentResult(k, float(seg_current[k]), cur, torque_constant * cur, period,
                                 se, n, compliance=tripped, period_stderr_white_s=se,
                                 pieces=sub))
    return out


def line_fit(x: np.ndarray, y: np.ndarray, sigma: np.ndarray | None = None) -> LineFit:
    """Weighted least squares y = slope x + b with point errors ``sigma`` (unweighted when
    None or not all finite and positive). chi2/dof = sum (r / sigma)^2 / (n - 2); when it
    exceeds 1 the points scatter beyond their errors (a curvature, a systematic the errors
    do not hold) and the slope's error from the errors alone is scaled by sqrt(chi2/dof),
    the Birge ratio, rather than quoted too small."""
    nan = float("nan")
    if x.size < 2 or np.ptp(x) <= 0:
        return LineFit(nan, nan, nan, nan, nan, False, 0)
    weighted = sigma is not None and np.all(np.isfinite(sigma)) and np.all(sigma > 0)
    w = 1.0 / sigma**2 if weighted else np.ones_like(x)
    xm, ym = np.average(x, weights=w), np.average(y, weights=w)
    sxx = float((w * (x - xm) ** 2).sum())
    slope = float((w * (x - xm) * (y - ym)).sum() / sxx)
    b = float(ym - slope * xm)
    r = y - slope * x - b
    dof = x.size - 2
    rms = float(np.sqrt(np.mean(r * r)))
    if dof <= 0:
        se = float(np.sqrt(1.0 / sxx)) if weighted else nan
        return LineFit(slope, se, b, nan, rms, False, dof)
    if not weighted:
        return LineFit(slope, float(np.sqrt((r @ r) / dof / sxx)), b, nan, rms, False, dof)
    chi2 = float((w * r * r).sum()) / dof
    se = float(np.sqrt(1.0 / sxx))
    scaled = chi2 > 1.0
    return LineFit(slope, se * np.sqrt(chi2) if scaled else se, b, chi2, rms, scaled, dof)


def isochronism(results: list[SegmentResult]) -> Isochronism:
    """Rates against the nominal segments and the weighted linear fits rho = slope E% + b.

    The headline is against 100 dE/E0, the maintaining torque relative to the nominal
    segment's, against which a rate linear in energy stays a straight line; beside it the
    paper's 100 dE/E, divided by each segment's own E. Each point's rate error is its own
    T*'s (``period_stderr_s``, honest and never below its white figure); the nominal
    reference is common to all points and moves the intercept, not the slope. Segments
    are in time order and of equal dwell, so the drift interpolation between nominal
    segments runs over the segment number.
    """
    nominal_current = results[0].set_current_a
    nominal = [r for r in results if np.isclose(r.set_current_a, nominal_current)]
    pos = np.arange(len(results), dtype=float)
    nom_pos = np.array([pos[r.index] for r in nominal])
    nom_t = np.array([r.period_s for r in nominal])
    tau0 = float(np.mean([r.torque_nm for r in nominal]))
    for r in results:
        r.nominal = np.isclose(r.set_current_a, nominal_current)
        t0 = float(np.interp(pos[r.index], nom_pos, nom_t)) if nom_pos.size > 1 else nom_t[0]
        r.rate_s_per_day = float(daily_rate(r.period_s, t0))
        r.energy_percent = 100.0 * (r.torque_nm - tau0) / r.torque_nm
        r.energy_percent_e0 = 100.0 * (r.torque_nm - tau0) / tau0
    y = np.array([r.rate_s_per_day for r in results])
    sigma = np.array([86400.0 * r.period_stderr_s / r.period_s for r in results])
    paper = line_fit(np.array([r.energy_percent for r in results]), y, sigma)
    e0 = line_fit(np.array([r.energy_percent_e0 for r in results]), y, sigma)
    return Isochronism(results, e0, paper, sigma)
