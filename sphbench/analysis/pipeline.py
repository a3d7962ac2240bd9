"""``sphbench analyze``: the pipeline on one run file, from the file to an :class:`Analysis`.

The steps are in ``sphbench.analysis`` (indexing, chronometry, sweep, isochronism,
temperature, stability, uncertainty); the results as JSON in ``sphbench.outputs.results``, as text
in ``sphbench.outputs.summary``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphbench.analysis.chronometry import (
    Chronometry,
    chronometry,
    fit_shared_period,
    period_weight_coefficients,
    piece_coordinates,
)
from sphbench.analysis.estimates import (
    Uncertainty,
    floored,
    period_uncertainty,
    small_sample,
    trend_uncertainty,
    with_reference,
    with_rounding,
)
from sphbench.analysis.indexing import LONG_GAP, Indexed, index_cycles
from sphbench.analysis.isochronism import LOW_CHI2_P, Isochronism, isochronism, segment_fits
from sphbench.analysis.noise import NoiseModel, few_dof_factor
from sphbench.analysis.noise_choice import noise_model, pieces_uncertainty
from sphbench.analysis.outliers import OUTLIER_SIGMA, Outlier, reject_outliers
from sphbench.analysis.positions import PositionAnalysis, by_position, model_periods
from sphbench.analysis.rounding import (
    QUANT_MAX_PASSAGES,
    UNDITHERED,
    quantisation_variance,
    sawtooth,
    segment_rounding_uncertainty,
)
from sphbench.analysis.stability import Stability, regular_phase, stability
from sphbench.analysis.sweep import correct_segments, is_sweep, predict_segments, steady_part
from sphbench.analysis.temperature import (
    Readings,
    ThermalFit,
    corrected_trend,
    fit_thermal,
    readings_of,
)
from sphbench.analysis.timebase import Timebase, fit_timebase
from sphbench.analysis.unseen import segment_unseen_variance, unseen_period_variance
from sphbench.ground.errors import RunFileError
from sphbench.ground.quantities import SECONDS_PER_DAY
from sphbench.runfile import RunData, read_run

# a note when T*'s uncertainty with the white FM a run cannot exclude is this many times the
# one quoted
UNSEEN_NOTE = 2.0


@dataclass
class Analysis:
    """Everything ``sphbench analyze`` computed for one run (SI units; rates in s/day).

    ``run`` the file as read (:class:`~sphbench.runfile.RunData`); ``indexed`` the cycle
    numbers and what indexing decided (missed, rejected, pieces); ``chrono`` the whole run's
    fit (T* = ``chrono.period`` s, its ``period_stderr``, residuals, e_i); ``trend`` the part
    the rate trend and the stability describe (a sweep's steady segment, else ``chrono``);
    ``iso`` the isochronism of a sweep (None otherwise); ``stability`` the deviations;
    ``noise`` the power-law noise model, ``period_u`` and ``trend_u`` the uncertainties it
    gives with their basis; ``thermal`` the thermal fit (None without temperatures);
    ``phase`` the time error x_i (s) at tau0 = ``trend.period``, the stability's input;
    ``notes`` what a reader must know. :meth:`errors_frame`, :meth:`residuals_frame` and
    :meth:`stability_frame` give the series as pandas DataFrames.
    """

    run: RunData
    indexed: Indexed
    chrono: Chronometry
    iso: Isochronism | None
    stability: Stability | None
    filled: int
    prediction: list[dict] | None
    notes: list[str]
    trend: Chronometry | None = None  # the part the rate trend and stability describe
    noise: NoiseModel | None = None
    period_u: Uncertainty | None = None
    trend_u: Uncertainty | None = None
    readings: Readings | None = None  # temperatures of the pieces the thermal fit uses
    thermal: ThermalFit | None = None
    thermal_pieces: list | None = None  # the pieces the thermal fit describes
    phase: np.ndarray | None = None  # time error x_i (s) at tau0 = trend.period: the stability's input
    outliers: list[Outlier] | None = None  # displaced passages left out of the fits
    outlier_sigma: float = OUTLIER_SIGMA
    timebase: Timebase | None = None  # the counter against the PPS (or the DS3231 alone)
    period_counter: float = float("nan")  # T* in counter seconds (s), before the time base
    positions: PositionAnalysis | None = None  # a position program's rates by position
    segments: list | None = None  # a sweep's or a program's segments (isochronism.SegmentResult)
    # T*'s uncertainty (s) with the largest white FM the variances allow (one sigma) beside
    # the model: what a short run cannot see (NaN for a sweep, a program or no model)
    period_unseen_fm: float = float("nan")

    def residuals_frame(self):
        """One row per fitted passage: ``piece``, ``cycle`` (index within the piece),
        ``time_s`` (counter s from the piece's first passage), ``residual_s`` (t - fit)
        and ``error_s_per_day`` (e_i, paper fig. 29)."""
        import pandas as pd

        ch = self.chrono
        rows = []
        for k, (q, r, e) in enumerate(zip(ch.pieces, ch.residuals, ch.errors_s_per_day)):
            rows.append(pd.DataFrame({"piece": k, "cycle": q.i.astype(np.int64), "time_s": q.t,
                                      "residual_s": r, "error_s_per_day": e}))
        return pd.concat(rows, ignore_index=True)

    def errors_frame(self):
        """The time errors e_i (s/day) against counter time (h), the data of fig. 29."""
        f = self.residuals_frame()
        return f.assign(time_h=f["time_s"] / 3600.0)[["piece", "cycle", "time_h", "error_s_per_day"]]

    def stability_frame(self):
        """One row per averaging time: ``tau_s``, ``noise`` (the type identified, or None),
        and for ADEV, MDEV, HDEV, TOTDEV (fractional frequency) and TDEV (s) the value with
        its 68.3 % interval (``adev``, ``adev_lo``, ``adev_hi``, ...). Empty without a
        stability analysis."""
        import pandas as pd

        from sphbench.analysis.noise import NOISE_NAMES

        st = self.stability
        if st is None:
            return pd.DataFrame()
        out = {"tau_s": st.tau,
               "noise": [NOISE_NAMES.get(int(a)) if np.isfinite(a) else None for a in st.alpha]}
        for name in ("adev", "mdev", "hdev", "totdev", "tdev"):
            d = getattr(st, name)
            out[name], out[f"{name}_lo"], out[f"{name}_hi"] = d.value, d.lo, d.hi
        return pd.DataFrame(out)


def analyze_run(path: Path, settle_s: float | None = None, with_stability: bool = True,
                predict: bool = True, outlier_sigma: float = OUTLIER_SIGMA,
                sensor_lag_s: float | None = None) -> Analysis:
    """The analysis of the run file at ``path`` (read and checked by sphbench.runfile)."""
    return analyze_data(read_run(path), settle_s, with_stability, predict, outlier_sigma,
                        sensor_lag_s)


def analyze_data(run: RunData, settle_s: float | None = None, with_stability: bool = True,
                 predict: bool = True, outlier_sigma: float = OUTLIER_SIGMA,
                 sensor_lag_s: float | None = None) -> Analysis:
    """The analysis of a run already in memory (a file read, or a run of known truth built
    by sphbench.sim.twins.truth for the calibration)."""
    path = run.path
    notes: list[str] = []
    if run.in_progress:
        notes.append("the run is still being recorded: this analysis is as of its last flush "
                     "(within a second of now)")
    elif run.attrs.get("status") == "running":
        notes.append("the run did not close cleanly (killed, or its machine stopped); "
                     "analysing everything flushed")
    ix = index_cycles(run.ticks, run.session)
    if ix.long_gaps:
        notes.append(f"{ix.long_gaps} jump(s) of more than {LONG_GAP} periods between passages "
                     "(a stall, a lost stretch of the file, or a counter value out of place): "
                     "each starts a new piece, whose cycle count is unknown")
    if run.session is not None and ix.resets:
        # a session's counter only moves forward (a reset is a new session): ticks that go
        # back inside one are out of order, a damaged file or not acquire's; say so
        same = run.session[1:] == run.session[:-1]
        back = int(np.count_nonzero((np.diff(run.ticks) <= 0) & same))
        if back:
            notes.append(f"{back} passage(s) go back in time within one counter session: the "
                         "file's ticks are out of order (damaged, or not written by sphbench "
                         "acquire); each starts a new piece, and the fit across them is not to "
                         "be trusted")
    # the time base first: every fit below is in its seconds (reference seconds with a PPS)
    tb = fit_timebase(run.reference, run.session, run.frequency_hz,
                      passage_ticks=run.ticks)
    notes.extend(tb.notes)
    ix, outliers = reject_outliers(ix, run.frequency_hz, outlier_sigma)
    if outliers:
        worst = max(outliers, key=lambda o: abs(o.displacement_s))
        notes.append(f"{len(outliers)} outlier(s) left out of the fits: passages displaced from "
                     f"their neighbours by more than {outlier_sigma:g} robust standard "
                     f"deviations (the largest {worst.displacement_s * 1e3:+.3f} ms at "
                     f"{worst.time_s:.1f} s of piece {worst.piece + 1}; --outlier-sigma "
                     "changes the threshold)")
    ch = chronometry(ix, run.frequency_hz, tb)
    period_counter = ch.period
    if tb.referenced:  # the same fit in the counter's own seconds, kept beside
        period_counter = fit_shared_period(piece_coordinates(ix, run.frequency_hz))[0]
    piece_session = [None if run.session is None else int(run.session[p.first_event])
                     for p in ix.pieces]
    iso = None
    pred = None
    trend_ch = ch  # what the rate trend and the stability describe
    trend_sessions = piece_session
    segments, drive = run.segments, run.drive
    seg_positions = ([str(x) for x in segments["position"]]
                     if segments is not None and "position" in segments else [])
    moved = len(set(seg_positions)) > 1  # a position program
    segs = None
    if (segments is not None and len(segments) > 1 and not is_sweep(segments["current_a"])
            and not moved):
        notes.append(f"{len(segments)} segments at one drive current (a resumed or restarted "
                     "run): one chronometry run with gaps, no isochronism sweep")
    elif segments is not None and len(segments) > 1:
        if drive is not None and len(drive) and run.torque_constant is None:
            raise RunFileError(f"{path}: /drive has no torque_constant_nm_per_a attribute; "
                               "the energy scale is unknown")
        kt = run.torque_constant if run.torque_constant is not None else 1.0
        settle = None
        if settle_s is not None:
            settle = segments["start_tick"] + int(round(settle_s * run.frequency_hz))
        segs = segment_fits(ix, piece_session, run.frequency_hz, segments, drive, kt, settle, tb)
        trend_ch, trend_note, trend_sessions = steady_part(ix, run, segs, settle, tb, moved)
        notes.append(trend_note)
        for s in segs:
            if s.compliance:
                notes.append(f"segment {s.index + 1} ({s.set_current_a * 1e3:g} mA) was in "
                             "compliance: the current was limited by the voltage limit")
        if predict and run.attrs.get("sim_params") and not moved:
            try:
                flat = json.loads(run.attrs["sim_params"])
                pred = predict_segments(flat, [s.current_a for s in segs])
            except (ValueError, TypeError, AttributeError, KeyError):
                notes.append("sim_params is not the table of parameters sphbench writes: no "
                             "model prediction")
    tripped = drive.get("tripped") if drive is not None else None
    if tripped is not None and np.any(tripped):
        notes.append(f"drive in compliance in {int(np.count_nonzero(tripped))} of "
                     f"{tripped.size} readings: the voltage limit held the current down")
    stab, filled, model, pu, tu, x = None, 0, None, None, None, None
    unseen_var = float("nan")  # T*'s variance (s^2) from the white FM a short run cannot see
    undithered, dither = False, float("nan")  # the rounding a sawtooth; the rms it leaves (ticks)
    sweep = segments is not None and len(segments) > 1 and is_sweep(segments["current_a"])
    stepped = segs is not None  # a sweep or a position program: fitted segment by segment
    tick = 1.0 / run.frequency_hz
    # the counter's ticks a second of the fit's time: with a PPS time base the DS3231's
    # own rate, whose ticks the passages were rounded to (the rounding's pattern over the
    # cycles is set by the ticks a cycle, T* in reference seconds times this)
    count_hz = run.frequency_hz
    if tb.referenced and np.isfinite(tb.offset_ppm):
        count_hz = run.frequency_hz * (1.0 + tb.offset_ppm * 1e-6)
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
                     _floor(ch, tick), "T* uncertainty")
        tu = trend_uncertainty(trend_ch, model)
        tu = floored(tu, _floor(trend_ch, tick, "trend"),
                     "rate-trend uncertainty")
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
        pu = small_sample(ch.period_stderr, dof, _floor(ch, tick),
                          "T* uncertainty")
        tdof = trend_ch.n - 2 - len(trend_ch.pieces)
        tu = small_sample(trend_ch.rate_trend_stderr, tdof,
                          _floor(trend_ch, tick, "trend"),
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
    readings, thermal = None, None
    if run.environment is not None:
        readings = readings_of(run, trend_ch.pieces, trend_sessions)
        # one noise model for the coefficient and the corrected T* too: the run's
        thermal = fit_thermal(trend_ch.pieces, readings, trend_ch.duration,
                              (lambda *_: model) if model is not None else _noise_of_residual,
                              sensor_lag_s)
        if thermal is None:
            notes.append("temperature: the readings do not determine a thermal coefficient "
                         "(fewer than 3, or the temperature stayed within one 0.25 C step)")
        if thermal is not None and np.isfinite(thermal.lag_bias_per_s):
            # said where 100 s of lag would move kappa by a fifth of its uncertainty or more
            per = SENSOR_LAG_NOTE_S * thermal.lag_bias_per_s
            rel_u = thermal.coefficient_u.stderr / abs(thermal.coefficient or np.nan)
            if abs(per) >= 0.2 * rel_u:
                given = ("" if sensor_lag_s is None else
                         f" beyond the {sensor_lag_s:g} s given (--sensor-lag)")
                notes.append(f"temperature: the coefficient assumes no lag of the sensor behind "
                             f"the springs{given}; each {SENSOR_LAG_NOTE_S:g} s of lag would "
                             f"move it by {100 * per:+.2f} % ({per / rel_u:.1f} of its "
                             "uncertainty; over a whole daily swing a lag cancels, over a part "
                             "of one it does not): --sensor-lag takes a lag measured apart")
        if thermal is not None and tu is not None:
            thermal.trend = corrected_trend(trend_ch.pieces, trend_ch.period, thermal,
                                            trend_ch.rate_trend, tu.stderr)
    positions = None
    if stepped:
        if thermal is not None:
            correct_segments(segs, run, thermal)
            notes.append(f"{'position program' if moved else 'sweep'}: each segment's T* is "
                         f"corrected to {thermal.reference_c:.2f} C with the fitted coefficient "
                         f"{thermal.coefficient:+.3f} s/day/K before the "
                         f"{'positions are compared' if moved else 'isochronism fit'}")
        for sg in segs:
            # one noise model for every point, the steady segment's (a segment's own, from
            # a few thousand passages, names its noises by chance and its errors spread),
            # under the tick with each segment's own rounding for its white PM. The wander between
            # segments is in neither: the isochronism's line carries it (its random
            # effects), a position program its repeated visits (below)
            if undithered:
                u = segment_rounding_uncertainty(sg.pieces, sg.period_stderr_white_s,
                                                 sg.period_s, count_hz, dither)
                if model is not None:
                    # the frequency noises the steady segment shows, beside the rounding:
                    # near half a tick of timing noise (the lab profile) the oscillator's
                    # own white FM is most of a point's error, and the rounding alone
                    # left the slope of 16 such sweeps at std z 1.8
                    u = with_rounding(period_uncertainty(sg.pieces, sg.period_stderr_white_s,
                                                         model), u.stderr**2, "T* uncertainty")
            elif model is not None:
                u = period_uncertainty(sg.pieces, sg.period_stderr_white_s, model)
            else:
                u = pieces_uncertainty(sg.pieces, sg.period_s, sg.period_stderr_white_s)
            se = max(u.stderr, sg.period_stderr_white_s)  # never below its white figure
            if thermal is not None and np.isfinite(sg.temperature_c):
                # the correction's own error: the coefficient's, times the distance from
                # the reference temperature (s/day per K x K -> fractional -> s)
                dt = abs(sg.temperature_c - thermal.reference_c)
                se = float(np.hypot(se, thermal.coefficient_u.stderr * dt / SECONDS_PER_DAY
                                    * sg.period_s))
            if tb.referenced:
                se = float(np.hypot(se, tb.reference_stderr(
                    sg.pieces, period_weight_coefficients(sg.pieces))))
            sg.period_stderr_s = se
        if moved:
            _wander_between_segments(segs, seg_positions, notes, lambda sg: (
                segment_unseen_variance(sg.pieces, sg.period_stderr_white_s, sg.period_s,
                                        count_hz, undithered, model)))
            positions = _by_position(run, segs, seg_positions, predict, notes)
        iso = isochronism(segs) if sweep and not moved else None
        if sweep and moved:
            notes.append("a sweep in several positions: the isochronism is not fitted across "
                         "positions (the rate of each position is in the positions table)")
        for name, fit in (() if iso is None else
                          (("100 dE/E0", iso.e0), ("the paper's 100 dE/E", iso.paper))):
            if fit.scaled:
                notes.append(f"isochronism against {name}: the points scatter beyond their "
                             f"errors (chi2/dof {fit.chi2_dof:.3g}): a between-point scatter "
                             f"of {fit.between:.3g} s/day (the oscillator's wander between "
                             "segments, a bend of the curve) widens the slope's error; "
                             f"estimated from {fit.dof} degree(s) of freedom, a 95 % interval "
                             f"is {fit.coverage_95:.2f} times it"
                             + ("" if fit is not iso.e0 else
                                f"; each point's error holds it times "
                                f"{np.sqrt(fit.point_factor):.3g} (its variance times "
                                f"{fit.point_factor:.3g} for so few degrees of freedom)"))
            elif fit.errors_too_large:
                notes.append(f"isochronism against {name}: the points scatter far less than "
                             f"their errors (chi2/dof {fit.chi2_dof:.3g}, less than one fit in "
                             f"{round(1 / LOW_CHI2_P):d} would give by chance): their errors, "
                             "and the slope's, are likely upper bounds"
                             + ("" if undithered and not moved else
                                " (a noise model read from one segment serves every point)"))
    if not with_stability:
        stab = None
    return Analysis(run, ix, ch, iso, stab, filled, pred, notes, trend_ch, model, pu, tu,
                    readings, thermal, trend_ch.pieces, x, outliers, outlier_sigma, tb,
                    float(period_counter), positions, segs, period_unseen)


def _wander_between_segments(segs, positions: list[str], notes: list[str],
                             unseen) -> None:
    """Each segment's period_stderr_s with the wander between the segments of a position
    program, which no segment's own error holds (the oscillator's rate walks while the
    bench is turned): measured from the positions visited more than once where there are
    any, else bounded by ``unseen(segment)``, the T* variance (s^2) of the white FM the
    segment's own variances cannot exclude."""
    from sphbench.analysis.positions import between_segment_variance

    errors = np.array([s.period_stderr_s for s in segs])
    # a visit again is the same position at the same drive (a sweep in several positions
    # visits each at several energies, which differ by the isochronism, not by a wander)
    visits = [f"{p} {s.set_current_a:.6g}" for p, s in zip(positions, segs)]
    tau2, dof = between_segment_variance(np.array([s.period_s for s in segs]), errors, visits)
    if dof:
        # read from a few visits, tau^2 is as often low as high, and a low one under-quotes:
        # scaled as a noise level read from few taus is, by nu / (nu - 2) (the mean of
        # nu / chi2; at most MAX_LEVEL_FACTOR, which also serves one or two dof)
        factor = few_dof_factor(dof)
        for s in segs:
            s.period_stderr_s = float(np.sqrt(s.period_stderr_s**2 + factor * tau2))
        t = float(np.sqrt(tau2))
        notes.append(f"position program: the wander between segments, from the positions "
                     f"visited more than once ({dof} degree(s) of freedom), is "
                     f"{t * SECONDS_PER_DAY / segs[0].period_s:.3g} s/day ({t:.3g} s in T*), "
                     f"added to every segment's T* times {factor:.2g} (random effects, its "
                     "few degrees of freedom allowed for)")
        return
    for s in segs:
        v = unseen(s)
        if np.isfinite(v) and v > 0:
            s.period_stderr_s = float(np.sqrt(s.period_stderr_s**2 + v))
    notes.append("position program: no position is visited twice, so the wander between "
                 "segments is not measured; each segment's T* carries the largest white FM "
                 "its own variances allow (a rate walk slower than a segment shows in none "
                 "of them). Visit a position again (the first at the end: i-up,i-down,k-up,"
                 "i-up) to measure it")


def _by_position(run: RunData, segs, seg_positions: list[str], predict: bool,
                 notes: list[str]) -> PositionAnalysis:
    """The positions table of a position program, with the model's rates for a simulated
    run."""
    periods = None
    names = list(dict.fromkeys(seg_positions))
    if predict and run.attrs.get("sim_params"):
        try:
            periods = model_periods(json.loads(run.attrs["sim_params"]), names,
                                    float(np.median([sg.current_a for sg in segs])))
        except (ValueError, TypeError, AttributeError, KeyError):
            notes.append("sim_params is not the table of parameters sphbench writes: no "
                         "model prediction for the positions")
    out = by_position(segs, seg_positions, periods)
    notes.append(f"position program: {len(names)} positions, rates against "
                 f"{out.reference}; each position's segments from the settle after the "
                 "operator's confirmation of the turn")
    return out


SENSOR_LAG_NOTE_S = 100.0  # the lag (s) for which the note says what it does to kappa


def _floor(ch: Chronometry, tick: float, kind: str = "period") -> float:
    """The tick's floor of T* (``kind`` "period") or of the rate trend ("trend") of the fit
    ``ch``: the estimate's standard error with residuals of the rounding's own rms,
    tick / sqrt(12)."""
    q = tick / np.sqrt(12.0)
    if kind == "trend":
        if ch.trend_row is None:
            return 0.0
        return float(q * np.sqrt(max(ch.trend_row[1], 0.0)) * ch.trend_factor())
    return float(q / np.sqrt(ch.sxx)) if ch.sxx > 0 else 0.0


def _noise_of_residual(residuals, pieces, period) -> NoiseModel | None:
    """The noise model of a fit's residual: the stability of its longest piece."""
    j = max(range(len(pieces)), key=lambda k: pieces[k].t.size)
    if pieces[j].t.size < 16:
        return None
    x, _ = regular_phase(residuals[j], pieces[j].i)
    return noise_model(stability(x, period))


open_run = read_run  # the notebook's name for it: sphbench.analysis.pipeline.open_run(path)
