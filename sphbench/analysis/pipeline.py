"""``sphbench analyze``'s pipeline: a run file (or a run in memory) through the named stages
of ``sphbench.analysis.stages``, into an :class:`Analysis` built from their results.

The stages' results own their JSON and their summary lines; ``sphbench.outputs.results``
assembles the JSON, ``sphbench.outputs.summary`` the text."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sphbench.analysis.outliers import OUTLIER_SIGMA
from sphbench.analysis.stages.chronometry import ChronometryStage, chronometry_stage
from sphbench.analysis.stages.indexing import IndexingStage, index_stage, outlier_stage
from sphbench.analysis.stages.notes import NotesStage, run_notes
from sphbench.analysis.stages.points import PointsStage, points_stage
from sphbench.analysis.stages.segments import SegmentsStage, segments_stage
from sphbench.analysis.stages.thermal import ThermalStage, thermal_stage
from sphbench.analysis.stages.timebase import TimebaseStage, timebase_stage
from sphbench.analysis.stages.uncertainty import UncertaintyStage, uncertainty_stage
from sphbench.runfile import RunData, read_run

# the units of the frames' columns (DataFrame.attrs["units"])
FRAME_UNITS = {"piece": "", "cycle": "cycles from the piece's first passage",
               "time_s": "s (time base's) from the piece's first passage",
               "residual_s": "s (t_i - T* i - C)", "error_s_per_day": "s/day (e_i, + = slow)"}


@dataclass(repr=False)
class Analysis:
    """Everything ``sphbench analyze`` computed for one run (SI units; rates in s/day): the
    run as read (``run``, :class:`~sphbench.runfile.RunData`) and each stage's result, in
    the order they run (sphbench.analysis.stages).

    The properties name what a reader wants of them: ``indexed`` the cycle numbers and what
    indexing decided; ``timebase``; ``chrono`` the whole run's fit (T* = ``chrono.period``
    s, residuals, e_i) and ``period_counter`` T* in counter seconds; ``trend`` the part the
    rate trend and the stability describe (a sweep's steady segment, else ``chrono``);
    ``segments``; ``stability``, ``noise`` (the power-law noise model), ``period_u`` and
    ``trend_u`` (the uncertainties it gives, with their basis), ``phase`` (the time error x_i
    at tau0 = ``trend.period``, the stability's input); ``thermal``; ``iso`` (a sweep's
    isochronism), ``positions`` (a position program's table); ``notes`` what a reader must
    know. :meth:`errors_frame`, :meth:`residuals_frame` and :meth:`stability_frame` give
    the series as pandas DataFrames.
    """

    run: RunData
    indexing: IndexingStage
    timebase_stage: TimebaseStage
    chronometry_stage: ChronometryStage
    segments_stage: SegmentsStage
    uncertainty_stage: UncertaintyStage
    thermal_stage: ThermalStage
    points_stage: PointsStage
    notes_stage: NotesStage

    # what each stage found, by name ---------------------------------------------------------
    @property
    def indexed(self):
        return self.indexing.indexed

    @property
    def outliers(self):
        return self.indexing.outliers

    @property
    def outlier_sigma(self) -> float:
        return self.indexing.outlier_sigma

    @property
    def timebase(self):
        return self.timebase_stage.timebase

    @property
    def chrono(self):
        return self.chronometry_stage.chrono

    @property
    def period_counter(self) -> float:
        return self.chronometry_stage.period_counter

    @property
    def trend(self):
        return self.segments_stage.trend

    @property
    def segments(self):
        return self.segments_stage.segments

    @property
    def prediction(self):
        return self.segments_stage.prediction

    @property
    def stability(self):
        return self.uncertainty_stage.stability

    @property
    def filled(self) -> int:
        return self.uncertainty_stage.filled

    @property
    def phase(self):
        return self.uncertainty_stage.phase

    @property
    def noise(self):
        return self.uncertainty_stage.noise

    @property
    def period_u(self):
        return self.uncertainty_stage.period_u

    @property
    def trend_u(self):
        return self.uncertainty_stage.trend_u

    @property
    def period_unseen_fm(self) -> float:
        return self.uncertainty_stage.period_unseen_fm

    @property
    def readings(self):
        return self.thermal_stage.readings

    @property
    def thermal(self):
        return self.thermal_stage.thermal

    @property
    def thermal_pieces(self):
        return self.thermal_stage.pieces

    @property
    def iso(self):
        return self.points_stage.iso

    @property
    def positions(self):
        return self.points_stage.positions

    @property
    def notes(self) -> list[str]:
        return self.notes_stage.notes

    # frames -----------------------------------------------------------------------------------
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
        out = pd.concat(rows, ignore_index=True)
        out.attrs["units"] = {k: v for k, v in FRAME_UNITS.items() if k in out.columns}
        return out

    def errors_frame(self):
        """The time errors e_i (s/day) against time (s from the piece's first passage, as
        ``residuals_frame``), the data of fig. 29."""
        f = self.residuals_frame()[["piece", "cycle", "time_s", "error_s_per_day"]]
        f.attrs["units"] = {k: v for k, v in FRAME_UNITS.items() if k in f.columns}
        return f

    def __repr__(self) -> str:
        """A few lines a notebook shows: the run, T* with its uncertainty, the rate trend."""
        ch = self.chrono
        lines = [f"Analysis of {Path(str(self.run.path)).name}: {ch.n} passages fitted over "
                 f"{ch.duration / 3600:.3f} h, time base {self.timebase.source}",
                 f"  T* = {ch.period * 1e3:.7f} ms +- {self.period_u.stderr * 1e9:.2f} ns"
                 + (" (one fit across the steps)" if self.segments else ""),
                 f"  rate trend {self.trend.rate_trend:+.4f} +- "
                 f"{self.trend_u.stderr if self.trend_u else float('nan'):.4f} s/day per day"]
        head = self.segments_stage.json()["headline"]
        if head is not None:  # a run with steps: its steady step first, as the summary
            lines.insert(1, f"  T* = {head['period_s'] * 1e3:.7f} ms +- "
                            f"{head['period_stderr_s'] * 1e9:.2f} ns of {head['scope']}")
        if self.notes:
            lines.append(f"  {len(self.notes)} note(s): .notes")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        import html

        rows = "".join(f"<tr><td>{html.escape(line.strip())}</td></tr>"
                       for line in repr(self).splitlines())
        return f"<table>{rows}</table>"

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
    return analyze_data(read_run(path, host_times=False), settle_s, with_stability, predict, outlier_sigma,
                        sensor_lag_s)


def analyze_data(run: RunData, settle_s: float | None = None, with_stability: bool = True,
                 predict: bool = True, outlier_sigma: float = OUTLIER_SIGMA,
                 sensor_lag_s: float | None = None) -> Analysis:
    """The analysis of a run already in memory (a file read, or a run of known truth built
    by sphbench.sim.twins.truth for the calibration): the stages in their order.

    ``settle_s`` overrides each segment's settle time (s); ``with_stability`` False leaves
    the deviations out of the result (the uncertainties still use them); ``predict`` the
    model's prediction of a simulated sweep or program; ``outlier_sigma`` the displaced
    passages' threshold (robust standard deviations); ``sensor_lag_s`` a lag of the
    temperature sensor behind the springs measured apart (s)."""
    notes = run_notes(run)
    indexing = index_stage(run)
    notes += indexing.notes
    # the time base first: every fit below is in its seconds (reference seconds with a PPS)
    tb = timebase_stage(run)
    notes += tb.notes
    indexing = outlier_stage(indexing, run.frequency_hz, outlier_sigma)
    notes += indexing.outlier_notes
    chrono = chronometry_stage(indexing.indexed, run.frequency_hz, tb.timebase)
    seg = segments_stage(run, indexing.indexed, chrono.chrono, tb.timebase, settle_s, predict)
    notes += seg.notes
    unc = uncertainty_stage(chrono.chrono, seg.trend, tb.timebase, run.frequency_hz,
                            seg.stepped, seg.moved)
    notes += unc.notes
    thermal = thermal_stage(run, seg.trend, seg.trend_sessions, unc.noise, unc.trend_u,
                            sensor_lag_s)
    notes += thermal.notes
    points = points_stage(run, seg, tb.timebase, unc.noise, unc.undithered, unc.dither,
                          unc.count_hz, thermal.thermal, predict)
    notes += points.notes
    if not with_stability:
        unc = replace(unc, stability=None)
    return Analysis(run=run, indexing=indexing, timebase_stage=tb, chronometry_stage=chrono,
                    segments_stage=seg, uncertainty_stage=unc, thermal_stage=thermal,
                    points_stage=points, notes_stage=NotesStage(notes))


open_run = read_run  # the notebook's name for it: sphbench.analysis.pipeline.open_run(path)
