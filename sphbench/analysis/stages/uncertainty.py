"""Stage 5: the stability of the steady part's residual, the noise model fitted to it, and
the uncertainties of T* and the rate trend that hold under it (with the PPS time base's
own part, the undithered rounding's, and the white FM a short run cannot exclude)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import Chronometry
from sphbench.analysis.estimates import (
    Uncertainty,
    floored,
    period_uncertainty,
    small_sample,
    tick_floor,
    trend_uncertainty,
    with_reference,
    with_rounding,
)
from sphbench.analysis.noise import NOISE_NAMES, NoiseModel
from sphbench.analysis.noise_choice import noise_model
from sphbench.analysis.rounding import QUANT_MAX_PASSAGES, UNDITHERED, quantisation_variance, sawtooth
from sphbench.analysis.stability import Stability, regular_phase, stability
from sphbench.analysis.timebase import Timebase
from sphbench.analysis.unseen import unseen_period_variance
from sphbench.ground.text import num

# a note when T*'s uncertainty with the white FM a run cannot exclude is this many times the
# one quoted
UNSEEN_NOTE = 2.0


@dataclass
class UncertaintyStage:
    """``stability`` of the steady part's longest piece (None for fewer than 16 passages),
    ``filled`` its missed cycles filled, ``phase`` its time error x_i (s), the stability's
    input; ``noise`` the model; ``period_u``, ``trend_u`` the uncertainties; ``period_unseen_fm``
    T*'s uncertainty with the white FM the variances allow beside the model (NaN where not
    formed); ``undithered`` the rounding a sawtooth, ``dither`` the rms it leaves (ticks);
    ``count_hz`` the counter's ticks a second of the fit's time."""

    stability: Stability | None
    filled: int
    phase: np.ndarray | None
    noise: NoiseModel | None
    period_u: Uncertainty
    trend_u: Uncertainty
    period_unseen_fm: float
    undithered: bool
    dither: float
    count_hz: float
    notes: list[str]

    def json(self, chrono: Chronometry) -> dict:
        st = self.stability
        out = {"period_stderr_s": self.period_u.stderr if self.period_u else chrono.period_stderr,
               "period_stderr_unseen_fm_s": (self.period_unseen_fm
                                             if math.isfinite(self.period_unseen_fm) else None),
               "rate_trend_stderr": self.trend_u.stderr, "noise": self._noise_json(),
               "adev": None, "stability": None}
        if st is not None:
            ad, md = st.adev, st.mdev
            keep = np.isfinite(ad.value)  # the `adev` key keeps its taus: where ADEV exists
            out["adev"] = {"tau_s": st.tau[keep].tolist(), "adev": ad.value[keep].tolist(),
                           "adev_lo": ad.lo[keep].tolist(), "adev_hi": ad.hi[keep].tolist(),
                           "mdev": md.value[keep].tolist(), "mdev_lo": md.lo[keep].tolist(),
                           "mdev_hi": md.hi[keep].tolist(), "filled": self.filled}
            out["stability"] = {
                "tau_s": st.tau.tolist(),
                "alpha": [None if not np.isfinite(v) else int(v) for v in st.alpha],
                "alpha_reason": st.alpha_reason or [None] * len(st.alpha),
                "tick_floor": None if st.tick_floor is None else st.tick_floor.tolist(),
                "tick_dominated": st.tick_dominated.tolist(),
                "drift_dominated": st.drift_dominated.tolist(),
                "noise_label": st.noise_labels,
                "adev": ad.as_json(), "mdev": md.as_json(), "hdev": st.hdev.as_json(),
                "tdev": st.tdev.as_json(), "totdev": st.totdev.as_json(),
                "units": "adev, mdev, hdev, totdev fractional frequency; tdev seconds",
                "interval": "68.3 % chi-square, Greenhall edf for the identified noise",
                "filled": self.filled,
            }
        return out

    def _noise_json(self) -> dict | None:
        n = self.noise
        if n is None:
            return None
        return {
            "model": {"white_pm": n.wpm, "white_fm": n.wfm, "flicker_fm": n.ffm,
                      "random_walk_fm": n.rwfm, "tau0_s": n.tau0,
                      "form": "sigma_y^2(m tau0) = white_pm/m^2 + white_fm/m + flicker_fm "
                              "+ random_walk_fm m",
                      # what the flicker and random-walk parts of each variance were raised by
                      "level_factor": {kind: {"flicker_fm": n.level_factor("ffm", kind),
                                              "random_walk_fm": n.level_factor("rwfm", kind)}
                                       for kind in ("slope", "trend")},
                      "level_factor_calibrated": bool(n.factors)},
            "dominant_at_longest_tau": _dominant(self.stability),
            "period": {"dominant": self.period_u.dominant, "basis": self.period_u.basis,
                       "variance_parts_s2": self.period_u.parts},
            "rate_trend": {"dominant": self.trend_u.dominant, "basis": self.trend_u.basis,
                           "variance_parts": self.trend_u.parts},
        }

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        nz = j.get("noise")
        if not nz:
            return ["uncertainty    white residuals assumed (too few passages for a noise model)"]
        lines = [f"uncertainty    {nz['period']['basis']}",
                 f"               {nz['rate_trend']['basis']}"]
        if nz.get("dominant_at_longest_tau"):
            lines.append(f"               noise at the longest tau: {nz['dominant_at_longest_tau']}")
        return lines

    @staticmethod
    def stability_lines(j: dict) -> list[str]:
        st = j.get("stability")
        if not st:
            return []
        lines = ["stability      tau (s)     noise           ADEV       MDEV       HDEV       "
                 "TOTDEV     TDEV (s)"]
        for k, t in enumerate(st["tau_s"]):
            name = st["noise_label"][k]
            cells = "  ".join(f"{num(st[key]['value'][k], '.3e'):>9}"
                              for key in ("adev", "mdev", "hdev", "totdev", "tdev"))
            lines.append(f"               {num(t, '10.3f')}  {name:<14}  {cells}")
        lines.append("               (68.3 % intervals in --json, from Greenhall's edf for the "
                     "noise identified at each tau)")
        if any(st["drift_dominated"]):
            lines.append("               drift (HDEV): a frequency drift is most of the ADEV "
                         "there (HDEV, blind to it, under half of it): read the HDEV")
        return lines


def uncertainty_stage(ch: Chronometry, trend_ch: Chronometry, tb: Timebase, frequency_hz: float,
                      stepped: bool, moved: bool) -> UncertaintyStage:
    """The noise model of ``trend_ch``'s longest piece and the uncertainties of the whole
    fit ``ch``'s T* and of ``trend_ch``'s rate trend; ``stepped`` for a sweep or a position
    program (``moved``), whose T* spans its steps."""
    notes: list[str] = []
    stab, filled, model, x = None, 0, None, None
    unseen_var = float("nan")  # T*'s variance (s^2) from the white FM a short run cannot see
    undithered, dither = False, float("nan")  # the rounding a sawtooth; the rms it leaves (ticks)
    tick = 1.0 / frequency_hz
    # the counter's ticks a second of the fit's time: with a PPS time base the DS3231's
    # own rate, whose ticks the passages were rounded to (the rounding's pattern over the
    # cycles is set by the ticks a cycle, T* in reference seconds times this)
    count_hz = frequency_hz
    if tb.referenced and np.isfinite(tb.offset_ppm):
        count_hz = frequency_hz * (1.0 + tb.offset_ppm * 1e-6)
    longest = max(range(len(trend_ch.pieces)), key=lambda j: trend_ch.pieces[j].t.size)
    q = trend_ch.pieces[longest]
    if q.t.size >= 16:
        x, filled = regular_phase(trend_ch.residuals[longest], q.i)
        stab = stability(x, trend_ch.period, tick_s=tick)
        if filled:
            notes.append(f"stability: {filled} missed cycles filled by linear interpolation "
                         "in the longest piece")
        if ch.n <= QUANT_MAX_PASSAGES:  # beyond, the rounding is taken as white (and tiny)
            saw, dither = sawtooth(x, count_hz)
            undithered = dither < UNDITHERED
        # an undithered rounding beats against the period and passes for noise in the
        # variances: the model is fitted to the series without it, its effect added below
        model_st = stability(x - saw, trend_ch.period) if undithered else stab
        model = noise_model(model_st)
        pu = floored(period_uncertainty(ch.pieces, ch.period_stderr, model, ch.sxx),
                     tick_floor(ch, tick), "T* uncertainty")
        tu = trend_uncertainty(trend_ch, model)
        tu = floored(tu, tick_floor(trend_ch, tick, "trend"), "rate-trend uncertainty")
        if undithered:
            cyc = [p.i for p in ch.pieces]
            pu = with_rounding(pu, quantisation_variance(
                ch.period_weight_coefficients(), cyc, ch.period, count_hz, dither),
                "T* uncertainty")
            if trend_ch.trend_row is not None:
                var = quantisation_variance(trend_ch.trend_weight_coefficients(),
                                            [p.i for p in trend_ch.pieces], trend_ch.period,
                                            count_hz, dither)
                tu = with_rounding(tu, var * trend_ch.trend_factor() ** 2,
                                   "rate-trend uncertainty")
            notes.append(f"the timing noise ({dither:.2f} tick rms) is below half a tick: "
                         "the counter's rounding is a sawtooth, not white noise, and the "
                         "uncertainties carry its computed effect")
        if not stepped:
            unseen_var = unseen_period_variance(
                ch.pieces, ch.period_stderr, model, model_st, ch.sxx,
                stab.tick_floor if undithered else None, pu.parts.get("white FM", 0.0))
        if stepped:
            what = "position program" if moved else "sweep"
            if undithered:
                points = (f"each segment's T* (in the {'positions' if moved else 'isochronism points'}) "
                          "carries the counter's rounding over its own unknown phase, "
                          "computed, and the steady segment's frequency noises")
            else:
                points = ("the noise model is the steady segment's, and serves every "
                          f"segment's T* (in the {'positions' if moved else 'isochronism points'})")
            notes.append(f"{what}: the whole run's T* and its uncertainty span its "
                         f"{'positions' if moved else 'drive steps'}; {points}")
            if pu.stderr < pu.white_stderr:
                # the steps themselves are in the residual: never quote less than their scatter
                pu.stderr = pu.white_stderr
                pu.basis = ("T* uncertainty: across the drive steps, the white-residual figure "
                            "(larger than the steady segment's noise model gives)")
    else:
        dof = ch.n - 1 - len(ch.pieces)
        pu = small_sample(ch.period_stderr, dof, tick_floor(ch, tick), "T* uncertainty")
        tdof = trend_ch.n - 2 - len(trend_ch.pieces)
        tu = small_sample(trend_ch.rate_trend_stderr, tdof, tick_floor(trend_ch, tick, "trend"),
                          "rate-trend uncertainty")
        notes.append("too few passages for a stability analysis or a noise model: the "
                     "uncertainties assume white residuals, with Student's factor "
                     "for their few degrees of freedom and never below the counter tick's "
                     "floor")
    if tb.referenced:
        # the map's own error through the fit's weights, never below the undithered
        # rounding of the PPS at the run's two ends
        pu = with_reference(pu, float(np.hypot(
            tb.reference_stderr(ch.pieces, ch.period_weight_coefficients()),
            ch.period * tb.rounding_floor(ch.duration))))
        if trend_ch.trend_row is not None:
            tu = with_reference(tu, tb.reference_stderr(trend_ch.pieces,
                                                        trend_ch.trend_weight_coefficients())
                                * trend_ch.trend_factor())
    period_unseen = float("nan")  # T*'s uncertainty with that white FM beside the quoted
    if np.isfinite(unseen_var) and pu is not None:
        period_unseen = float(np.sqrt(pu.stderr ** 2 + unseen_var))
        if period_unseen > UNSEEN_NOTE * pu.stderr:
            notes.append(f"T*'s uncertainty assumes no more white FM than the variances show; "
                         f"the run is too short to exclude one that would make it "
                         f"{period_unseen:.3g} s ({period_unseen / pu.stderr:.1f} times), "
                         "under the white PM or the tick at every tau "
                         "(period_stderr_unseen_fm_s)")
    return UncertaintyStage(stab, filled, x, model, pu, tu, period_unseen, undithered, dither,
                            count_hz, notes)


def _dominant(st: Stability | None) -> str | None:
    if st is None:
        return None
    ok = np.isfinite(st.alpha) & np.isfinite(st.adev.value)
    if not np.any(ok):
        return None
    k = int(np.flatnonzero(ok)[-1])
    name = NOISE_NAMES.get(int(st.alpha[k]))
    if st.drift_dominated[k]:
        return f"{name}, identified beneath a frequency drift that is most of the ADEV there"
    return name
