"""The rate against the lab's temperature: the thermal coefficient and the corrected e_i.

A period that follows the temperature as T(theta) = T* (1 + kappa (theta - theta_ref))
puts the passage of cycle i at

    t_i = C_p + T* i + kappa Phi(t_i),   Phi(t) = integral of (theta - theta_ref) dt  (K s),

so the coefficient is one more regressor beside the period in the fit of the passages (the
pieces keep their own intercepts). The rate coefficient is 86400 kappa in s/day per K
(rho = 86400 (T - T0) / T, positive when a warmer lab lengthens the period). theta(t) is,
for the DS3231's register (0.25 C steps every 64 s), the smooth curve behind its readings
(thermometer.py), each reading taken as the chip's conversion half an interval earlier;
for other readings (an external thermometer) their linear interpolation. A reading the
sensor did not give (NaN) is bridged by its neighbours. The fit assumes the
rate has no drift besides the temperature's over the pieces fitted: over a few hours a
linear drift and a rising temperature cannot be told apart, and a trend term would take the
temperature's share. The uncertainty of kappa holds under the noise of the corrected
residual (its stability, noise.weights_variance), not only under white residuals.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sphbench.analysis.chronometry import PieceFit
from sphbench.analysis.estimates import Uncertainty, describe, weights_variance
from sphbench.analysis.noise import NoiseModel
from sphbench.ground.quantities import SECONDS_PER_DAY, daily_rate

if TYPE_CHECKING:  # scipy.interpolate costs half a second to import: only for a register
    from sphbench.analysis.thermometer import TemperatureCurve

MIN_READINGS = 3
SENSOR_STEP_C = 0.25  # the DS3231's resolution
# the register holds the chip's last conversion, made every 64 s on its own schedule: a
# reading is 0-64 s old, 32 s on average (the firmware's reading and the chip's conversions
# keep one phase in a session, both from the same crystal, but an unknown one)
CONVERSION_AGE_S = 32.0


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
            beside kappa, or given (``sensor_lag_s``); NaN where neither (a DS3231's
            register, or readings spanning two sensor steps or fewer).
        lag_bias_per_s: where the lag is not fitted, the relative change of kappa per
            second of sensor lag the fit does not take (1/s): an unknown lag L biases kappa
            by L lag_bias_per_s.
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
    # relative change of kappa per second of a lag of the sensor behind the springs that the
    # fit does not take (1/s; NaN where the lag is fitted)
    lag_bias_per_s: float = float("nan")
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


def is_quantized(celsius: np.ndarray, step: float = SENSOR_STEP_C) -> bool:
    """True when every reading is a whole number of sensor steps (a DS3231's register)."""
    c = np.asarray(celsius, float)
    return bool(c.size and np.allclose(c / step, np.rint(c / step), atol=1e-6))


def register_curve(times: np.ndarray, celsius: np.ndarray) -> TemperatureCurve | None:
    """The smooth temperature behind a DS3231's quantized readings (thermometer.py); None
    for readings that are not the register's, or too few of them."""
    if not is_quantized(celsius):
        return None
    from sphbench.analysis.thermometer import fit_register

    return fit_register(np.asarray(times, float) - CONVERSION_AGE_S, celsius, SENSOR_STEP_C)


EVAL_STEP_S = 8.0  # the curve is evaluated this often and interpolated between


def _evaluation_grid(t: np.ndarray) -> np.ndarray:
    """Times (s) every EVAL_STEP_S or so across the passages ``t``, both ends included."""
    return np.linspace(t[0], t[-1], max(2, int((t[-1] - t[0]) / EVAL_STEP_S) + 1))


def passage_temperatures(q: PieceFit, times: np.ndarray, celsius: np.ndarray,
                         curve: TemperatureCurve | None = None) -> np.ndarray:
    """The temperature (C) at each passage of ``q``: the register's ``curve`` where there
    is one (register_curve: given, or fitted here), else the readings interpolated
    linearly; held constant before the first reading and after the last."""
    if curve is None:
        curve = register_curve(times, celsius)
    if curve is not None:
        if q.t.size < 2:
            return curve(q.t)
        grid = _evaluation_grid(q.t)
        return np.interp(q.t, grid, curve(grid))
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
                model_of=None, sensor_lag_s: float | None = None) -> ThermalFit | None:
    """The least-squares fit t = C_p + T* i + kappa Phi over ``pieces`` (see the module's
    docstring); None when the readings cannot determine kappa (fewer than MIN_READINGS, or
    a temperature that never left one sensor step). ``model_of(residuals, pieces, period)``
    gives the noise model for the honest uncertainties (None: white residuals).
    ``sensor_lag_s`` (s), a lag of the sensor behind the springs measured apart: the heat
    integral is then the springs', Phi + L (theta - theta_ref), and no lag is fitted."""
    use = [(q, tt, cc) for q, tt, cc in zip(pieces, readings.times, readings.celsius)
           if cc.size and q.t.size >= 3]
    if sum(cc.size for _, _, cc in use) < MIN_READINGS:
        return None
    curves = [register_curve(tt, cc) for _, tt, cc in use]
    theta = [passage_temperatures(q, tt, cc, cv) for (q, tt, cc), cv in zip(use, curves)]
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
    theta_c = cols[2]
    if sensor_lag_s is not None:
        # the springs' temperature leads the reading by the lag given: theta(t + L), whose
        # integral is Phi + L theta (centred in the piece, as every column)
        cols[1] = [p + sensor_lag_s * th for p, th in zip(cols[1], theta_c)]
        cols = cols[:2]
    elif (is_quantized(readings.all) or np.ptp(np.concatenate(theta)) <= 0.5 + 1e-9
            or sum(q.t.size for q, _, _ in use) < 64):
        # the DS3231's 0.25 K steps: the curve behind the register cannot carry a lag
        # (fitted over the 6 h rise of a daily swing, 24 seeds: kappa's mean -3.33 % and
        # its uncertainty elevenfold); an external thermometer's readings can. What an
        # unfitted lag would do is said instead (lag_bias_per_s, below)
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
    # where no lag is fitted, what one would do to kappa: a lag L the fit does not take
    # adds kappa L (theta - theta_ref) to the passage times, and so L g to kappa / kappa,
    # g the fit's coefficient of the temperature column on the heat integral's (1/s).
    # Over a whole daily swing the two are orthogonal (g near 0); over its rise they are not
    lag_bias = float("nan")
    if k == 2:
        g = inv @ np.array([sum(float(x @ y) for x, y in zip(cols[r], theta_c))
                            for r in range(k)])
        lag_bias = float(g[1])
    if sensor_lag_s is not None:
        lag = float(sensor_lag_s)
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

    # kappa's own noise model: the corrected residual's, less what the register curve's
    # error leaves in it (that is the "temperature steps" part below). The run's model,
    # fitted to the uncorrected residual, takes the temperature's own pull on the rate
    # for a random walk: with the sensor's exact temperature it quoted kappa 8 times its
    # scatter (0.80 % against 0.10 %, 6 h runs of the simulated bench)
    k_noise = (_residual_noise(use, curves, residuals, phis, kappa, period)
               if noise is not None else None) or noise
    k_u = _uncertainty(k_noise, weights(1), [q.i for q, _, _ in use], "trend", se_kappa,
                       SECONDS_PER_DAY, "thermal-coefficient uncertainty",
                       "the corrected residual's noise model" if k_noise is not noise
                       else "the run's one noise model")
    p_u = _uncertainty(noise, weights(0), [q.i for q, _, _ in use], "slope", se_period, 1.0,
                       "corrected-T* uncertainty")
    if any(cv is not None for cv in curves):
        # the sensor's 0.25 K steps leave the temperature between them known only as well
        # as the register's curve: its posterior carried into kappa, one more part
        var = _curve_variance([q for q, _, _ in use], curves, weights(1), kappa)
        k_u = _with_part(k_u, "temperature steps", var * SECONDS_PER_DAY**2)
    return ThermalFit(float(kappa * SECONDS_PER_DAY), k_u, reference, float(period), p_u,
                      errors, residuals, theta, lag_s=lag, heat=phis,
                      used=[j for j, (q, tt, cc) in enumerate(zip(pieces, readings.times,
                                                                  readings.celsius))
                            if cc.size and q.t.size >= 3],
                      lag_term=(float(beta[2]) if k == 3 else float(kappa * sensor_lag_s)
                                if sensor_lag_s is not None else 0.0),
                      lag_bias_per_s=lag_bias)


def normal_equations(cols: list[list[np.ndarray]], tc: list[np.ndarray]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(X'X, X't) of the columns ``cols[r][piece]`` against the times ``tc[piece]``, all
    centred in their pieces (the pieces' own intercepts)."""
    k = len(cols)
    a = np.array([[sum(float(x @ y) for x, y in zip(cols[r], cols[c])) for c in range(k)]
                  for r in range(k)])
    b = np.array([sum(float(x @ t) for x, t in zip(cols[r], tc)) for r in range(k)])
    return a, b


def _curve_variance(pieces: list[PieceFit], curves: list[TemperatureCurve | None],
                    weights: list[np.ndarray], kappa: float) -> float:
    """Variance of kappa (1/K^2) from the register curves' posterior. kappa = sum w_a t_a
    with the heat integral a regressor, so a change d theta of the curve moves it by
    -kappa sum_a w_a dPhi_a = -kappa integral d theta(t) W(t) dt, W(t) the weights of the
    passages after t: the functional G = integral B(t) W(t) dt of the spline's
    coefficients, whose posterior variance G' Sigma G is the part (each piece its own
    curve). The shift of theta_ref it implies moves Phi by a term linear in t, which the
    period's column takes."""
    var = 0.0
    for q, cv, w in zip(pieces, curves, weights):
        if cv is None or q.t.size < 2:
            continue
        tail = np.cumsum(w[::-1])[::-1]  # W at each passage: the weights from it on
        grid = _evaluation_grid(q.t)
        wg = np.interp(grid, q.t, tail)
        dt = np.gradient(grid)
        dt[[0, -1]] *= 0.5
        g = cv.basis(grid).T @ (wg * dt)
        var += kappa * kappa * cv.variance_of(np.asarray(g).ravel())
    return float(var)


LEAK_DRAWS = 12  # draws of the curve's error for what it leaves in the residual


def _residual_noise(use, curves: list[TemperatureCurve | None], residuals: list[np.ndarray],
                    phis: list[np.ndarray], kappa: float, period: float) -> NoiseModel | None:
    """The noise model of the corrected residual of the longest piece, its Hadamard
    variances less the expected variances of what the register curve's own error leaves
    in the residual (-kappa dPhi with the fit's columns taken out, over LEAK_DRAWS draws of
    the curve's posterior); a variance the curve's error explains is kept at a tenth of
    its deviation. None for a piece too short for a stability analysis."""
    from dataclasses import replace

    from sphbench.analysis.noise_choice import noise_model
    from sphbench.analysis.stability import ohdev, regular_phase, stability

    j = max(range(len(use)), key=lambda k: use[k][0].t.size)
    q = use[j][0]
    if q.t.size < 16:
        return None
    x, _ = regular_phase(residuals[j], q.i)
    st = stability(x, period)
    cv = curves[j]
    if cv is None:
        return noise_model(st)
    from scipy.linalg import solve_banded

    grid = _evaluation_grid(q.t)
    basis = cv.basis(grid)
    cols = np.column_stack([np.ones_like(q.t), q.i - q.i.mean(), phis[j] - phis[j].mean()])
    rng = np.random.default_rng(0x7E3)
    leak = np.zeros(st.m.size)
    for _ in range(LEAK_DRAWS):
        dc = solve_banded((0, cv.factor.shape[0] - 1), cv.factor,
                          rng.standard_normal(cv.coef.size))
        dphi = heat_integral(q.t, np.interp(q.t, grid, basis @ dc), 0.0)
        r = -kappa * (dphi - cols @ np.linalg.lstsq(cols, dphi, rcond=None)[0])
        xr, _ = regular_phase(r, q.i)
        leak += np.nan_to_num(ohdev(xr, period, st.m)) ** 2 / LEAK_DRAWS
    hd = st.hdev.value
    less = np.sqrt(np.maximum(hd * hd - leak, (0.1 * hd) ** 2))
    return noise_model(replace(st, hdev=replace(st.hdev, value=less)))


def _with_part(u: Uncertainty, name: str, var: float) -> Uncertainty:
    parts = {**u.parts, name: var}
    total = float(np.sqrt(u.stderr**2 + var))
    share = 100 * var / total**2 if total > 0 else 0.0
    return Uncertainty(total, u.white_stderr, parts,
                       f"{u.basis}; and the sensor's 0.25 C steps ({share:.0f} %: the "
                       "curve behind the register, its posterior carried through)")


def _uncertainty(noise: NoiseModel | None, weights: list[np.ndarray], cycles: list[np.ndarray],
                 kind: str, white: float, factor: float, what: str,
                 model_name: str = "the run's one noise model") -> Uncertainty:
    if noise is None:
        return Uncertainty(white * factor, white * factor, {},
                           f"{what}: white residuals assumed (too few passages for a noise "
                           "model)")
    parts = {k: v * factor * factor for k, v in weights_variance(noise, weights, cycles,
                                                                   kind).items()}
    u = Uncertainty(float(np.sqrt(sum(parts.values()))), white * factor, parts, "")
    u.basis = describe(u, what) + f" ({model_name})"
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
            rates.append(float(daily_rate(slope, period)))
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
