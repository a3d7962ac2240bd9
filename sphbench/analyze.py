"""``sphbench analyze``: the pipeline on one run file, from the file to an :class:`Analysis`.

The steps are in ``sphbench.analysis`` (indexing, chronometry, sweep, isochronism,
temperature, stability, uncertainty); the results as JSON in ``sphbench.results``, as text
in ``sphbench.summary``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphbench.analysis.chronometry import Chronometry, chronometry
from sphbench.analysis.indexing import LONG_GAP, Indexed, index_cycles
from sphbench.analysis.isochronism import Isochronism, isochronism, segment_fits
from sphbench.analysis.noise import NoiseModel, Uncertainty
from sphbench.analysis.stability import Stability, regular_phase, stability
from sphbench.analysis.sweep import correct_segments, is_sweep, predict_segments, steady_part
from sphbench.analysis.temperature import Readings, ThermalFit, fit_thermal, readings_of
from sphbench.analysis.uncertainty import (
    noise_model,
    period_uncertainty,
    pieces_uncertainty,
    trend_uncertainty,
)
from sphbench.errors import RunFileError
from sphbench.runfile import RunData, read_run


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
                predict: bool = True) -> Analysis:
    run = read_run(path)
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
    ch = chronometry(ix, run.frequency_hz)
    piece_session = [None if run.session is None else int(run.session[p.first_event])
                     for p in ix.pieces]
    iso = None
    pred = None
    trend_ch = ch  # what the rate trend and the stability describe
    trend_sessions = piece_session
    segments, drive = run.segments, run.drive
    if segments is not None and len(segments) > 1 and not is_sweep(segments["current_a"]):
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
        segs = segment_fits(ix, piece_session, run.frequency_hz, segments, drive, kt, settle)
        trend_ch, trend_note, trend_sessions = steady_part(ix, run, segs, settle)
        notes.append(trend_note)
        for s in segs:
            if s.compliance:
                notes.append(f"segment {s.index + 1} ({s.set_current_a * 1e3:g} mA) was in "
                             "compliance: the current was limited by the voltage limit")
        if predict and run.attrs.get("sim_params"):
            try:
                flat = json.loads(run.attrs["sim_params"])
                pred = predict_segments(flat, [s.current_a for s in segs])
            except (ValueError, TypeError, AttributeError, KeyError):
                notes.append("sim_params is not the table of parameters sphbench writes: no "
                             "model prediction")
    readings, thermal = None, None
    if run.environment is not None:
        readings = readings_of(run, trend_ch.pieces, trend_sessions)
        thermal = fit_thermal(trend_ch.pieces, readings, trend_ch.duration, _noise_of_residual)
        if thermal is None:
            notes.append("temperature: the readings do not determine a thermal coefficient "
                         "(fewer than 3, or the temperature stayed within one 0.25 C step)")
    if segments is not None and len(segments) > 1 and is_sweep(segments["current_a"]):
        if thermal is not None:
            correct_segments(segs, run, thermal)
            notes.append(f"sweep: each segment's T* is corrected to {thermal.reference_c:.2f} C "
                         f"with the fitted coefficient {thermal.coefficient:+.3f} s/day/K "
                         "before the isochronism fit")
        iso = isochronism(segs)
    tripped = drive.get("tripped") if drive is not None else None
    if tripped is not None and np.any(tripped):
        notes.append(f"drive in compliance in {int(np.count_nonzero(tripped))} of "
                     f"{tripped.size} readings: the voltage limit held the current down")
    stab, filled, model, pu, tu, x = None, 0, None, None, None, None
    longest = max(range(len(trend_ch.pieces)), key=lambda j: trend_ch.pieces[j].t.size)
    q = trend_ch.pieces[longest]
    if q.t.size >= 16:
        x, filled = regular_phase(trend_ch.residuals[longest], q.i)
        stab = stability(x, trend_ch.period)
        if filled:
            notes.append(f"stability: {filled} missed cycles filled by linear interpolation "
                         "in the longest piece")
        model = noise_model(stab)
        pu = period_uncertainty(ch.pieces, ch.period_stderr, model, ch.sxx)
        tu = trend_uncertainty(trend_ch, model)
        if iso is not None:
            notes.append("sweep: the whole run's T* and its uncertainty span the drive steps; "
                         "the noise model is the steady segment's. The per-segment T* are "
                         "in the isochronism points")
            for sg in iso.segments:
                u = pieces_uncertainty(sg.pieces, sg.period_s, sg.period_stderr_white_s)
                sg.period_stderr_s = u.stderr
            if pu.stderr < pu.white_stderr:
                # the steps themselves are in the residual: never quote less than their scatter
                pu.stderr = pu.white_stderr
                pu.basis = ("T* uncertainty: across the drive steps, the white-residual figure "
                            "(larger than the steady segment's noise model gives)")
    else:
        notes.append("too few passages for a stability analysis or a noise model: the "
                     "uncertainties assume white residuals")
    if not with_stability:
        stab = None
    return Analysis(run, ix, ch, iso, stab, filled, pred, notes, trend_ch, model, pu, tu,
                    readings, thermal, trend_ch.pieces, x)


def _noise_of_residual(residuals, pieces, period) -> NoiseModel | None:
    """The noise model of a fit's residual: the stability of its longest piece."""
    j = max(range(len(pieces)), key=lambda k: pieces[k].t.size)
    if pieces[j].t.size < 16:
        return None
    x, _ = regular_phase(residuals[j], pieces[j].i)
    return noise_model(stability(x, period))


open_run = read_run  # the notebook's name for it: sphbench.analyze.open_run(path)
