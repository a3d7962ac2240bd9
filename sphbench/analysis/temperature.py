"""The rate against the lab's temperature: the thermal coefficient and the corrected e_i.

A period that follows the temperature as T(theta) = T* (1 + kappa (theta - theta_ref))
puts the passage of cycle i at

    t_i = C_p + T* i + kappa Phi(t_i),   Phi(t) = integral of (theta - theta_ref) dt  (K s),

so the coefficient is one more regressor beside the period in the fit of the passages (the
pieces keep their own intercepts). The rate coefficient is 86400 kappa in s/day per K
(rho = 86400 (T - T0) / T, positive when a warmer lab lengthens the period). theta(t) is the
DS3231's readings (0.25 C steps every 64 s) interpolated linearly to each passage; a
reading the sensor did not give (NaN) is bridged by its neighbours. The fit assumes the
rate has no drift besides the temperature's over the pieces fitted: over a few hours a
linear drift and a rising temperature cannot be told apart, and a trend term would take the
temperature's share. The uncertainty of kappa holds under the noise of the corrected
residual (its stability, noise.weights_variance), not only under white residuals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sphbench.analysis.chronometry import PieceFit
from sphbench.analysis.noise import NoiseModel, Uncertainty, describe, weights_variance
from sphbench.sim.model.quantities import SECONDS_PER_DAY

MIN_READINGS = 3
SENSOR_STEP_C = 0.25  # the DS3231's resolution


@dataclass
class Readings:
    """The temperature readings that fall in the fitted pieces: per piece, the reading
    times (s, in the piece's own time) and values (degrees C), NaNs dropped."""

    times: list[np.ndarray]
    celsius: list[np.ndarray]
    bad: int = 0

    @property
    def all(self) -> np.ndarray:
        return np.concatenate(self.celsius) if self.celsius else np.zeros(0)

    @property
    def count(self) -> int:
        return int(sum(c.size for c in self.celsius))


@dataclass
class ThermalFit:
    """The thermal coefficient and what the correction does (SI; temperatures in C).

    Attributes:
        coefficient: rate coefficient (s/day per K).
        coefficient_u: its uncertainty (s/day per K) and what it rests on.
        reference_c: the temperature the corrected period refers to (the mean over the
            fitted passages, time-weighted).
        period_s: the period at ``reference_c`` from the same fit (s), and period_u its
            uncertainty.
        errors_s_per_day: the corrected time errors e_i per piece (s/day).
        residuals: the corrected residuals per piece (s).
        passage_c: the interpolated temperature at each passage, per piece (C).
        lag_s: how long the springs' temperature leads the sensor's reading (s), fitted
            beside kappa (NaN where the readings span two sensor steps or fewer).
    """

    coefficient: float
    coefficient_u: Uncertainty
    reference_c: float
    period_s: float
    period_u: Uncertainty
    errors_s_per_day: list[np.ndarray]
    residuals: list[np.ndarray]
    passage_c: list[np.ndarray]
    notes: list[str] = field(default_factory=list)
    lag_s: float = float("nan")  # how far the springs lead the sensor (s); NaN: not fitted
    heat: list[np.ndarray] | None = None  # Phi of each piece fitted (K s)
    used: list[int] | None = None  # which of the pieces given were fitted
    lag_term: float = 0.0  # coefficient of (theta - theta_ref) in the passage times (s/K)
    trend: tuple[float, float] | None = None  # temperature-corrected rate trend and its error


def readings_for_pieces(pieces: list[PieceFit], piece_session: list[int | None],
                        ticks: np.ndarray, celsius: np.ndarray, session: np.ndarray | None,
                        frequency_hz: float) -> Readings:
    """The readings of each piece's counter session, in the piece's own time (s)."""
    ticks = np.asarray(ticks, dtype=np.int64)
    celsius = np.asarray(celsius, dtype=np.float64)
    good = np.isfinite(celsius)
    times, values = [], []
    for q, s in zip(pieces, piece_session):
        sel = good.copy()
        if session is not None and s is not None:
            sel &= np.asarray(session) == s
        times.append((ticks[sel] - q.t_origin_tick) / frequency_hz)
        values.append(celsius[sel])
    return Readings(times, values, int(np.count_nonzero(~good)))


def readings_of(run, pieces: list[PieceFit], piece_session: list[int | None]) -> Readings:
    """The readings of a run file's ``/environment`` for ``pieces`` (:func:`readings_for_pieces`
    on the run's own columns): the one place the analysis, the sweep steps and the plots
    take a run's temperatures from."""
    env = run.environment
    return readings_for_pieces(pieces, piece_session, env["ticks"], env["temperature_c"],
                               env.get("session"), run.frequency_hz)


def dequantize(times: np.ndarray, celsius: np.ndarray, step: float = SENSOR_STEP_C,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points (s, C) through which a slowly varying temperature passed, from readings
    quantized to ``step``: where the reading changes between two conversions, the
    temperature crossed the boundary between the two levels (their mean) between them; where
    a level is a turning point (left on the side it was entered from) or begins or ends the
    series, its value at the middle of its dwell. Linear interpolation through these points
    follows a ramp that a staircase would bend: over a quarter of a daily swing of 1 K the
    staircase biases the thermal coefficient by -4 %, these points by about +2 % (the
    simulated bench, 6 h from the swing's mean to its top)."""
    order = np.argsort(times, kind="stable")
    t, v = np.asarray(times, float)[order], np.asarray(celsius, float)[order]
    if t.size < 2:
        return t, v
    change = np.flatnonzero(np.diff(v) != 0)  # a transition between k and k + 1
    # with ``rng``: one temperature path the readings allow, for the uncertainty the steps
    # leave (the crossing anywhere between the two readings, a turning point or an end
    # anywhere in its level's band)
    u = (lambda: rng.uniform()) if rng is not None else (lambda: 0.5)
    pt = [t[k] + u() * (t[k + 1] - t[k]) for k in change]
    pv = [0.5 * (v[k] + v[k + 1]) for k in change]
    # dwells between transitions: (first, last) index of each run of one level
    starts = np.concatenate([[0], change + 1])
    ends = np.concatenate([change, [t.size - 1]])
    for a, b in zip(starts, ends):
        before = np.sign(v[a] - v[a - 1]) if a > 0 else 0.0
        after = np.sign(v[b + 1] - v[b]) if b + 1 < t.size else 0.0
        if a == 0 or b == t.size - 1 or before != after:
            # a turning point at its middle; the first and last level where the series is
            pt.append(t[a] if a == 0 else t[b] if b == t.size - 1 else 0.5 * (t[a] + t[b]))
            pv.append(v[a] + (u() - 0.5) * step)
    o = np.argsort(pt, kind="stable")
    return np.asarray(pt)[o], np.asarray(pv)[o]


def is_quantized(celsius: np.ndarray, step: float = SENSOR_STEP_C) -> bool:
    """True when every reading is a whole number of sensor steps (a DS3231's register)."""
    c = np.asarray(celsius, float)
    return bool(c.size and np.allclose(c / step, np.rint(c / step), atol=1e-6))


def passage_temperatures(q: PieceFit, times: np.ndarray, celsius: np.ndarray,
                         rng: np.random.Generator | None = None) -> np.ndarray:
    """The temperature (C) at each passage of ``q``: quantized readings dequantized (one of
    the paths they allow, with ``rng``), then interpolated linearly, held constant before
    the first and after the last."""
    if is_quantized(celsius) and celsius.size >= 2:
        times, celsius = dequantize(times, celsius, rng=rng)
    order = np.argsort(times, kind="stable")
    return np.interp(q.t, times[order], celsius[order])


def heat_integral(t: np.ndarray, theta: np.ndarray, reference: float) -> np.ndarray:
    """Phi(t_a) = integral from the piece's first passage of (theta - reference) dt (K s),
    by the trapezoid rule over the passages."""
    d = theta - reference
    phi = np.zeros_like(t)
    if t.size > 1:
        phi[1:] = np.cumsum(0.5 * (d[1:] + d[:-1]) * np.diff(t))
    return phi


def fit_thermal(pieces: list[PieceFit], readings: Readings, duration_s: float,
                model_of=None) -> ThermalFit | None:
    """The least-squares fit t = C_p + T* i + kappa Phi over ``pieces`` (see the module's
    docstring); None when the readings cannot determine kappa (fewer than MIN_READINGS, or
    a temperature that never left one sensor step). ``model_of(residuals, pieces, period)``
    gives the noise model for the honest uncertainties (None: white residuals)."""
    use = [(q, tt, cc) for q, tt, cc in zip(pieces, readings.times, readings.celsius)
           if cc.size and q.t.size >= 3]
    if sum(cc.size for _, _, cc in use) < MIN_READINGS:
        return None
    theta = [passage_temperatures(q, tt, cc) for q, tt, cc in use]
    reference = _time_mean([q.t for q, _, _ in use], theta)
    if not np.isfinite(reference):  # no time between passages: the readings' own value
        reference = float(theta[0][0])
    all_theta = np.concatenate(theta)
    if np.ptp(all_theta) < 0.25 - 1e-9:
        return None
    phis = [heat_integral(q.t, th, reference) for (q, _, _), th in zip(use, theta)]
    # centre every column in its piece: that is the piece's own intercept. Columns: the
    # cycle index (the period), the heat integral (kappa) and the temperature itself: a
    # sensor that trails the springs by a lag L reads theta(t - L), and the springs' period
    # then leads the reading by L, kappa L (theta - theta_ref) in the passage times; the
    # third column takes it, so a lag is not mistaken for noise (nor biases kappa)
    cols = [[q.i - q.i.mean() for q, _, _ in use], [p - p.mean() for p in phis],
            [th - th.mean() for th in theta]]
    if (is_quantized(readings.all) or np.ptp(np.concatenate(theta)) <= 0.5 + 1e-9
            or sum(q.t.size for q, _, _ in use) < 64):
        # the DS3231's 0.25 K steps: a dequantized staircase cannot carry a lag (fitted,
        # the lag takes the staircase's errors and biases kappa by a few per cent); an
        # external thermometer's readings can
        cols = cols[:2]
    tc = [q.t - q.t.mean() for q, _, _ in use]
    k = len(cols)
    a, b = normal_equations(cols, tc)
    if not np.isfinite(a).all() or np.linalg.cond(a) > 1e14:
        return None
    inv = np.linalg.inv(a)
    beta = inv @ b
    period, kappa = beta[0], beta[1]
    lag = float(beta[2] / kappa) if k == 3 and kappa != 0 else float("nan")
    residuals = [t - sum(beta[r] * cols[r][j] for r in range(k)) for j, t in enumerate(tc)]
    n = sum(r.size for r in residuals)
    dof = n - k - len(use)
    ssr = sum(float(r @ r) for r in residuals)
    s2 = ssr / dof if dof > 0 else float("nan")
    se_kappa = float(np.sqrt(s2 * inv[1, 1]))
    se_period = float(np.sqrt(s2 * inv[0, 0]))
    scale = SECONDS_PER_DAY / duration_s if duration_s > 0 else float("nan")
    errors = [r * scale for r in residuals]
    noise = model_of(residuals, [q for q, _, _ in use], period) if model_of else None

    def weights(row: int) -> list[np.ndarray]:
        return [sum(inv[row, r] * cols[r][j] for r in range(k)) for j in range(len(use))]

    k_u = _uncertainty(noise, weights(1), [q.i for q, _, _ in use], "trend", se_kappa,
                       SECONDS_PER_DAY, "thermal-coefficient uncertainty")
    p_u = _uncertainty(noise, weights(0), [q.i for q, _, _ in use], "slope", se_period, 1.0,
                       "corrected-T* uncertainty")
    if is_quantized(readings.all):
        # the sensor's 0.25 K steps leave the temperature between them unknown: kappa
        # refitted over temperature paths the readings allow, its spread carried as one
        # more part of the uncertainty
        spread = _steps_spread(use, cols[0], tc, reference)
        k_u = _with_part(k_u, "temperature steps", (spread * SECONDS_PER_DAY) ** 2)
    return ThermalFit(float(kappa * SECONDS_PER_DAY), k_u, reference, float(period), p_u,
                      errors, residuals, theta, lag_s=lag, heat=phis,
                      used=[j for j, (q, tt, cc) in enumerate(zip(pieces, readings.times,
                                                                  readings.celsius))
                            if cc.size and q.t.size >= 3],
                      lag_term=float(beta[2]) if k == 3 else 0.0)


STEP_PATHS = 24  # temperature paths the steps' part of kappa's uncertainty is taken over


def normal_equations(cols: list[list[np.ndarray]], tc: list[np.ndarray]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(X'X, X't) of the columns ``cols[r][piece]`` against the times ``tc[piece]``, all
    centred in their pieces (the pieces' own intercepts)."""
    k = len(cols)
    a = np.array([[sum(float(x @ y) for x, y in zip(cols[r], cols[c])) for c in range(k)]
                  for r in range(k)])
    b = np.array([sum(float(x @ t) for x, t in zip(cols[r], tc)) for r in range(k)])
    return a, b


def _steps_spread(use, icols, tc, reference: float) -> float:
    """Standard deviation of kappa (1/K) refitted (period and kappa, as fit_thermal) over
    STEP_PATHS temperature paths that the quantized readings allow."""
    rng = np.random.default_rng(0x7E3)
    out = []
    for _ in range(STEP_PATHS):
        th = [passage_temperatures(q, tt, cc, rng) for q, tt, cc in use]
        ph = [heat_integral(q.t, x, reference) for (q, _, _), x in zip(use, th)]
        a, b = normal_equations([icols, [p - p.mean() for p in ph]], tc)
        try:
            out.append(float(np.linalg.solve(a, b)[1]))
        except np.linalg.LinAlgError:
            continue
    return float(np.std(out, ddof=1)) if len(out) > 2 else 0.0


def _with_part(u: Uncertainty, name: str, var: float) -> Uncertainty:
    parts = {**u.parts, name: var}
    total = float(np.sqrt(u.stderr**2 + var))
    share = 100 * var / total**2 if total > 0 else 0.0
    return Uncertainty(total, u.white_stderr, parts,
                       f"{u.basis}; and the sensor's 0.25 C steps ({share:.0f} %: the "
                       "coefficient refitted over the temperature paths the readings allow)")


def _uncertainty(noise: NoiseModel | None, weights: list[np.ndarray], cycles: list[np.ndarray],
                 kind: str, white: float, factor: float, what: str) -> Uncertainty:
    if noise is None:
        return Uncertainty(white * factor, white * factor, {},
                           f"{what}: white residuals assumed (too few passages for a noise "
                           "model)")
    parts = {k: v * factor * factor for k, v in weights_variance(noise, weights, cycles,
                                                                   kind).items()}
    u = Uncertainty(float(np.sqrt(sum(parts.values()))), white * factor, parts, "")
    u.basis = describe(u, what) + " (the run's one noise model)"
    return u


def _time_mean(times: list[np.ndarray], values: list[np.ndarray]) -> float:
    """Mean of ``values`` over the passages at ``times`` (s), each weighted by the time
    around it (half the gaps to its neighbours); NaN when no time passes."""
    num = den = 0.0
    for t, v in zip(times, values):
        w = np.diff(t, prepend=t[0]) + np.diff(t, append=t[-1])
        num += float((w * v).sum())
        den += float(w.sum())
    return num / den if den > 0 else float("nan")


def mean_temperature(pieces: list[PieceFit], readings: Readings) -> float:
    """Time-weighted mean temperature (C) over the passages of ``pieces``, with the
    readings of ``readings`` (one entry per piece); NaN without readings."""
    use = [(q, tt, cc) for q, tt, cc in zip(pieces, readings.times, readings.celsius)
           if cc.size and q.t.size >= 2]
    return _time_mean([q.t for q, _, _ in use],
                      [passage_temperatures(q, tt, cc) for q, tt, cc in use])


def windowed_rates(pieces: list[PieceFit], passage_c: list[np.ndarray], period: float,
                   window_s: float = 600.0) -> tuple[np.ndarray, np.ndarray]:
    """(mean temperature C, rate s/day) in windows of ``window_s`` of each piece: the local
    period of each window's passages against ``period``, for the rate-against-temperature
    plot."""
    temps, rates = [], []
    for q, th in zip(pieces, passage_c):
        if q.t.size < 8:
            continue
        edges = np.arange(q.t[0], q.t[-1] + window_s, window_s)
        k = np.searchsorted(q.t, edges)
        for lo, hi in zip(k[:-1], k[1:]):
            if hi - lo < 8:
                continue
            i, t = q.i[lo:hi], q.t[lo:hi]
            slope = np.polyfit(i - i.mean(), t - t.mean(), 1)[0]
            temps.append(float(th[lo:hi].mean()))
            rates.append(float(SECONDS_PER_DAY * (slope - period) / slope))
    return np.array(temps), np.array(rates)


def corrected_trend(pieces: list[PieceFit], period: float, thermal: ThermalFit,
                    trend: float, trend_stderr: float) -> tuple[float, float] | None:
    """The rate trend (s/day per day) of the passage times with the temperature's part
    taken out, t - kappa Phi - lag term, and its uncertainty: the uncorrected one and the
    coefficient's own error carried through (the trend the heat integral alone would show,
    times the coefficient's standard error; the two are added in quadrature, their small
    correlation neglected). None where the thermal fit did not use every piece."""
    from sphbench.analysis.chronometry import _sums, _trend_scale, rate_trend

    if thermal.used is None or len(thermal.used) != len(pieces):
        return None
    kappa = thermal.coefficient / SECONDS_PER_DAY
    ref = thermal.reference_c

    def trend_of(series: list[np.ndarray]) -> float:
        qs = [PieceFit(y, q.i, q.t_origin_tick) for y, q in zip(series, pieces)]
        return rate_trend(qs, period, _sums(qs, _trend_scale(qs)))[0]

    t_heat = trend_of(thermal.heat)
    t_lag = trend_of([c - ref for c in thermal.passage_c])
    value = trend - kappa * t_heat - thermal.lag_term * t_lag
    se_kappa = thermal.coefficient_u.stderr / SECONDS_PER_DAY
    return float(value), float(np.hypot(trend_stderr, t_heat * se_kappa))
