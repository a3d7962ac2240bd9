"""Stage 4: a sweep's or a position program's segments (each one's T* after its settle), and
the part of the run that the rate trend and the stability describe: the whole run at one
drive, else the longest constant-drive segment after settling."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import Chronometry
from sphbench.analysis.indexing import Indexed
from sphbench.analysis.isochronism import SegmentResult, segment_fits
from sphbench.analysis.sweep import is_sweep, predict_segments, steady_part
from sphbench.analysis.timebase import Timebase
from sphbench.ground.errors import RunFileError
from sphbench.ground.text import num
from sphbench.runfile import RunData


@dataclass
class SegmentsStage:
    """``segments`` the fitted segments (None for a run at one drive, or one whose segments
    are a resumed run's); ``trend`` the fit the rate trend and the stability describe, with
    the counter sessions of its pieces; ``positions`` each segment's position; ``moved`` a
    position program; ``sweep`` an isochronism sweep; ``prediction`` the model's periods of a
    simulated sweep's segments."""

    segments: list[SegmentResult] | None
    trend: Chronometry
    trend_sessions: list[int | None]
    positions: list[str]
    moved: bool
    sweep: bool
    prediction: list[dict] | None
    notes: list[str]

    @property
    def stepped(self) -> bool:
        """A sweep or a position program: fitted segment by segment."""
        return self.segments is not None

    def json(self) -> dict:
        out = {"rate_trend_s_per_day_per_day": self.trend.rate_trend,
               "rate_trend_stderr_white": self.trend.rate_trend_stderr, "headline": None}
        if self.stepped and self.segments:
            # the headline of a run with steps is its steady step's, never a fit across them
            from sphbench.analysis.sweep import segment_label, steady_segment

            sg = steady_segment(self.segments)
            lo, hi = self.trend.error_range()
            out["headline"] = {
                "scope": f"segment {sg.index + 1} ({segment_label(sg, self.positions)}), the "
                         "steady one", "segment": sg.index + 1,
                "period_s": sg.period_s, "period_stderr_s": sg.period_stderr_s,
                "frequency_hz": 1.0 / sg.period_s if sg.period_s else None,
                "error_s_per_day": {"min": lo, "max": hi}}
        return out

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        head = j.get("headline")
        scope = f", {head['scope'].split(',')[0].split(' (')[0]}" if head else ""
        return [f"rate trend     {num(j['rate_trend_s_per_day_per_day'], '+.4f')} +- "
                f"{num(j['rate_trend_stderr'], '.4f')} s/day per day{scope} (white residuals: +- "
                f"{num(j.get('rate_trend_stderr_white'), '.4f')})"]


def segments_stage(run: RunData, ix: Indexed, ch: Chronometry, tb: Timebase,
                   settle_s: float | None, predict: bool) -> SegmentsStage:
    notes: list[str] = []
    piece_session = [None if run.session is None else int(run.session[p.first_event])
                     for p in ix.pieces]
    pred = None
    trend_ch, trend_sessions = ch, piece_session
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
            raise RunFileError(f"{run.path}: /drive has no torque_constant_nm_per_a attribute; "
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
    sweep = segments is not None and len(segments) > 1 and is_sweep(segments["current_a"])
    return SegmentsStage(segs, trend_ch, trend_sessions, seg_positions, moved, sweep, pred,
                         notes)
