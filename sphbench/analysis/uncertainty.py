"""Uncertainties of the period T* and the rate trend that hold under the run's own noise.

The least-squares fits of chronometry.py stay as they are (their white-residual standard
errors are reported beside); what changes is the variance quoted for them. Both estimates
are linear in the passage times, T* = sum w_a t_a and a = sum v_a t_a, so their variance
under any noise model is a quadratic form in the weights (noise.linear_estimate_variance).
The model is fitted to the overlapping Hadamard variance of the run's residual (a linear
frequency drift is the rate trend, not noise), with only the noise types that the
identification finds at some averaging time (a white FM that B1 alone names at one tau
of few points is chance, not found: white_fm_named): a component nobody identified is
not allowed to inflate (or deflate) the figure.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sphbench.analysis.chronometry import Chronometry, PieceFit, period_weight_coefficients
from sphbench.analysis.noise import (
    _SHAPES,
    LAG1_MIN_POINTS,
    MAX_LEVEL_FACTOR,
    NoiseModel,
    Uncertainty,
    describe,
    fit_noise_model,
    linear_estimate_variance,
    simulate_phase,
    weights_variance,
)
from sphbench.analysis.stability import ONE_SIGMA, Stability, ohdev

# the noise types that an identified alpha admits. The model has no flicker PM: an alpha
# of 1 is read where white PM gives way to white FM (the slope between them), and admits
# both, so that the fit says how much of each (admitted as white PM alone, white FM under
# 20 us of white PM was left out of runs of 300-5000 passages: T* std z 5-14, a quarter
# of them beyond 3, the white FM's part of T* 30 times the white PM's)
_COMPONENT_ALPHA = {"wpm": (2, 1), "wfm": (1, 0), "ffm": (-1,), "rwfm": (-2,)}


def noise_model(st: Stability) -> NoiseModel:
    """Levels of the noise types identified at some tau, fitted to the Hadamard variance
    (blind to the linear frequency drift that the rate trend measures). A type nobody
    identified stays out: the data cannot exclude a flicker FM a few per cent below the
    white noise at the longest tau, yet such a level would multiply T*'s uncertainty, so
    the model assumes what the data show (and the basis names the types it holds)."""
    hd = st.hdev.value
    ok = np.isfinite(st.alpha) & np.isfinite(hd)
    seen = {int(a) for a in st.alpha[ok]}
    # white PM always: the counter's rounding is one, named or not
    allowed = {"wpm"} | {k for k, alphas in _COMPONENT_ALPHA.items() if seen & set(alphas)}
    if "wfm" in allowed and not white_fm_named(st):
        allowed.discard("wfm")
    if allowed & {"ffm", "rwfm"}:
        # a flicker and a random-walk FM both bend the variances away from white FM, and
        # where the two cross the identification reads the slope between them: where either
        # is named both are admitted and the fit says how much of each (a random walk
        # taken for flicker alone extrapolates flat to the run's span and under-quotes T*:
        # strong random-walk FM, std z 1.38 -> 1.20; weak flicker FM 1.22 -> 1.04)
        allowed |= {"ffm", "rwfm"}
    full, st = st, model_view(st)
    hd = st.hdev.value
    model = fit_noise_model(st.m, hd, st.n, st.tau0, allowed=allowed, edf=st.hdev.edf)
    # a noise the identification missed (it names the dominant type only, and at the long
    # taus from a few points) is added when the variances carry it: when the model with it
    # fits the measured Hadamard variances significantly better, each tau weighted by its
    # degrees of freedom
    for k in ("ffm", "rwfm"):
        if k in allowed:
            continue
        trial = fit_noise_model(st.m, hd, st.n, st.tau0, allowed=allowed | {k},
                                edf=st.hdev.edf)
        if misfit(model, st) - misfit(trial, st) > ADD_NOISE_CHI2:
            model, allowed = trial, allowed | {k}
    model = pm_bounded(model, full, st, allowed)
    model = capped(model, st)
    model.edf = level_edf(model, st)
    model.factors = calibrated_factors(model, st, allowed)
    return model


def white_fm_named(st: Stability) -> bool:
    """Whether the identification names white FM: alpha 0 at a tau of the lag-1 method
    (LAG1_MIN_POINTS or more points) or at two taus of the B1 ratio (fewer points), or the
    alpha of 1 that R(n) reads where white PM gives way to it, at any tau. B1's 0 at one
    tau alone is chance: on 20,000 passages of white PM alone B1 read it at one of the
    three longest taus (5 to 20 points) alone in 14 runs of 40 (never a 1), and the level
    the fit then gave it, within the variances' scatter, was 30 to 80 times the white PM
    in T*'s error (T* std z 0.65 over 200 runs; 0.76 without it). A white FM that is most
    of T*'s error in a short run (1160 passages, where it is most of no tau) was named by
    the lag-1 method or at two B1 taus in 184 runs of 200, by a lone 1 in 8 (left out, two
    gave z = -12 and 2.3: std z 0.95 -> 1.28), by a lone 0 in 8, where a flicker FM named
    beside it carried the bend (z moved by less than 0.5). Flicker and random-walk FM keep
    their one-tau admission: a missed walk under-quotes (weak random-walk FM, std z 2.56 ->
    3.14 over 60 runs under the two-tau rule), a chance white FM over-quotes."""
    hit = np.isfinite(st.alpha) & np.isin(st.alpha, _COMPONENT_ALPHA["wfm"])
    few = st.n // np.maximum(st.m, 1) < LAG1_MIN_POINTS
    if few.all():
        # a run too short for the lag-1 method at any tau (fewer than 30 passages) has B1
        # taus only, three or four: one of them is all it has
        return bool(hit.any())
    # an alpha of 1 rests on R(n), MVAR / AVAR, whose averages over m hold far more degrees
    # of freedom than B1's few m-averages: one such tau admits
    return bool(np.any(hit & (~few | (st.alpha == 1))) or np.count_nonzero(hit & few) >= 2)


CALIBRATION_DRAWS = 64  # simulated series behind each calibrated factor
CALIBRATION_POINTS = 1 << 15  # longer series are simulated at a coarser sampling
CALIBRATION_SEED = 0x5EED  # fixed: the same run gives the same uncertainty every time


def _unit_z_factor(e2: np.ndarray, white: np.ndarray, fm: np.ndarray, top: float) -> float:
    """The F in [1, top] with mean(e2 / (white + F fm)) = 1 (bisection: the mean falls as
    F grows); 1 where even F = 1 over-covers, ``top`` where even ``top`` under-covers."""
    def excess(f: float) -> float:
        q = white + f * fm
        return float(np.mean(np.where(q > 0, e2 / np.where(q > 0, q, 1.0), 0.0))) - 1.0

    if excess(1.0) <= 0:
        return 1.0
    if excess(top) >= 0:
        return top
    lo, hi = 1.0, top
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def calibrated_factors(model: NoiseModel, st: Stability, allowed: set[str],
                       draws: int = CALIBRATION_DRAWS) -> dict[str, float]:
    """The factor on the flicker and random-walk parts of T*'s variance ("slope") and of
    the rate trend's ("trend"), calibrated by a parametric bootstrap: ``draws`` phase
    series of st.n cycles simulated from ``model`` (noise.simulate_phase), each fitted as
    the run was (its Hadamard variances at st's taus, fit_noise_model with ``allowed``),
    each giving an error e_b of the estimate (the least-squares slope, or the quadratic
    coefficient, against the first period) and a quoted variance W_b + F R_b under its own
    fitted levels (W the white, R the flicker and random-walk parts). F is the one that
    makes mean(e_b^2 / (W_b + F R_b)) = 1, within [1, MAX_LEVEL_FACTOR].

    Why: those levels are read from the longest taus, whose octaves are few and correlated;
    a level read low under-quotes, and the errors it scales are themselves largest where
    the walk wandered most. On 20,000 passages of strong random-walk FM the Hadamard edf
    summed over the taus the walk dominates claimed 26 degrees of freedom where the fitted
    levels scattered as 9, and read 19 % low on average; nu / (nu - 2) then raised T*'s
    variance by 1.08 where about 1.4 was needed (std z 1.21, 3 % beyond 3). Series longer than
    CALIBRATION_POINTS are simulated every d cycles (d a power of two, the levels scaled
    to keep every variance at the same tau), with the taus of d or more. Empty where the
    model has no flicker or random-walk FM."""
    if not (model.ffm > 0 or model.rwfm > 0):
        return {}
    hd = st.hdev.value
    d = 1
    while st.n // d > CALIBRATION_POINTS:
        d *= 2
    ok = np.isfinite(hd) & (hd > 0) & (st.m >= d) & (st.m % d == 0)
    if np.count_nonzero(ok) < 3:
        return {}
    ms, edf = st.m[ok] // d, st.hdev.edf[ok]
    n = st.n // d
    tau0 = model.tau0 * d
    sim = NoiseModel(tau0, model.wpm / d**2, model.wfm / d, model.ffm, model.rwfm * d)
    i = np.arange(n, dtype=float)
    u = (i - i.mean()) / n
    design = np.column_stack([np.ones(n), u, u * u])
    rows = np.linalg.pinv(design)
    weights = {"slope": rows[1] / n, "trend": rows[2]}
    # each component's variance per unit level: its part under a model of unit levels
    unit = NoiseModel(tau0, 1.0, 1.0, 1.0, 1.0)
    part_names = {"wpm": "white PM", "wfm": "white FM", "ffm": "flicker FM",
                  "rwfm": "random-walk FM"}
    parts = {}
    for kind, w in weights.items():
        v = weights_variance(unit, [w], [i], kind)
        parts[kind] = {k: v[name] for k, name in part_names.items()}
    rng = np.random.default_rng(CALIBRATION_SEED)
    x = simulate_phase(sim, n, rng, draws)
    dev = np.array([ohdev(row, tau0, ms) for row in x])  # the compiled sums, row by row
    fits = [fit_noise_model(ms, dev[b], n, tau0, allowed=allowed, edf=edf)
            for b in range(draws)]
    err = {kind: x @ w for kind, w in weights.items()}
    white = {kind: np.array([f.wpm * c["wpm"] + f.wfm * c["wfm"] for f in fits])
             for kind, c in parts.items()}
    fm = {kind: np.array([f.ffm * c["ffm"] + f.rwfm * c["rwfm"] for f in fits])
          for kind, c in parts.items()}
    out = {}
    for kind in weights:
        out[kind] = _unit_z_factor(err[kind] ** 2, white[kind], fm[kind], MAX_LEVEL_FACTOR)
    return out


def model_view(st: Stability) -> Stability:
    """The stability the noise model is fitted to: ``st`` without the taus where the tick
    dominates, when three others remain. There the variances say how the rounding falls
    on the period (an undithered sawtooth, not a power law), and the many samples of those
    short taus would outweigh the few long ones and fit the frequency noises away (a
    random-walk FM under the tick was quoted 3 to 5 times too small: docs/analysis.md)."""
    hd = st.hdev.value
    td = st.tick_dominated
    if np.any(td) and np.count_nonzero(~td & np.isfinite(hd)) >= 3:
        return replace(st, hdev=replace(st.hdev, value=np.where(td, np.nan, hd)))
    return st


def level_edf(model: NoiseModel, st: Stability) -> dict[str, float]:
    """The degrees of freedom behind the flicker and random-walk levels: the sum of the
    Hadamard edf (Greenhall's, or the count of independent samples) over the taus where the
    level is half the model's variance or more (none: its largest share's tau alone)."""
    from sphbench.analysis.noise import edf_or_count, model_variance

    hd = st.hdev.value
    ok = np.isfinite(hd) & (hd > 0)
    m = st.m[ok].astype(float)
    if not m.size:
        return {}
    nu = edf_or_count(st.hdev.edf[ok], st.n, m)
    total = model_variance(model, m, "hadamard")
    out = {}
    for k, shape in _fm_shapes(m).items():
        level = getattr(model, k)
        if not level > 0:
            continue
        share = level * shape / total
        where = share >= 0.5
        out[k] = float(nu[where].sum()) if np.any(where) else float(nu[np.argmax(share)])
    return out


def _fm_shapes(m: np.ndarray) -> dict[str, np.ndarray]:
    """The Hadamard variance per unit level of flicker and random-walk FM at factors m."""
    return {"ffm": _HADAMARD["ffm"] * np.ones_like(m), "rwfm": _HADAMARD["rwfm"] * m}


def pm_bounded(model: NoiseModel, st: Stability, view: Stability,
               allowed: set[str]) -> NoiseModel:
    """``model`` with its white PM no higher than the shortest tau's Hadamard variance
    allows (its upper 68.3 % bound): there every noise of the series is in the variance,
    the white PM most of all. Where the fit to the model's ``view`` put more (the taus the
    tick dominates masked, the few long ones left that fell as white PM does by chance), the
    white PM is set to the bound and the frequency noises, white FM at least, fitted to the
    rest. Undithered, 5000 passages of 2 us white PM and 2 us a cycle of white FM had T*
    std z 11.9, one run z = 119: the long taus' slope read as 20 us of white PM."""
    hd, hi, m = st.hdev.value, st.hdev.hi, st.m
    ok = np.flatnonzero(np.isfinite(hd) & (hd > 0))
    if not ok.size or not model.wpm > 0:
        return model
    k = ok[0]
    top = float(hi[k] ** 2 if np.isfinite(hi[k]) else 4.0 * hd[k] ** 2) * float(m[k]) ** 2
    top /= _HADAMARD["wpm"]  # the white PM level whose variance at m[k] is the bound
    if model.wpm <= top:
        return model
    rest = view.hdev.value ** 2 - _HADAMARD["wpm"] * top / view.m.astype(float) ** 2
    dev = np.sqrt(np.where(rest > 0, rest, np.nan))
    others = fit_noise_model(view.m, dev, view.n, view.tau0,
                             allowed=(allowed - {"wpm"}) | {"wfm"}, edf=view.hdev.edf)
    return NoiseModel(model.tau0, top, others.wfm, others.ffm, others.rwfm, dict(model.edf))


def capped(model: NoiseModel, st: Stability) -> NoiseModel:
    """``model`` with its flicker and random-walk FM lowered where it rises above the upper
    68.3 % bound of a measured Hadamard deviation (twice the deviation where no bound
    exists): power laws fitted to a bump at short taus (a resonance of the orbit, say) must
    not run away at the long taus, where the variance was measured and is smaller."""
    from sphbench.analysis.noise import model_variance

    hd = st.hdev.value
    hi = np.where(np.isfinite(st.hdev.hi), st.hdev.hi, 2.0 * hd)
    ok = np.isfinite(hd) & np.isfinite(hi) & (hd > 0)
    m, top = st.m[ok].astype(float), hi[ok] ** 2
    shape = _fm_shapes(m)
    out = NoiseModel(model.tau0, model.wpm, model.wfm, model.ffm, model.rwfm, dict(model.edf))
    for k in ("rwfm", "ffm"):  # the one that grows fastest with tau first
        level = getattr(out, k)
        if not level > 0:
            continue
        total = model_variance(out, m, "hadamard")
        own = level * shape[k]
        # only where this component is most of the model: an excess elsewhere is another's
        where = (total > top) & (own >= 0.5 * total)
        if np.any(where):
            cut = float(np.max((total[where] - top[where]) / shape[k][where]))
            setattr(out, k, max(level - cut, 0.0))
    return out


_HADAMARD = dict(zip(("wpm", "wfm", "ffm", "rwfm"), _SHAPES["hadamard"]))
ADD_NOISE_CHI2 = 10.0  # chi-square gain that admits a noise the identification missed


def misfit(model: NoiseModel, st: Stability) -> float:
    """Chi-square of the Hadamard variances against ``model``: sum over taus of
    (edf / 2) ln(measured / model)^2 (for small differences the relative residual squared),
    the edf Greenhall's where a noise was identified, else the count of independent
    samples."""
    from sphbench.analysis.noise import log_bias, model_variance

    hd = st.hdev.value
    ok = np.isfinite(hd) & (hd > 0)
    m = st.m[ok].astype(float)
    edf = np.where(np.isfinite(st.hdev.edf[ok]), st.hdev.edf[ok], np.maximum(st.n / m - 3, 1))
    pred = model_variance(model, m, "hadamard")
    if not np.all(pred > 0):
        return float("inf")
    # the log of the ratio: a model far above a measured point costs as much as one as
    # far below (a relative residual would cost at most 1 for the first)
    return float(np.sum(edf / 2 * np.log(hd[ok] ** 2 * log_bias(edf) / pred) ** 2))


UNSEEN_SIGMA = 0.8413  # a white FM level is excluded where it would exceed this bound


def unseen_white_fm(model: NoiseModel, st: Stability, joint: bool = True) -> float:
    """The largest white FM level (Allan form, as NoiseModel.wfm) that the Hadamard
    variances allow beside ``model``: at no tau may the model with it exceed the measured
    variance's upper one-sigma bound (chi-square with the tau's edf, Greenhall's or the
    count of independent samples), and with ``joint`` the larger of that and the level at
    which their misfit rises by UNSEEN_CHI2 (:func:`misfit`: all taus together, which
    allows more where the longest taus have few degrees of freedom; not for variances
    raised to a floor, which no model fits). In a short run a white FM under the white PM
    at every tau passes unseen, yet it can be most of T*'s error (its part falls as 1/n,
    the white PM's as 1/n^3). NaN where no tau has a variance."""
    from scipy.special import chdtri

    from sphbench.analysis.noise import model_variance

    hd = st.hdev.value
    ok = np.isfinite(hd) & (hd > 0)
    if not np.any(ok):
        return float("nan")
    m = st.m[ok].astype(float)
    edf = np.where(np.isfinite(st.hdev.edf[ok]), st.hdev.edf[ok], np.maximum(st.n / m - 3, 1))
    top = hd[ok] ** 2 * edf / chdtri(edf, UNSEEN_SIGMA)
    room = (top - model_variance(model, m, "hadamard")) / (_HADAMARD["wfm"] / m)
    level = float(max(np.min(room), 0.0))
    if joint:
        level = max(level, _misfit_white_fm(model, st))
    return level


UNSEEN_CHI2 = 1.0  # misfit rise that bounds a white FM the variances cannot exclude


def _misfit_white_fm(model: NoiseModel, st: Stability) -> float:
    """The white FM level beside ``model`` at which the misfit rises by UNSEEN_CHI2 (0 where
    it cannot be formed), by bisection on a log scale."""
    base = misfit(model, st)
    if not np.isfinite(base):
        return 0.0

    def rise(level: float) -> float:
        return misfit(replace(model, wfm=model.wfm + level), st) - base

    hd = st.hdev.value
    ok = np.isfinite(hd) & (hd > 0)
    top = float(np.max(st.m[ok] * hd[ok] ** 2))
    for _ in range(8):  # the level that alone gives the largest variance, raised until excluded
        if rise(top) > UNSEEN_CHI2:
            break
        top *= 4.0
    else:
        return top
    lo, hi = top * 1e-6, top
    if rise(lo) > UNSEEN_CHI2:
        return 0.0
    for _ in range(30):
        mid = float(np.sqrt(lo * hi))
        if rise(mid) > UNSEEN_CHI2:
            hi = mid
        else:
            lo = mid
    return lo


def unseen_period_variance(pieces: list[PieceFit], white_stderr: float, model: NoiseModel,
                           st: Stability, sxx: float | None = None,
                           tick_floor: np.ndarray | None = None,
                           white_fm_part: float = 0.0) -> float:
    """T*'s variance (s^2) from the white FM that ``st`` (the stability the model was
    fitted to) cannot exclude beside ``model`` (:func:`unseen_white_fm`). With
    ``tick_floor`` (the ADEV of a white rounding at st's taus, for an undithered run) each
    Hadamard deviation is taken as at least the floor's (times sqrt(10/9), Hadamard / Allan
    for a white rounding): under the tick the sawtooth takes every wander smaller than the
    rounding's own (slope -1 between its steps) and only the flips remain, so the
    variances are bounded by the tick there, not measured small. ``white_fm_part``: the
    white FM's part of T*'s variance under ``model`` where already computed (s^2), which
    spares a pass over the passages."""
    view = model_view(st)
    if tick_floor is not None:
        hd = view.hdev.value
        low = tick_floor * np.sqrt(10.0 / 9.0)
        view = replace(view, hdev=replace(view.hdev, value=np.where(
            np.isfinite(hd), np.maximum(hd, low), hd)))
    level = unseen_white_fm(model, view, joint=tick_floor is None)
    if not level > 0:
        return level  # 0: no room for more; NaN: no variance to bound it
    # the white FM's part of T* is linear in its level
    if model.wfm > 0 and white_fm_part > 0:
        return level * white_fm_part / model.wfm
    unit = replace(model, wpm=0.0, wfm=1.0, ffm=0.0, rwfm=0.0)
    return level * period_uncertainty(pieces, white_stderr, unit, sxx).parts["white FM"]


def period_uncertainty(pieces: list[PieceFit], white_stderr: float, model: NoiseModel,
                       sxx: float | None = None) -> Uncertainty:
    """Standard uncertainty (s) of the shared period fitted to ``pieces`` under ``model``."""
    w = period_weight_coefficients(pieces, sxx)
    parts = linear_estimate_variance(model, w, [p.i for p in pieces], "slope")
    u = Uncertainty(float(np.sqrt(sum(parts.values()))), white_stderr, parts, "")
    u.basis = describe(u, "T* uncertainty")
    return u


def pieces_uncertainty(pieces: list[PieceFit], period: float, white_stderr: float
                       ) -> Uncertainty:
    """The period's uncertainty for a set of pieces (an isochronism segment), with the noise
    model from the stability of its own longest piece."""
    from sphbench.analysis.stability import regular_phase, stability

    q = max(pieces, key=lambda p: p.t.size)
    if q.t.size < 16:
        return Uncertainty(white_stderr, white_stderr, {}, "too few passages for a noise "
                           "model: white residuals assumed")
    r = q.t - period * q.i
    x, _ = regular_phase(r - r.mean(), q.i)
    return period_uncertainty(pieces, white_stderr, noise_model(stability(x, period)))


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


UNDITHERED = 0.5  # noise rms (in ticks) below which the tick's rounding is not white
QUANT_MAX_PASSAGES = 2_000_000  # beyond, the rounding is taken as white (and it is tiny)


SAW_BLOCKS = 64  # the rounding's phase is found anew in each of this many blocks of a piece
SAW_MIN_BLOCK = 256  # passages: fewer, and a block's phase is found from too few of them
FLIP_WINDOW = 15  # passages around each one whose median is its level, for the flips
WANDER_TICKS = 0.05  # rms of the blocks' phases about the whole series' beyond which it wanders


def _best_phase(frac: np.ndarray, r: np.ndarray, grid: int) -> tuple[float, float]:
    """The phase phi (ticks) whose sawtooth floor(frac + phi) - (frac + phi) leaves the
    least scatter in ``r`` (ticks), on a coarse grid and a fine one around its best; with
    that scatter's rms."""
    from sphbench.analysis._kernels import sawtooth_rms

    best, best_rms = 0.0, np.inf
    frac = np.ascontiguousarray(frac, dtype=np.float64)
    r = np.ascontiguousarray(r, dtype=np.float64)
    for phis in (np.arange(grid) / grid, None):
        if phis is None:
            phis = best + (np.arange(grid) - grid / 2) / grid**2
        rms = sawtooth_rms(frac, r, phis)
        k = int(np.argmin(rms))
        if rms[k] < best_rms:
            best, best_rms = float(phis[k]), float(rms[k])
    return best, best_rms


def sawtooth(residual: np.ndarray, frequency_hz: float, grid: int = 256, sample: int = 1024
             ) -> tuple[np.ndarray, float]:
    """The counter's rounding in a fit's residual (s, one per cycle) on a counter of
    ``frequency_hz`` ticks a second: the sawtooth floor(f_k + phi) - (f_k + phi), f_k the
    fractional part of the counter's phase at the fitted passage time (in ticks: the
    count c_k less the residual, so f_k = frac(-r_k), c_k being whole), whose phase phi (the
    passages' offset within a tick) is found for the whole series and in each of SAW_BLOCKS blocks
    (from strided samples: 16 ``sample`` and ``sample`` passages) as the one that leaves
    the least scatter. A phase found once for the whole series fails where the timing
    noise is below a tick from passage to passage but wanders by a tick over the run
    (white FM under the tick): the rounding's
    pattern then moves with the wander, and one sawtooth left a tick's worth of misfit
    that hid the wander from the noise model (T* quoted 100 times too small). The blocks'
    phases are used where they wander from the whole series' one. Returns (the rounding in
    s, sawtooth and whole-tick flips: _with_flips; the rms in ticks of what the sawtooth
    leaves, each block's mean taken out with the blocks' phases: the timing noise beside
    the rounding from passage to passage, flips included).

    The phase is the fitted passage times' through the counter's own time: f_k follows the
    fit's curvature (a rate trend) and, with a PPS time base, the counter's rate against
    the reference and its wander. frac(k T F), the pattern before this one, took the
    period in reference seconds for ticks of the nominal rate: on a DS3231 1.5 ppm fast
    that slips the pattern by 0.011 tick a cycle, and the misfit passed for a white FM of
    3.4 us a cycle (a simulated 5-minute run's T* quoted at 35 times its error)."""
    r = residual * frequency_hz
    frac = np.mod(-r, 1.0)
    n = r.size
    step = max(1, n // (16 * sample))
    phi0, _ = _best_phase(frac[::step], r[::step], grid)
    v = frac + phi0
    whole = np.floor(v) - v
    whole_rms = float(np.std(r - whole))
    blocks = max(1, min(SAW_BLOCKS, n // SAW_MIN_BLOCK))
    edges = np.linspace(0, n, blocks + 1).astype(int)
    if blocks < 2:
        return _with_flips(whole, r) / frequency_hz, whole_rms
    saw = np.empty(n)
    spread = 0.0
    moved = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        step = max(1, (hi - lo) // sample)
        phi, _ = _best_phase(frac[lo:hi:step], r[lo:hi:step], grid)
        moved.append((phi - phi0 + 0.5) % 1.0 - 0.5)
        v = frac[lo:hi] + phi
        saw[lo:hi] = np.floor(v) - v
        left = r[lo:hi] - saw[lo:hi]
        spread += float(np.sum((left - left.mean()) ** 2))
    # the blocks' own phases only where they wander from the whole series' one: without a
    # wander each block's phase differs from it by its own small error (1e-5 tick with no
    # noise, 0.01 with 2 us), and those steps between blocks would pass for a white FM
    if float(np.sqrt(np.mean(np.square(moved)))) > WANDER_TICKS:
        return _with_flips(saw, r) / frequency_hz, float(np.sqrt(spread / n))
    return _with_flips(whole, r) / frequency_hz, whole_rms


def _with_flips(saw: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``saw`` (ticks) with the whole-tick flips of the residual ``r`` (ticks) added: where
    the timing noise carries a passage across a tick's edge the sawtooth predicts, the count
    differs from it by one, and r - saw jumps by a whole tick from the level of the
    passages around it.
    Those flips are the rounding's too: left in the series they pass for a white PM of a
    quarter tick that hides a white FM wandering under it (their effect on the fit is in
    the scatter quantisation_variance carries)."""
    left = r - saw
    if left.size < FLIP_WINDOW:
        return saw + np.rint(left - np.median(left))
    # the level from the passages around each one (a flip is one passage off by a tick;
    # a block's median would take a wander of more than half a tick for flips)
    half = FLIP_WINDOW // 2
    padded = np.pad(left, half, mode="edge")
    level = np.median(np.lib.stride_tricks.sliding_window_view(padded, FLIP_WINDOW), axis=1)
    return saw + np.rint(left - level)


def quantisation_variance(weights: list[tuple], cycles: list[np.ndarray], period: float,
                          frequency_hz: float, scatter: float) -> float:
    """Variance (s^2) of sum_p sum_k w_k e_k, e_k the timing error of passage k when the
    counter rounds the passage times down and the timing noise is below half a tick: the
    rounding is then not white noise but a sawtooth set by the period and an unknown phase
    phi (one per piece: a reset or a stall gives a new one), plus the ``scatter`` that the
    sawtooth leaves (rms, ticks; the noise and the whole-tick flips it causes near a tick's
    edge) as white noise. ``weights`` as in noise.linear_estimate_variance.

    With f_k the fractional part of k ticks-a-cycle, passage k's error is
    floor(f_k + phi) - f_k - phi ticks, so a piece's sum_k w_k e_k is, as a function of phi,
    E(phi) = -sum_k w_k f_k - phi sum_k w_k + sum_{k: f_k >= 1 - phi} w_k: linear between
    the breakpoints 1 - f_k. Its variance over phi uniform in [0, 1) is computed exactly
    from those pieces (64 random phases, the estimate before this one, left std z 1.2-1.4
    and 3 % beyond 3 on the tick alone: a variance from 64 draws of a long-tailed sawtooth
    sum is mostly low)."""
    ratio = period * frequency_hz  # ticks a cycle
    var = 0.0
    white = 0.0
    for (mean, scale, c0, c1, c2), i in zip(weights, cycles):
        u = (i - mean) / scale
        w = c0 * u + c1 * u * u + c2
        white += float(w @ w)
        var += _sawtooth_variance(np.mod(i * ratio, 1.0), w)
    return (var + scatter * scatter * white) / frequency_hz**2


def _sawtooth_variance(frac: np.ndarray, w: np.ndarray) -> float:
    """Variance over phi ~ U(0, 1) of E(phi) = -w.frac - phi sum(w) + sum of w_k over
    1 - frac_k <= phi (ticks^2): exact, E being linear between its breakpoints."""
    order = np.argsort(-frac, kind="stable")  # breakpoints 1 - frac ascending
    a = 1.0 - frac[order]
    big_w = float(w.sum())
    c = -float(w @ frac) + np.concatenate(([0.0], np.cumsum(w[order])))  # E + phi W on each
    lo = np.concatenate(([0.0], a))
    hi = np.concatenate((a, [1.0]))
    d1, d2, d3 = hi - lo, (hi**2 - lo**2) / 2.0, (hi**3 - lo**3) / 3.0
    m1 = float(np.sum(c * d1 - big_w * d2))
    m2 = float(np.sum(c * c * d1 - 2.0 * c * big_w * d2 + big_w * big_w * d3))
    return max(m2 - m1 * m1, 0.0)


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


def segment_rounding_uncertainty(pieces: list[PieceFit], white_stderr: float, period: float,
                                 frequency_hz: float, scatter: float) -> Uncertainty:
    """The period's uncertainty (s) of a short segment (a sweep's point) whose rounding is
    not dithered: the counter's rounding over the segment's unknown phase with the
    ``scatter`` (rms, ticks) the sawtooth leaves as white noise (quantisation_variance),
    never below the white figure: the white PM of the segment's T*, beside which analyze
    keeps the steady segment's frequency noises. The oscillator's wander between segments
    shows in the scatter of the points about their line, which the line fit's
    between-point variance carries (isochronism.line_fit)."""
    var = quantisation_variance(period_weight_coefficients(pieces), [p.i for p in pieces],
                                period, frequency_hz, scatter)
    s = max(float(np.sqrt(var)), white_stderr)
    return Uncertainty(s, white_stderr, {"white PM": s * s},
                       "the counter's rounding over the segment's unknown phase, computed "
                       "(the timing noise is below half a tick); the oscillator's noise "
                       "is in the points' scatter about their line")


def segment_unseen_variance(pieces: list[PieceFit], white_stderr: float, period: float,
                            frequency_hz: float, undithered: bool,
                            model: NoiseModel | None = None) -> float:
    """The variance (s^2) of a segment's T* from the largest white FM that its own
    variances allow beside ``model``, the noise its error already carries (the steady
    segment's; None: no frequency noise), by :func:`unseen_period_variance` from its longest
    piece (under the tick, with the rounding's floor): what a segment of a position program
    cannot exclude when no position is visited twice and the wander between segments is
    not measured. Beside no frequency noise the bound counted the model's own white FM a
    second time: 16 dithered programs without a second visit quoted their rates at 0.030
    s/day against errors of 0.003 (std z 0.09); beside the model, 0.010 (0.46, none beyond
    3), the undithered ones unchanged (0.16). NaN for fewer than 16 passages."""
    from sphbench.analysis.stability import regular_phase, stability

    q = max(pieces, key=lambda p: p.t.size)
    if q.t.size < 16:
        return float("nan")
    r = q.t - period * q.i
    x, _ = regular_phase(r - r.mean(), q.i)
    st = stability(x, period, tick_s=1.0 / frequency_hz)
    view, floor = st, None
    if undithered:
        saw, _ = sawtooth(x, frequency_hz)
        view, floor = stability(x - saw, period), st.tick_floor
    beside = model if model is not None else NoiseModel(period, 0.0, 0.0, 0.0, 0.0)
    return unseen_period_variance(pieces, white_stderr, beside, view, None, floor)
