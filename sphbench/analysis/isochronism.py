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
from sphbench.ground.errors import AnalysisError
from sphbench.ground.quantities import daily_rate
from sphbench.runfile import Table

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
    standard error, chi2/dof of the points against their own errors, and the rms residual
    (s/day). When chi2/dof exceeds 1 (``scaled``) a between-point scatter ``between``
    (s/day) was added to every point's error before the fit, which widens the slope's."""

    slope: float
    slope_stderr: float
    intercept: float
    chi2_dof: float
    residual_rms: float
    scaled: bool
    dof: int
    between: float = 0.0

    @property
    def coverage_95(self) -> float:
        """The factor on ``slope_stderr`` for a 95 % interval: Student's for ``dof`` where
        the between-point scatter was estimated from the points (4.30 for two degrees of
        freedom, the sweep's four energies off nominal), 1.96 where their errors are known."""
        from scipy.special import stdtrit

        if not self.scaled:
            return 1.959964
        return float(stdtrit(self.dof, 0.975)) if self.dof > 0 else float("nan")

    @property
    def point_factor(self) -> float:
        """The factor on tau^2 in each point's error (noise.few_dof_factor of ``dof``:
        nu / (nu - 2), 5 for two or fewer): read from so few residuals, tau^2 is as often
        low as high, and a point quoted with a low one is far off (on 80 twin sweeps of
        the lab profile, points' std z 1.19 and 3 % beyond 3 with tau^2 itself; 0.83 and
        1.7 % with the factor). The slope keeps tau^2 itself, with Student's factor for
        its interval (``coverage_95``): its z over the same sweeps has std 1.05, 1 % beyond
        3. 1 where the points do not scatter beyond their errors."""
        from sphbench.analysis.noise import few_dof_factor

        return few_dof_factor(self.dof) if self.scaled and self.between > 0 else 1.0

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
    paper's 100 dE/E (each segment's own E); ``rate_stderr`` of each point (s/day: its own
    T*'s, its reference's and, off nominal, the headline's between-point scatter)."""

    segments: list[SegmentResult]
    e0: LineFit
    paper: LineFit
    rate_stderr: np.ndarray
    off_nominal: bool = True  # the lines fitted to the segments off nominal (else to all)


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


def line_fit(x: np.ndarray, y: np.ndarray, sigma: np.ndarray | None = None,
             cov: np.ndarray | None = None) -> LineFit:
    """Weighted least squares y = slope x + b with point errors ``sigma``, or generalised
    least squares with their covariance ``cov`` (points that share an error, as rates
    against one interpolated reference do); unweighted when neither is usable.

    chi2/dof = r' C^-1 r / (n - 2). When it exceeds 1 the points scatter beyond their
    errors (the oscillator's wander between segments, which no segment's error holds, a
    bend of the curve), and rather than quote the slope too small the fit adds a
    between-point variance tau^2 to every point's (C + tau^2 I, tau^2 the one that brings
    chi2/dof to 1: the random-effects fit of Paule and Mandel, 1982), which widens the
    slope's error; with equal point errors this is the Birge ratio's scaling."""
    nan = float("nan")
    if x.size < 2 or np.ptp(x) <= 0:
        return LineFit(nan, nan, nan, nan, nan, False, 0)
    if cov is None and sigma is not None and np.all(np.isfinite(sigma)) and np.all(sigma > 0):
        cov = np.diag(sigma**2)
    weighted = cov is not None and np.all(np.isfinite(cov)) and np.all(np.diag(cov) > 0)
    dof = x.size - 2
    if not weighted:
        slope, b, slope_var, chi2 = _gls(x, y, np.eye(x.size))
        rms = float(np.sqrt(np.mean((y - slope * x - b) ** 2)))
        se = float(np.sqrt(slope_var * chi2)) if dof > 0 else nan  # the scatter is the error
        return LineFit(slope, se, b, nan, rms, False, dof)
    slope, b, slope_var, chi2 = _gls(x, y, cov)
    rms = float(np.sqrt(np.mean((y - slope * x - b) ** 2)))
    if dof <= 0:
        return LineFit(slope, float(np.sqrt(slope_var)), b, nan, rms, False, dof)
    if not chi2 > 1.0:
        return LineFit(slope, float(np.sqrt(slope_var)), b, chi2, rms, False, dof)
    tau2 = _between_variance(x, y, cov)
    wslope, wb, wvar, _ = _gls(x, y, cov + tau2 * np.eye(x.size))
    return LineFit(wslope, float(np.sqrt(wvar)), wb, chi2, rms, True, dof,
                   float(np.sqrt(tau2)))


def _gls(x: np.ndarray, y: np.ndarray, cov: np.ndarray) -> tuple[float, float, float, float]:
    """(slope, intercept, the slope's variance from ``cov``, chi2/dof) of y = slope x + b by
    generalised least squares (chi2/dof NaN without a degree of freedom)."""
    a = np.column_stack([x, np.ones_like(x)])
    winv = np.linalg.inv(cov)
    normal = a.T @ winv @ a
    slope, b = (float(v) for v in np.linalg.solve(normal, a.T @ winv @ y))
    r = y - slope * x - b
    dof = x.size - 2
    chi2 = float(r @ winv @ r) / dof if dof > 0 else float("nan")
    return slope, b, float(np.linalg.inv(normal)[0, 0]), chi2


def _between_variance(x: np.ndarray, y: np.ndarray, cov: np.ndarray) -> float:
    """tau^2 (s/day squared) with which chi2/dof of the line under cov + tau^2 I is 1 (it
    falls as tau^2 grows; Brent's method between 0 and the scatter about the unweighted
    line times the points, where chi2/dof is below 1)."""
    from sphbench.sim.model.roots import bracketed_root

    hi = float(np.mean((y - np.polyval(np.polyfit(x, y, 1), x)) ** 2)) * x.size
    # in the eigenbasis of cov, cov + tau^2 I is diagonal: each trial is a weighted line
    lam, vec = np.linalg.eigh(cov)
    # a handful of points: plain floats, a trial costs microseconds where numpy's calls
    # on arrays of four cost tens of them
    rows = list(zip(lam.tolist(), (vec.T @ x).tolist(), (vec.T @ np.ones_like(x)).tolist(),
                    (vec.T @ y).tolist()))
    dof = x.size - 2

    def excess(t2: float) -> float:
        sxx = sx1 = s11 = sxy = s1y = 0.0
        for lk, xk, ok, yk in rows:
            w = 1.0 / (lk + t2)
            sxx += w * xk * xk
            sx1 += w * xk * ok
            s11 += w * ok * ok
            sxy += w * xk * yk
            s1y += w * ok * yk
        det = sxx * s11 - sx1 * sx1
        slope, b = (s11 * sxy - sx1 * s1y) / det, (sxx * s1y - sx1 * sxy) / det
        chi2 = 0.0
        for lk, xk, ok, yk in rows:
            r = yk - slope * xk - b * ok
            chi2 += r * r / (lk + t2)
        return chi2 / dof - 1.0

    return bracketed_root(excess, 0.0, hi, xtol=1e-12 * hi)


def reference_weights(pos: np.ndarray, nom_pos: np.ndarray) -> np.ndarray:
    """W[k, j]: the weight of nominal segment j in the reference T0* of segment k, linear
    interpolation over the segment number (the nearest nominal beyond the last or before
    the first; the one nominal where there is one)."""
    w = np.empty((pos.size, nom_pos.size))
    for j in range(nom_pos.size):
        w[:, j] = (np.interp(pos, nom_pos, np.eye(nom_pos.size)[j]) if nom_pos.size > 1
                   else 1.0)
    return w


def _same_current(a: float, b: float) -> bool:
    """numpy.isclose's rule (rtol 1e-5, atol 1e-8 A) for two set currents, without its
    array machinery."""
    return abs(a - b) <= 1e-8 + 1e-5 * abs(b)


def isochronism(results: list[SegmentResult]) -> Isochronism:
    """Rates against the nominal segments and the fits rho = slope E% + b.

    The headline is against 100 dE/E0, the maintaining torque relative to the nominal
    segment's, against which a rate linear in energy stays a straight line; beside it the
    paper's 100 dE/E, divided by each segment's own E. A point's rate carries its own T*'s
    error (``period_stderr_s``, never below its white figure) and its reference's: T0* is
    interpolated between the nominal segments, so the rates share their errors (a nominal
    segment's error moves the points near it more than those far from it: in a sweep that
    climbs in time, a slope). The lines are fitted by generalised least squares with that
    covariance to the segments off nominal: a nominal segment's rate is zero by
    construction (its error is in the others'), so it is drawn, not fitted. With fewer
    than two energies off nominal, every point is fitted with its own error. Segments are
    in time order and of equal dwell, so the interpolation runs over the segment number.
    """
    nominal_current = results[0].set_current_a
    nominal = [r for r in results if _same_current(r.set_current_a, nominal_current)]
    pos = np.arange(len(results), dtype=float)
    nom_idx = np.array([r.index for r in nominal])
    nom_pos = pos[nom_idx]
    nom_t = np.array([r.period_s for r in nominal])
    tau0 = float(np.mean([r.torque_nm for r in nominal]))
    for r in results:
        r.nominal = _same_current(r.set_current_a, nominal_current)
        t0 = float(np.interp(pos[r.index], nom_pos, nom_t)) if nom_pos.size > 1 else nom_t[0]
        r.rate_s_per_day = float(daily_rate(r.period_s, t0))
        r.energy_percent = 100.0 * (r.torque_nm - tau0) / r.torque_nm
        r.energy_percent_e0 = 100.0 * (r.torque_nm - tau0) / tau0
    y = np.array([r.rate_s_per_day for r in results])
    period = np.array([r.period_s for r in results])
    period_se = np.array([r.period_stderr_s for r in results])
    own = 86400.0 * period_se / period
    # d rho_k = (86400 / T_k) (dT_k - sum_j W_kj dT_j), to first order in the periods
    jac = np.eye(pos.size)
    jac[:, nom_idx] -= reference_weights(pos, nom_pos)
    jac *= (86400.0 / period)[:, None]
    cov = (jac * period_se**2) @ jac.T
    off = ~np.array([r.nominal for r in results])
    # the nominal segments' points carry their own error (the reference's), the others
    # their rate's with the reference's part
    sigma = np.where(off, np.sqrt(np.clip(np.diag(cov), 0.0, None)), own)
    e_paper = np.array([r.energy_percent for r in results])
    e_e0 = np.array([r.energy_percent_e0 for r in results])
    if np.unique(e_e0[off]).size >= 2:
        sub = np.ix_(off, off)
        paper = line_fit(e_paper[off], y[off], cov=cov[sub])
        e0 = line_fit(e_e0[off], y[off], cov=cov[sub])
        # the headline's between-point scatter is in every point's error off nominal
        sigma = np.where(off, np.hypot(sigma, e0.between * np.sqrt(e0.point_factor)), sigma)
    else:
        paper = line_fit(e_paper, y, sigma)
        e0 = line_fit(e_e0, y, sigma)
        sigma = np.hypot(sigma, e0.between * np.sqrt(e0.point_factor))
        return Isochronism(results, e0, paper, sigma, off_nominal=False)
    return Isochronism(results, e0, paper, sigma)
