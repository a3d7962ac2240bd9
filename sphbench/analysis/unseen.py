"""What a run too short to see it cannot exclude: the largest white FM the Hadamard variances
allow beside the model (one-sigma bounds, or a rise of the misfit), and the part of T*'s variance
it would be, for a whole run and for a position program's segments."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sphbench.analysis.chronometry import PieceFit
from sphbench.analysis.estimates import period_uncertainty
from sphbench.analysis.noise import NoiseModel, model_variance
from sphbench.analysis.noise_choice import _HADAMARD, misfit, model_view
from sphbench.analysis.rounding import sawtooth
from sphbench.analysis.stability import Stability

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
