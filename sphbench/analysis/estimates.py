"""The uncertainty of an estimate linear in the passage times (T*, the rate trend) under a
power-law noise model: the variance of sum w x per noise component (``linear_estimate_variance``),
the ``Uncertainty`` that carries it with its basis, and the floors beneath it (the white-residual
figure, the counter tick's, Student's factor for a handful of passages), the PPS time base's part
and the undithered rounding's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import Chronometry, PieceFit, period_weight_coefficients
from sphbench.analysis.noise import NoiseModel
from sphbench.analysis.stability import ONE_SIGMA


@dataclass
class Uncertainty:
    """A standard uncertainty and what it rests on: the variance from each noise component
    (same units squared), the white-residual figure, and a sentence for the reader."""

    stderr: float
    white_stderr: float
    parts: dict[str, float]
    basis: str

    @property
    def dominant(self) -> str:
        return max(self.parts, key=self.parts.get) if any(self.parts.values()) else "white PM"


def linear_estimate_variance(model: NoiseModel, weights: list[tuple], cycles: list[np.ndarray],
                             kind: str) -> dict[str, float]:
    """Variance of sum_p sum_a w_a x_a (x the phase, s) under the model, per component, for
    weights that sum to zero in every piece (each piece has its own intercept). The weights
    of piece p are the polynomial w = c0 u + c1 u^2 + c2, u = (i - mean) / scale, given as
    ``weights[p] = (mean, scale, c0, c1, c2)`` over its cycle indices ``cycles[p]``.

    white PM: sigma_x^2 sum w^2 (exact). White FM: q (-1/2 sum sum w_a w_b |i_a - i_b|),
    exact for a random walk and independent between pieces. For flicker and random-walk FM,
    generalised covariances K(k) = c k^2 ln k and c |k|^3 (c from the Allan levels: each
    gives sigma_y^2 through sigma_y^2 = (2 K(2m) - 8 K(m)) / (2 m^2 tau0^2)), valid for
    weights that also cancel a linear term (``kind="trend"``), summed over binned weights.
    For the period (``kind="slope"``) a run's mean frequency has no limit under those
    noises: their part is the component's Allan variance at the run's span,
    T^2 sigma_y^2(span)."""
    from sphbench.analysis._noise import polynomial_weight_forms

    forms = []
    for (mean, scale, c0, c1, c2), i in zip(weights, cycles):
        bins = max(int(min(i.size, 1500)), 1)
        forms.append(polynomial_weight_forms(i, mean, scale, c0, c1, c2, bins))
    return _variance_from_forms(model, forms, cycles, kind)


def weights_variance(model: NoiseModel, weights: list[np.ndarray], cycles: list[np.ndarray],
                     kind: str) -> dict[str, float]:
    """linear_estimate_variance for explicit weights: ``weights[p]`` (one per passage of
    piece p, over its cycle indices ``cycles[p]``), for an estimate sum_p sum_a w_a t_a
    whose weights sum to zero in every piece and cancel a linear term (``kind="trend"``,
    e.g. the coefficient of a regressor fitted beside the period) or not (``"slope"``)."""
    from sphbench.analysis._noise import weight_forms

    forms = [weight_forms(i, np.ascontiguousarray(w, dtype=np.float64),
                          max(int(min(i.size, 1500)), 1))
             for w, i in zip(weights, cycles)]
    return _variance_from_forms(model, forms, cycles, kind)


def _variance_from_forms(model: NoiseModel, forms: list[tuple], cycles: list[np.ndarray],
                         kind: str) -> dict[str, float]:
    tau0 = model.tau0
    s2x = model.wpm * tau0 * tau0 / 3.0
    q = model.wfm * tau0 * tau0
    c_f = model.ffm * tau0 * tau0 / (4.0 * np.log(2.0))
    c_r = model.rwfm * tau0 * tau0 / 4.0
    c_f *= model.level_factor("ffm", kind)
    c_r *= model.level_factor("rwfm", kind)
    parts = {"white PM": 0.0, "white FM": 0.0, "flicker FM": 0.0, "random-walk FM": 0.0}
    from sphbench.analysis._noise import lag_forms

    for s2, absf, wb, centre in forms:
        parts["white PM"] += s2x * s2
        parts["white FM"] += q * absf
        if kind == "trend" and (c_f > 0 or c_r > 0):
            # wb K wb for K = lag^2 ln lag (flicker) and lag^3 (random walk)
            flicker, walk = lag_forms(np.ascontiguousarray(centre, dtype=np.float64),
                                      np.ascontiguousarray(wb, dtype=np.float64))
            parts["flicker FM"] += c_f * flicker
            parts["random-walk FM"] += c_r * walk
    if kind == "slope":
        span = float(sum(i[-1] - i[0] for i in cycles)) + 1.0
        parts["flicker FM"] = tau0 * tau0 * model.ffm * model.level_factor("ffm", kind)
        parts["random-walk FM"] = (tau0 * tau0 * model.rwfm * span
                                   * model.level_factor("rwfm", kind))
    return {k: max(v, 0.0) for k, v in parts.items()}


def describe(u: Uncertainty, what: str) -> str:
    total = sum(u.parts.values())
    shares = ", ".join(f"{k} {100 * v / total:.0f} %" for k, v in u.parts.items()
                       if total > 0 and v / total >= 0.005)
    return (f"{what}: from a power-law noise model fitted to the Hadamard variance "
            f"({shares or 'no noise resolved'}); {u.dominant} dominates")


def period_uncertainty(pieces: list[PieceFit], white_stderr: float, model: NoiseModel,
                       sxx: float | None = None) -> Uncertainty:
    """Standard uncertainty (s) of the shared period fitted to ``pieces`` under ``model``."""
    w = period_weight_coefficients(pieces, sxx)
    parts = linear_estimate_variance(model, w, [p.i for p in pieces], "slope")
    u = Uncertainty(float(np.sqrt(sum(parts.values()))), white_stderr, parts, "")
    u.basis = describe(u, "T* uncertainty")
    return u


def trend_uncertainty(ch: Chronometry, model: NoiseModel) -> Uncertainty:
    """Standard uncertainty of the rate trend (s/day per day) under ``model``."""
    if ch.trend_row is None:
        return Uncertainty(float("nan"), ch.rate_trend_stderr, {}, "no rate trend")
    v = ch.trend_weight_coefficients()
    parts = linear_estimate_variance(model, v, [p.i for p in ch.pieces], "trend")
    f2 = ch.trend_factor() ** 2
    parts = {k: x * f2 for k, x in parts.items()}
    u = Uncertainty(float(np.sqrt(sum(parts.values()))), ch.rate_trend_stderr, parts, "")
    u.basis = describe(u, "rate-trend uncertainty")
    return u


def floored(u: Uncertainty, floor: float, what: str) -> Uncertainty:
    """``u`` never below its white-residual figure nor the tick's ``floor``; the basis says
    which one holds when one does."""
    low = max(u.white_stderr, floor)
    if not np.isfinite(u.stderr) or u.stderr >= low:
        return u
    which = ("the white-residual figure" if u.white_stderr >= floor
             else "the counter tick's floor")
    return Uncertainty(low, u.white_stderr, u.parts,
                       f"{what}: {which}, larger than the noise model gives ({u.basis})")


SMALL_SAMPLE_BEYOND_3 = 0.02  # with 1 or 2 dof: the share of errors beyond 3 uncertainties


def small_sample(white_stderr: float, dof: int, floor: float, what: str) -> Uncertainty:
    """The uncertainty of an estimate from too few passages for a noise model: the
    white-residual figure times Student's factor for ``dof`` degrees of freedom (the
    scatter itself is estimated from a handful of residuals); the tick's ``floor`` times
    the same factor where the residuals are smaller than the rounding's own."""
    from scipy.special import stdtrit

    if dof < 1:
        return Uncertainty(float("nan"), white_stderr, {}, f"{what}: no degree of freedom")
    # sqrt(dof / (dof - 2)) makes a Student-t error of unit standard deviation; with one
    # or two degrees of freedom its t has no variance, and the factor is a third of the
    # 98 % point (10.6 and 2.32): three uncertainties cover 98 % of the errors, as they
    # cover 98.6 % with three degrees of freedom (the 84.13 % point, 1.84 and 1.32,
    # left 11 % and 6 % of the errors beyond three)
    k = (float(np.sqrt(dof / (dof - 2))) if dof > 2
         else float(stdtrit(dof, 1.0 - SMALL_SAMPLE_BEYOND_3 / 2)) / 3.0)
    if not np.isfinite(white_stderr):
        return Uncertainty(float("nan"), white_stderr, {}, f"{what}: no white figure")
    if white_stderr < floor:
        # the rounding makes a small residual vanish (three collinear passages have none,
        # a quarter of the time under 20 us of noise): the scatter is then about the
        # rounding's or less, known from as few residuals: the tick's floor times the
        # 84.13 % point of Student's t (1.84 for one degree of freedom). Unscaled, 5 % of
        # 3-passage errors fell beyond three; with the 98 % factor, the floor over-quotes
        # every run under a tick of noise five- to tenfold
        if dof <= 2:
            k = float(stdtrit(dof, 0.5 + ONE_SIGMA / 2))
        s = floor * k
        return Uncertainty(s, white_stderr, {"white PM": s * s},
                           f"{what}: the counter tick's floor times Student's factor {k:.2f} "
                           f"({dof} degree(s) of freedom, too few passages for a noise "
                           "model)")
    s = white_stderr * k
    return Uncertainty(s, white_stderr, {"white PM": s * s},
                       f"{what}: white residuals with {dof} degree(s) of freedom, times "
                       f"Student's factor {k:.2f} (too few passages for a noise model)")


def with_reference(u: Uncertainty, reference_se: float) -> Uncertainty:
    """``u`` with the time base's own standard error (s, Timebase.reference_stderr) added
    as the part "reference": the PPS map's rounding averaged at its knots, and the RTC
    bridging its gaps."""
    if not reference_se > 0:
        return u
    parts = dict(u.parts)
    parts["reference"] = reference_se**2
    out = Uncertainty(float(np.hypot(u.stderr, reference_se)), u.white_stderr, parts,
                      u.basis + "; with the PPS time base's own uncertainty")
    return out


def with_rounding(u: Uncertainty, rounding_var: float, what: str) -> Uncertainty:
    """``u`` with its white PM part replaced by the undithered rounding's own variance
    (quantisation_variance, noise included): where the tick is the white noise, neither
    the white-residual figure (which takes the sawtooth for noise) nor the tick's floor
    describes the estimate."""
    parts = dict(u.parts)
    parts["white PM"] = rounding_var
    out = Uncertainty(float(np.sqrt(sum(parts.values()))), u.white_stderr, parts, "")
    out.basis = (describe(out, what) + "; the counter's rounding is not dithered by the "
                 "timing noise (rms below half a tick), so its effect is computed from the "
                 "period over the unknown phase, not taken as white noise")
    return out


def tick_floor(ch, tick: float, kind: str = "period") -> float:
    """The tick's floor of T* (``kind`` "period") or of the rate trend ("trend") of the fit
    ``ch`` (a Chronometry): the estimate's standard error with residuals of the rounding's
    own rms, tick / sqrt(12) (s, or s/day per day)."""
    q = tick / np.sqrt(12.0)
    if kind == "trend":
        if ch.trend_row is None:
            return 0.0
        return float(q * np.sqrt(max(ch.trend_row[1], 0.0)) * ch.trend_factor())
    return float(q / np.sqrt(ch.sxx)) if ch.sxx > 0 else 0.0
