"""The choice of a run's noise model: the noise types the identification names, fitted to the
Hadamard variance (blind to the frequency drift the rate trend measures), a missed type added
where the variances carry it, the white PM bounded by the shortest tau, runaway levels capped,
and the flicker and random-walk parts raised by factors calibrated per run by a parametric
bootstrap. A component nobody identified is not allowed to inflate (or deflate) the figure."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sphbench.analysis.chronometry import PieceFit
from sphbench.analysis.estimates import Uncertainty, period_uncertainty, weights_variance
from sphbench.analysis.noise import (
    _SHAPES,
    LAG1_MIN_POINTS,
    MAX_LEVEL_FACTOR,
    NoiseModel,
    edf_or_count,
    fit_noise_model,
    log_bias,
    model_variance,
    simulate_phase,
)
from sphbench.analysis.stability import Stability, ohdev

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
    random-walk FM under the tick was quoted 3 to 5 times too small: docs/notes/analysis-record.md)."""
    hd = st.hdev.value
    td = st.tick_dominated
    if np.any(td) and np.count_nonzero(~td & np.isfinite(hd)) >= 3:
        return replace(st, hdev=replace(st.hdev, value=np.where(td, np.nan, hd)))
    return st


def level_edf(model: NoiseModel, st: Stability) -> dict[str, float]:
    """The degrees of freedom behind the flicker and random-walk levels: the sum of the
    Hadamard edf (Greenhall's, or the count of independent samples) over the taus where the
    level is half the model's variance or more (none: its largest share's tau alone)."""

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
