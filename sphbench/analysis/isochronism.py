"""Isochronism (paper section 4.3): rate of each constant-drive segment against the
relative energy E% = 100 dE / E, with E proportional to the maintaining torque k_t I.

The nominal rate reference T0* comes from the segments at the nominal (first) current; with
two or more of them it is interpolated linearly in time, so a drift of the oscillator over
the sweep is not mistaken for an energy effect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import fit_shared_period, piece_coordinates
from sphbench.analysis.indexing import Indexed
from sphbench.errors import AnalysisError
from sphbench.runfile import Table
from sphbench.sim.model.quantities import daily_rate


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
class Isochronism:
    """The fits of rate (s/day) against energy: against E% (paper) and against dE/E0 (%)."""

    segments: list[SegmentResult]
    slope: float
    slope_stderr: float
    intercept: float
    residual_rms: float = float("nan")
    slope_e0: float = float("nan")
    slope_e0_stderr: float = float("nan")
    residual_e0_rms: float = float("nan")


def segment_fits(ix: Indexed, session_of_piece: list[int | None], frequency_hz: float,
                 segments: Table, drive: Table | None, torque_constant: float,
                 settle_ticks: np.ndarray | None = None) -> list[SegmentResult]:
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
    pieces = piece_coordinates(ix, frequency_hz)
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
                sub.append(type(q)(q.t[sel], q.i[sel], q.t_origin_tick))
        n = sum(s.t.size for s in sub)
        if n < 3:
            raise AnalysisError(f"segment {k + 1} ({seg_current[k] * 1e3:g} mA) has {n} passages "
                                "after settling; shorten --settle or check the run")
        period, _, _, sxx, dof = fit_shared_period(sub)
        ssr = 0.0
        for s in sub:
            r = s.t - period * s.i
            r = r - r.mean()
            ssr += float(r @ r)
        se = float(np.sqrt(ssr / dof / sxx)) if dof > 0 else float("nan")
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


def line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Least squares y = slope x + b: (slope, its standard error, b, rms residual)."""
    if x.size < 2 or np.ptp(x) <= 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    xm, ym = x.mean(), y.mean()
    sxx = float(((x - xm) ** 2).sum())
    slope = float(((x - xm) * (y - ym)).sum() / sxx)
    b = float(ym - slope * xm)
    r = y - slope * x - b
    dof = x.size - 2
    se = float(np.sqrt((r @ r) / dof / sxx)) if dof > 0 else float("nan")
    return slope, se, b, float(np.sqrt(np.mean(r * r)))


def isochronism(results: list[SegmentResult]) -> Isochronism:
    """Rates against the nominal segments and the linear fits rho = slope E% + b.

    E% is the paper's 100 dE/E, divided by each segment's own E (the headline); beside it
    100 dE/E0, divided by the nominal E0, against which a rate linear in energy stays a
    straight line. Each fit reports its rms residual, so a reader sees which one is linear.
    Segments are in time order and of equal dwell, so the drift interpolation between
    nominal segments runs over the segment number.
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
    slope, se, b, rms = line_fit(np.array([r.energy_percent for r in results]), y)
    slope0, se0, _, rms0 = line_fit(np.array([r.energy_percent_e0 for r in results]), y)
    return Isochronism(results, slope, se, b, rms, slope0, se0, rms0)
