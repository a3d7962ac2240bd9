"""The counter's time base against a 1 PPS reference: every counter tick mapped to
reference (SI) seconds, with the map's own uncertainty.

The counter counts the DS3231's 32768 Hz. Its elapsed time ``c = (tick - tick_0) / f_nom``
(s) runs fast by the RTC's fractional frequency offset y (``c = n (1 + y)`` for reference
seconds n). Each PPS edge k is latched by the same counter as the passages: counter time
c_k at reference second n_k (a whole number, counted from the session's first edge). The
correction ``D(c) = n - c`` (s) is smooth (the DS3231 changes frequency in small steps
every 64 s, with temperature and with age), while each c_k carries the counter's rounding
(uniform over one tick, 30.5 us, 8.8 us rms) and the receiver's jitter (tens of ns). So D is
fitted by least squares as a continuous piecewise-linear function of c with knots every
``KNOT_S`` (1024 s: the rounding averaged over a thousand edges, to about 0.4 us at a knot,
where the DS3231's own 64 s steps, 0.02 ppm, wander the phase by 1.3 us each: a random
walk, 5 us over a knot interval, that the knots' spacing balances against the rounding and
the uncertainty carries).

A passage at counter time c then happens at reference time ``c + D(c)``. Edges displaced
from the fit by more than GLITCH_TICKS (a receiver glitch) are flagged and left out. An
outage (missing edges) is bridged by the fit's one straight piece across it, the RTC at
constant frequency, with a variance that grows across the gap as a Brownian bridge of the
RTC's measured frequency wander; beyond the last edge the map extrapolates with the same
growth. Without a reference (no /reference group) every rate is relative to the DS3231:
its datasheet bound (DS3231_BOUND_PPM over 0-40 C, plus about DS3231_AGING_PPM a year of
aging) is carried as a separate systematic, never mixed into the statistical errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sphbench.ground.errors import AnalysisError
from sphbench.ground.quantities import SECONDS_PER_DAY

KNOT_S = 1024.0  # spacing of the first map's knots (counter s); the final one is chosen
WANDER_INTERVALS = 8  # a run too short for KNOT_S measures the RTC's wander over this many
MIN_KNOT_S, MAX_KNOT_S = 64.0, 4096.0  # the range of the final spacing (counter s)
GLITCH_TICKS = 4.0  # an edge further than this from the fit (ticks, 122 us) is a glitch
GLITCH_SIGMA = 8.0  # ... or further than this many robust standard deviations
DS3231_BOUND_PPM = 2.0  # DS3231SN frequency accuracy over 0-40 C (datasheet)
DS3231_AGING_PPM = 1.0  # its aging in the first year (datasheet "frequency vs. aging")
MIN_EDGES = 3
# the farthest a DS3231 can be from true seconds: its datasheet's bound and a year's aging,
# plus all the aging register can trim (+-12.8 ppm), with margin. A "reference" that puts it
# farther off is not a 1 PPS (a 1.1 Hz output, a 2 Hz one) and is refused as a time base
REFERENCE_LIMIT_PPM = 50.0
PPS_INTERVAL_TOLERANCE = 0.01  # how far (s) an edge interval may be from whole seconds
WINDOW_S = 256.0  # the windows of the offset's time series (reference s)


@dataclass
class SessionMap:
    """The map of one counter session: knots (counter s from ``origin_tick``), the
    correction D = reference - counter (s) at them, and what its covariance is made of:
    ``bands`` the tridiagonal normal matrix of the fit (banded storage, upper form) times
    ``s2`` its residual variance (s^2), plus ``extra`` (s^2) on every knot (covariance
    s2 M^-1 + extra I, never formed: a week has thousands of knots); the edges' counter
    times and reference seconds; gaps (start, end counter s) without edges; the glitched
    edges' ticks; ``diffusion`` the RTC's phase diffusion (s^2 per s) that bridges a gap;
    ``rms_s`` the fit's residual rms (the rounding and the jitter)."""

    session: int | None
    origin_tick: int
    knots: np.ndarray
    values: np.ndarray
    bands: np.ndarray
    s2: float
    extra: float
    c: np.ndarray
    n: np.ndarray
    gaps: list[tuple[float, float]]
    glitch_ticks: np.ndarray
    diffusion: float
    rms_s: float
    frequency_hz: float

    def variance_of(self, g: np.ndarray) -> float:
        """Variance (s^2) of sum_j g_j D_j, the knots' values weighted by ``g``."""
        from scipy.linalg import solveh_banded

        return float(self.s2 * (g @ solveh_banded(self.bands, g)) + self.extra * (g @ g))

    def wander_variance(self, g: np.ndarray, c: np.ndarray, w: np.ndarray) -> float:
        """Variance (s^2) of what the RTC's wander leaves in sum_k w_k (passage k's time) for
        passages at counter times ``c`` with weights ``w``, ``g`` the same weights carried to
        the knots (sum_k w_k B(c_k), B the interpolation): the map's knot values are least
        squares through the edges, sum_j g_j D_j = sum_e h_e d_e with h = B_e M^-1 g, and
        the error is sum_e h_e W(c_e) - sum_k w_k W(c_k) for the wander W of the counter's
        phase. For W a random walk of diffusion D (the DS3231's independent 64 s steps) that
        is D times the integral over u of (sum_e h_e [c_e > u] - sum_k w_k [c_k > u])^2:
        exact between knots, across a gap and beyond the last edge alike (the knots carried
        D K / 6 each before this, the bridge's mean, which counts an error that a smooth
        weight averages over a knot interval twenty times over for T*)."""
        from scipy.linalg import solveh_banded

        if not self.diffusion > 0 or not c.size:
            return 0.0
        z = solveh_banded(self.bands, g)
        j, a = self.basis(self.c)
        h = z[j] * (1.0 - a) + z[j + 1] * a
        at = np.concatenate([self.c, np.asarray(c, dtype=float)])
        coef = np.concatenate([h, -np.asarray(w, dtype=float)])
        order = np.argsort(at, kind="stable")  # two sorted runs: a merge
        at, coef = at[order], coef[order]
        # the sum over the points beyond u, constant between consecutive points
        beyond = np.cumsum(coef[::-1])[::-1][1:]
        return float(self.diffusion * np.sum(beyond * beyond * np.diff(at)))

    def knot_sd(self, j: int) -> float:
        """Standard uncertainty (s) of the correction at knot ``j``."""
        g = np.zeros(self.knots.size)
        g[j] = 1.0
        return float(np.sqrt(self.variance_of(g)))

    def counter_s(self, ticks: np.ndarray) -> np.ndarray:
        """Counter seconds of ``ticks`` from the session's first edge."""
        return (np.asarray(ticks, dtype=np.int64) - self.origin_tick) / self.frequency_hz

    def basis(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index j, weight on knot j + 1) of linear interpolation at counter times ``c``;
        beyond the ends the end pieces extend."""
        j = np.clip(np.searchsorted(self.knots, c, side="right") - 1, 0, self.knots.size - 2)
        w = (c - self.knots[j]) / (self.knots[j + 1] - self.knots[j])
        return j, w

    def correction(self, c: np.ndarray) -> np.ndarray:
        """D (s) at counter times ``c`` (s from origin_tick)."""
        j, w = self.basis(c)
        return self.values[j] * (1.0 - w) + self.values[j + 1] * w

    @property
    def y(self) -> np.ndarray:
        """The counter's fractional frequency over each knot interval (counter fast > 0)."""
        dv = np.diff(self.values)
        dk = np.diff(self.knots)
        return -dv / (dk + dv)

    @property
    def span_s(self) -> float:
        return float(self.c[-1] - self.c[0])

    def windowed_offset(self, window_s: float = WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
        """The counter's fractional frequency (fast > 0) in windows of ``window_s`` of
        reference seconds, each from a straight line through its edges: (mid counter s from
        the first edge, y). Windows with fewer than a quarter of their edges are left out.
        Finer than the map's knots, and noisier: the rounding alone gives about 0.007 ppm
        over 256 s, the DS3231's 0.02 ppm steps every 64 s about 0.01 ppm more."""
        k = np.floor((self.n - self.n[0]) / window_s).astype(np.int64)
        mids, ys = [], []
        for j in np.unique(k):
            sel = k == j
            if np.count_nonzero(sel) < window_s / 4:
                continue
            slope = np.polyfit(self.n[sel], self.c[sel], 1)[0]  # counter s per reference s
            mids.append(float(self.c[sel].mean()))
            ys.append(float(slope - 1.0))
        return np.array(mids), np.array(ys)


@dataclass
class Timebase:
    """The run's time base. ``source`` is "gps-pps" (the maps of each session) or
    "ds3231" (no reference: counter seconds are taken as seconds, with the datasheet's
    systematic). ``offset_ppm`` the RTC's mean frequency offset (ppm, fast > 0) with
    ``offset_u_ppm``, ``drift_ppm_per_day`` with its error; ``edges``, ``missing_edges``,
    ``largest_gap_s``, ``glitches`` (flagged edges); ``adev`` the counter against the PPS
    at octave taus ((tau s, ADEV) pairs); ``notes`` what a reader must know."""

    source: str
    frequency_hz: float
    maps: dict = field(default_factory=dict)  # session -> SessionMap
    passage_session: np.ndarray | None = None
    offset_ppm: float = float("nan")
    offset_u_ppm: float = float("nan")
    drift_ppm_per_day: float = float("nan")
    drift_u_ppm_per_day: float = float("nan")
    edges: int = 0
    missing_edges: int = 0
    largest_gap_s: float = 0.0
    glitches: int = 0
    glitch_ticks: list = field(default_factory=list)
    rms_s: float = float("nan")
    adev: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def referenced(self) -> bool:
        return self.source == "gps-pps"

    @property
    def systematic_ppm(self) -> float | None:
        """The DS3231's datasheet bound on a rate measured without a reference (ppm)."""
        return None if self.referenced else DS3231_BOUND_PPM + DS3231_AGING_PPM

    def rounding_floor(self, span_s: float, offset_ppm: float | None = None) -> float:
        """The least fractional uncertainty of a mean frequency over ``span_s`` (s): where
        the PPS keeps the same phase against the counter (an offset that moves it less than
        a tick over the span, the jitter far below a tick) the rounding does not average
        out, and the two ends' roundings remain, tick / sqrt(6) over the span. An offset y
        sweeps the phase through y f span ticks: that many periods of the rounding's
        sawtooth average it down by as much."""
        if not span_s > 0:
            return np.inf
        y = self.offset_ppm if offset_ppm is None else offset_ppm
        cycles = abs(y) * 1e-6 * self.frequency_hz * span_s if np.isfinite(y) else 0.0
        return 1.0 / (self.frequency_hz * np.sqrt(6.0) * span_s * max(1.0, cycles))

    def _map_of(self, session: int | None) -> SessionMap | None:
        if session in self.maps:
            return self.maps[session]
        return None

    def session_of(self, first_event: int) -> int | None:
        if self.passage_session is None:
            return None
        return int(self.passage_session[first_event])

    def correction(self, ticks: np.ndarray, session: int | None) -> np.ndarray:
        """D (s) at counter ``ticks`` of ``session``: reference time minus counter time,
        from the session's first edge. A session without edges takes the run's mean
        offset (its notes say so); without a reference, zero."""
        ticks = np.asarray(ticks, dtype=np.int64)
        m = self._map_of(session)
        if m is not None:
            return m.correction(m.counter_s(ticks))
        if not self.referenced or not np.isfinite(self.offset_ppm):
            return np.zeros(ticks.size)
        c = (ticks - (ticks[0] if ticks.size else 0)) / self.frequency_hz
        return -c * self.offset_ppm * 1e-6 / (1.0 + self.offset_ppm * 1e-6)

    def piece_correction(self, ticks: np.ndarray, first_event: int) -> np.ndarray:
        """The correction of one piece's passages relative to its first (s): what turns
        its counter seconds into reference seconds."""
        d = self.correction(ticks, self.session_of(first_event))
        return d - d[0] if d.size else d

    def reference_stderr(self, pieces, coefficients) -> float:
        """Standard error (s) that the map's own uncertainty adds to an estimate that is
        linear in the passage times, ``sum w t`` with per-piece weights from
        ``coefficients`` (mean i, scale, c0, c1, c2: w = c0 u + c1 u^2 + c2, as
        Chronometry.period_weight_coefficients): the knots' covariance through the
        weights, plus each bridged gap's variance through the weights inside it."""
        if not self.referenced:
            return 0.0
        total = 0.0
        per_map: dict[int, np.ndarray] = {}
        points: dict[int, list] = {}
        for p, (mi, scale, c0, c1, c2) in zip(pieces, coefficients):
            m = self._map_of(p.session)
            if m is None:
                continue
            u = (p.i - mi) / scale
            w = c0 * u + c1 * u * u + c2
            c = (p.t_origin_tick - m.origin_tick) / self.frequency_hz + p.t
            j, a = m.basis(c)
            g = per_map.setdefault(id(m), np.zeros(m.knots.size))
            g += np.bincount(j, w * (1.0 - a), m.knots.size)
            g += np.bincount(j + 1, w * a, m.knots.size)
            points.setdefault(id(m), []).append((c, w))
        for m in self.maps.values():
            g = per_map.get(id(m))
            if g is not None:
                # the rounding averaged at the knots, and the wander the map does not follow
                # (between its knots, across a gap, beyond its edges)
                c, w = (np.concatenate(v) for v in zip(*points[id(m)]))
                total += m.variance_of(g) + m.wander_variance(g, c, w)
        return float(np.sqrt(total))


def no_reference(frequency_hz: float) -> Timebase:
    """The time base of a run without a PPS: the DS3231's seconds, with its systematic."""
    tb = Timebase("ds3231", float(frequency_hz))
    tb.notes.append(f"no 1 PPS reference: every rate is relative to the DS3231, whose "
                    f"datasheet allows +-{DS3231_BOUND_PPM:g} ppm over 0-40 C plus about "
                    f"+-{DS3231_AGING_PPM:g} ppm of aging a year (+-"
                    f"{(DS3231_BOUND_PPM + DS3231_AGING_PPM) * 1e-6 * SECONDS_PER_DAY:.2f} "
                    "s/day): a systematic, not in the uncertainties quoted")
    return tb


def refused_reference(frequency_hz: float, why: str) -> Timebase:
    """The DS3231's time base for a run whose /reference edges are not a 1 PPS, said so."""
    tb = no_reference(frequency_hz)
    tb.notes.insert(0, f"the /reference edges are refused as a time base: {why}; the run is "
                    "analysed on the DS3231 alone (set the receiver's timepulse to 1 Hz)")
    return tb


def _not_one_pps(ticks: np.ndarray, sess: np.ndarray, frequency_hz: float) -> str | None:
    """Why the edges are no 1 PPS (most intervals, per session, are not whole seconds), or
    None. Missing edges make intervals of whole seconds too; a glitch is one interval."""
    gaps = np.concatenate([np.diff(ticks[sess == s]) for s in np.unique(sess)]) / frequency_hz
    gaps = gaps[gaps > 0]
    if not gaps.size:
        return None
    whole = np.round(gaps)
    off = (whole < 1) | (np.abs(gaps - whole) > PPS_INTERVAL_TOLERANCE)
    if np.count_nonzero(off) <= gaps.size // 2:
        return None
    med = float(np.median(gaps))
    return f"its edges come every {med:.4g} counter s (a {1 / med:.4g} Hz output), not on whole seconds"


def edge_numbers(ticks: np.ndarray, frequency_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(reference second of each edge from the first, kept) for one session's edge ticks:
    the whole seconds between consecutive edges, counted at the counter's own mean rate
    (found from a first count at the nominal rate); an edge that is no whole second after
    the one before (a double pulse) is not kept."""
    ticks = np.asarray(ticks, dtype=np.int64)
    keep = np.ones(ticks.size, bool)
    d = np.diff(ticks) / frequency_hz
    rate = 1.0
    for _ in range(2):
        steps = np.rint(d / rate)
        good = steps >= 1
        if not np.any(good):
            break
        n = np.concatenate([[0.0], np.cumsum(np.where(good, steps, 0.0))])
        if n[-1] > 0:
            rate = float((ticks[-1] - ticks[0]) / frequency_hz / n[-1])
    keep[1:] = steps >= 1
    # a pulse that is not whole seconds after its predecessor: the fraction left over
    off = np.abs(d / rate - steps) > 0.25
    keep[1:] &= ~off
    kept = np.flatnonzero(keep)
    dk = np.diff(ticks[kept]) / frequency_hz
    n = np.concatenate([[0.0], np.cumsum(np.rint(dk / rate))])
    return n, kept


def aligned_spacing(c: np.ndarray, n: np.ndarray, frequency_hz: float, knot_s: float
                    ) -> tuple[float, float]:
    """(knot spacing s, the rounding's sawtooth period s). With a jitter far below a tick,
    the PPS's rounding against the counter is a sawtooth: the fractional count of a second,
    f (1 + y) mod 1, moves the phase by that much each second, one period of the sawtooth in
    1 / that many seconds. Knots a whole number of periods apart average it out; near a whole
    number of ticks a second (a period longer than the spacing) nothing can, and the floors
    of the uncertainties (Timebase.rounding_floor) say so."""
    span_n = float(n[-1] - n[0])
    if span_n <= 0:
        return knot_s, np.inf
    per_second = (c[-1] - c[0]) * frequency_hz / span_n  # counts a reference second
    frac = abs(per_second - np.rint(per_second))
    period = 1.0 / frac if frac > 0 else np.inf
    if not period < knot_s / 2:
        return knot_s, period
    return max(np.rint(knot_s / period), 1.0) * period, period


def _knots(c: np.ndarray, knot_s: float) -> np.ndarray:
    """Knots every ``knot_s`` over [c0, c_end], none inside a stretch without edges (the
    gap is then one straight piece), the ends at the first and last edge."""
    lo, hi = float(c[0]), float(c[-1])
    # whole spacings from the first edge (aligned_spacing's periods), the last one up to
    # one and a half long
    count = max(int(np.floor((hi - lo) / knot_s - 0.5)), 0)
    grid = np.concatenate([lo + knot_s * np.arange(count + 1), [hi]])
    if grid.size > 2:
        # a knot whose nearest edge is further than a quarter of the spacing sits in a gap
        k = np.clip(np.searchsorted(c, grid[1:-1]), 1, c.size - 1)
        near = np.minimum(np.abs(c[k] - grid[1:-1]), np.abs(c[k - 1] - grid[1:-1]))
        grid = np.concatenate([[lo], grid[1:-1][near <= knot_s / 4], [hi]])
    return grid


def _fit(c: np.ndarray, dval: np.ndarray, knots: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares piecewise-linear fit: (values at knots, the normal matrix in banded
    storage (upper form, for scipy.linalg.solveh_banded), residuals)."""
    from scipy.linalg import LinAlgError, solveh_banded

    m = knots.size
    j = np.clip(np.searchsorted(knots, c, side="right") - 1, 0, m - 2)
    w = (c - knots[j]) / (knots[j + 1] - knots[j])
    a, b = 1.0 - w, w
    bands = np.zeros((2, m))
    bands[1] = np.bincount(j, a * a, m) + np.bincount(j + 1, b * b, m)
    bands[0, 1:] = np.bincount(j, a * b, m)[:-1]
    rhs = np.bincount(j, a * dval, m) + np.bincount(j + 1, b * dval, m)
    try:
        values = solveh_banded(bands, rhs)
    except (LinAlgError, ValueError):
        raise AnalysisError("the PPS edges do not determine the time base") from None
    fit = values[j] * a + values[j + 1] * b
    return values, bands, dval - fit


def _fit_pass(c_all: np.ndarray, n: np.ndarray, spacing: float, tick: float):
    """One least-squares map with knots ``spacing`` apart, glitched edges found and left
    out: (knots, values, normal matrix bands, residuals, glitch mask, c, n kept)."""
    glitch = np.zeros(c_all.size, bool)
    for _ in range(3):
        c, nn = c_all[~glitch], n[~glitch]
        knots = _knots(c, spacing)
        values, bands, resid = _fit(c, nn - c, knots)
        scale = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
        limit = max(GLITCH_TICKS * tick, GLITCH_SIGMA * scale)
        new = np.abs((n - c_all) - np.interp(c_all, knots, values)) > limit
        if np.array_equal(new, glitch):
            break
        glitch = new
    return knots, values, bands, resid, glitch, c, nn


def _wander(knots: np.ndarray, values: np.ndarray) -> float:
    """The RTC's phase diffusion D (s^2 per s) from the frequencies of a map's knot
    intervals: their Allan variance at the spacing K is D / K for a random-walk phase (the
    DS3231's independent 64 s steps); an upper bound, the rounding being in them too."""
    dk = np.diff(knots)
    y = -np.diff(values) / dk
    if y.size < 3:
        return 0.0
    return 0.5 * float(np.mean(np.diff(y) ** 2)) * float(np.median(dk))


def session_map(ticks: np.ndarray, session: int | None, frequency_hz: float,
                knot_s: float | None = None) -> SessionMap | None:
    """The map of one session from its edges' ticks; None with fewer than MIN_EDGES.

    The knots' spacing balances the two errors of a linear map: the RTC's wander between
    knots (variance D K / 6 for a phase diffusing by D per second) against the rounding
    averaged over the K edges of an interval (about 2 s^2 / K): K = sqrt(12 s^2 / D),
    within MIN_KNOT_S to MAX_KNOT_S (D and s^2 from a first map at KNOT_S). ``knot_s``
    fixes it instead."""
    ticks = np.asarray(ticks, dtype=np.int64)
    if ticks.size < MIN_EDGES:
        return None
    n, kept = edge_numbers(ticks, frequency_hz)
    tick = 1.0 / frequency_hz
    origin = int(ticks[kept[0]])
    c_all = (ticks[kept] - origin) / frequency_hz
    knots, values, bands, resid, glitch, c, nn = _fit_pass(c_all, n, KNOT_S, tick)
    s2 = max(float(resid @ resid) / max(c.size - knots.size, 1), tick * tick / 12.0)
    # the wander that sets the knots' spacing (none measured: KNOT_S), and the one the map
    # carries in its uncertainty
    spacing_diffusion = diffusion = _wander(knots, values)
    span = float(c_all[-1] - c_all[0])
    if knots.size < 4 and span >= WANDER_INTERVALS * MIN_KNOT_S:
        # too short for three of KNOT_S: the wander from WANDER_INTERVALS shorter ones (an
        # upper bound still, their rounding in it). Unmeasured, it was taken as none, and a
        # 20-minute run's map one straight line: the DS3231's 0.02 ppm steps, which wander
        # its phase by 1.3 us every 64 s, were left in the passage times uncounted (a rate
        # trend quoted at a seventh of its error)
        k, v = _fit_pass(c_all, n, span / WANDER_INTERVALS, tick)[:2]
        diffusion = _wander(k, v)
    if knot_s is None:
        knot_s = (float(np.clip(np.sqrt(12.0 * s2 / spacing_diffusion), MIN_KNOT_S,
                                MAX_KNOT_S)) if spacing_diffusion > 0 else KNOT_S)
    spacing, period = aligned_spacing(c_all, n, frequency_hz, knot_s)
    if spacing != KNOT_S:
        knots, values, bands, resid, glitch, c, nn = _fit_pass(c_all, n, spacing, tick)
        s2 = max(float(resid @ resid) / max(c.size - knots.size, 1), tick * tick / 12.0)
    # beyond the fit's own error, a knot carries what the rounding's sawtooth leaves of a
    # period beyond the whole ones (rms about tick P / (sqrt 12 K))
    part = tick * min(period, spacing) / (np.sqrt(12.0) * spacing)
    extra = part * part  # the wander is SessionMap.wander_variance's
    gaps = [(float(c[k]), float(c[k + 1])) for k in np.flatnonzero(np.diff(nn) > 1.5)]
    # rejected edges of the first pass were never whole-second ones: count them as glitches
    dropped = np.setdiff1d(np.arange(ticks.size), kept)
    glitch_ticks = np.concatenate([ticks[kept][glitch], ticks[dropped]])
    if diffusion == 0.0 and c.size > 1:
        diffusion = (tick / float(c[-1] - c[0])) ** 2 * KNOT_S
    return SessionMap(session, origin, knots, values, bands, s2, extra, c, nn, gaps,
                      np.sort(glitch_ticks),
                      diffusion, float(np.sqrt(s2)), float(frequency_hz))


EXTRAPOLATE_NOTE_S = 120.0  # passages this far beyond the edges are worth a note (s)


def fit_timebase(reference, passage_session: np.ndarray | None, frequency_hz: float,
                 knot_s: float | None = None, passage_ticks: np.ndarray | None = None
                 ) -> Timebase:
    """The run's time base from its /reference table (ticks, session) and the passages'
    sessions (and ticks, to say where passages lie beyond the edges); ``no_reference``
    when there are too few edges."""
    if reference is None or len(reference) < MIN_EDGES:
        return no_reference(frequency_hz)
    ticks = np.asarray(reference["ticks"], dtype=np.int64)
    sess = reference.get("session")
    sess = np.zeros(ticks.size, np.int64) if sess is None else np.asarray(sess, np.int64)
    why = _not_one_pps(ticks, sess, frequency_hz)
    if why is not None:
        return refused_reference(frequency_hz, why)
    tb = Timebase("gps-pps", float(frequency_hz), passage_session=passage_session)
    for s in np.unique(sess):
        sel = sess == s
        m = session_map(ticks[sel], None if passage_session is None else int(s), frequency_hz,
                        knot_s)
        if m is not None:
            tb.maps[m.session] = m
    if not tb.maps:
        return no_reference(frequency_hz)
    _summarise(tb, ticks.size)
    if not abs(tb.offset_ppm) <= REFERENCE_LIMIT_PPM:
        return refused_reference(
            frequency_hz, f"it puts the DS3231 {tb.offset_ppm:+.1f} ppm off true seconds, "
            f"beyond the +-{REFERENCE_LIMIT_PPM:g} ppm any DS3231 can be (a PPS at the wrong "
            "rate?)")
    if passage_session is not None:
        missing = sorted(set(np.unique(passage_session).tolist()) - set(tb.maps))
        if missing:
            tb.notes.append(f"counter session(s) {', '.join(str(s + 1) for s in missing)} have "
                            "no PPS edges: their times are mapped with the run's mean RTC offset")
    if passage_ticks is not None and len(passage_ticks):
        beyond = 0.0
        for key, m in tb.maps.items():
            sel = (slice(None) if passage_session is None or key is None
                   else np.asarray(passage_session) == key)
            c = m.counter_s(np.asarray(passage_ticks)[sel])
            if c.size:
                beyond = max(beyond, float(c.max() - m.c[-1]), float(m.c[0] - c.min()))
        if beyond > EXTRAPOLATE_NOTE_S:
            tb.notes.append(f"passages lie up to {beyond:.0f} s beyond the PPS edges (an "
                            "outage at an end of the run): their times are extrapolated by "
                            "the RTC at its last measured frequency, the uncertainty growing "
                            "with the distance")
    return tb


def _summarise(tb: Timebase, received: int) -> None:
    """Offset, drift, counts, gaps and the ADEV of the maps into ``tb``."""
    maps = list(tb.maps.values())
    span = sum(m.span_s for m in maps)
    # the mean offset over every session, weighted by span; its uncertainty the larger of the
    # fit's (the end knots) and the scatter of the interval frequencies (the RTC's wander)
    ys, yt, fit_var, spans = [], [], 0.0, []
    for m in maps:
        d = m.values[-1] - m.values[0]
        y_mean = -d / (m.span_s + d) if m.span_s > 0 else np.nan
        spans.append(m.span_s)
        ys.append(y_mean)
        ends = np.zeros(m.knots.size)
        ends[0], ends[-1] = -1.0, 1.0
        var_d = m.variance_of(ends)
        fit_var += (m.span_s / span) ** 2 * var_d / max(m.span_s, 1e-9) ** 2 if span > 0 else 0
        mid = 0.5 * (m.knots[1:] + m.knots[:-1])
        yt.append((m.origin_tick / tb.frequency_hz + mid, m.y))
    w = np.asarray(spans) / span if span > 0 else np.ones(len(maps)) / len(maps)
    y0 = float(np.nansum(w * np.asarray(ys)))
    t_all = np.concatenate([t for t, _ in yt])
    y_all = np.concatenate([y for _, y in yt])
    tb.adev = _adev(max(maps, key=lambda m: m.span_s))
    # as an estimate of the RTC's offset (not only of this run's mean) the mean carries the
    # RTC's wander: the ADEV at the longest tau, carried to the span as white FM would
    # (an upper bound where the rounding, white PM, still dominates that tau)
    # (taus up to an eighth of the span: the longest ones rest on two or three differences)
    good = [(t, d) for t, d in tb.adev if t <= span / 8] or tb.adev[:1]
    wander = good[-1][1] * np.sqrt(good[-1][0] / span) if good and span > 0 else 0.0
    tb.offset_ppm = 1e6 * y0
    tb.offset_u_ppm = 1e6 * max(np.sqrt(fit_var), wander, tb.rounding_floor(span, 1e6 * y0))
    if y_all.size >= 3 and np.ptp(t_all) > 0:
        a = np.vstack([t_all - t_all.mean(), np.ones(t_all.size)]).T
        coef, res, *_ = np.linalg.lstsq(a, y_all, rcond=None)
        r = y_all - a @ coef
        s2 = float(r @ r) / max(y_all.size - 2, 1)
        se = np.sqrt(s2 / float(((t_all - t_all.mean()) ** 2).sum()))
        tb.drift_ppm_per_day = float(coef[0]) * 1e6 * SECONDS_PER_DAY
        tb.drift_u_ppm_per_day = float(se) * 1e6 * SECONDS_PER_DAY
    used = sum(m.c.size for m in maps)
    tb.edges = int(received)
    tb.missing_edges = int(sum(int(m.n[-1] - m.n[0] + 1) - m.n.size for m in maps))
    tb.largest_gap_s = float(max((b - a for m in maps for a, b in m.gaps), default=0.0))
    tb.glitch_ticks = [int(t) for m in maps for t in m.glitch_ticks]
    tb.glitches = len(tb.glitch_ticks)
    tb.rms_s = float(np.sqrt(sum(m.rms_s ** 2 * m.c.size for m in maps) / max(used, 1)))
    if tb.glitches:
        tb.notes.append(f"{tb.glitches} PPS edge(s) displaced from the time base (a receiver "
                        f"glitch) were left out, the first at counter tick {tb.glitch_ticks[0]}")
    if tb.missing_edges:
        tb.notes.append(f"{tb.missing_edges} PPS edge(s) missing; the largest gap "
                        f"({tb.largest_gap_s:.0f} s) is bridged by the RTC at constant "
                        "frequency, its uncertainty growing across it")


def _adev(m: SessionMap) -> list[tuple[float, float]]:
    """ADEV of the counter against the PPS at octave taus from 1 s: the phase -D at each
    whole second, missing seconds filled by the map."""
    from sphbench.analysis.stability import oadev

    n = m.n.astype(np.int64)
    if n.size < 16:
        return []
    full = np.arange(n[0], n[-1] + 1)
    x = np.interp(full, n, m.c - m.n)  # counter minus reference (s): the counter's time error
    ms = 2 ** np.arange(0, int(np.log2(max(full.size // 4, 1))) + 1)
    dev = oadev(x, 1.0, ms)
    return [(float(t), float(d)) for t, d in zip(ms, dev) if np.isfinite(d)]
