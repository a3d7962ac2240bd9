"""Stage 1: the cycle numbers of the passages and the displaced passages left out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.analysis.indexing import LONG_GAP, Indexed, index_cycles
from sphbench.analysis.outliers import Outlier, reject_outliers
from sphbench.runfile import RunData

OUTLIERS_LISTED = 100  # the first outliers listed in the JSON


@dataclass
class IndexingStage:
    """``indexed`` before and after the outliers are left out (``indexed`` is after), the
    outliers themselves and the threshold, and the notes of both steps."""

    raw: Indexed
    indexed: Indexed
    outliers: list[Outlier]
    outlier_sigma: float
    notes: list[str]
    outlier_notes: list[str]

    def json(self, run: RunData) -> dict:
        ix, found = self.indexed, self.outliers
        return {
            "events": int(run.ticks.size), "missed": int(ix.missed),
            "rejected": int(ix.rejected), "pieces": len(ix.pieces), "resets": int(ix.resets),
            "long_gaps": int(ix.long_gaps),
            "outliers": {
                "count": len(found), "sigma": self.outlier_sigma,
                "statistic": "displacement from the line through the two neighbours, in "
                             "robust standard deviations (1.4826 MAD)",
                "list": [{"piece": o.piece, "cycle": o.cycle, "time_s": o.time_s,
                          "displacement_s": o.displacement_s} for o in found[:OUTLIERS_LISTED]]},
        }

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        return [f"passages       {j['events']} ({j['fitted']} fitted, {j['missed']} missed, "
                f"{j['rejected']} rejected, {j['pieces']} piece(s): {j['resets']} reset(s), "
                f"{j['long_gaps']} long gap(s))"]

    @staticmethod
    def outlier_lines(j: dict) -> list[str]:
        out = j.get("outliers") or {}
        if not out.get("count"):
            return []
        big = max(out["list"], key=lambda o: abs(o["displacement_s"]))
        return [f"outliers       {out['count']} passage(s) displaced beyond "
                f"{out['sigma']:g} robust sigma, left out of the fits (largest "
                f"{big['displacement_s'] * 1e3:+.3f} ms, cycle {big['cycle']} of piece "
                f"{big['piece'] + 1})"]


def index_stage(run: RunData) -> IndexingStage:
    """The cycle numbers of every passage; the notes on long gaps and ticks out of order
    (the outliers follow the time base: :func:`outlier_stage`)."""
    notes: list[str] = []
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
    return IndexingStage(ix, ix, [], 0.0, notes, [])


def outlier_stage(stage: IndexingStage, frequency_hz: float, sigma: float) -> IndexingStage:
    """``stage`` with its displaced passages left out of the pieces."""
    ix, outliers = reject_outliers(stage.raw, frequency_hz, sigma)
    notes = []
    if outliers:
        worst = max(outliers, key=lambda o: abs(o.displacement_s))
        notes.append(f"{len(outliers)} outlier(s) left out of the fits: passages displaced from "
                     f"their neighbours by more than {sigma:g} robust standard "
                     f"deviations (the largest {worst.displacement_s * 1e3:+.3f} ms at "
                     f"{worst.time_s:.1f} s of piece {worst.piece + 1}; --outlier-sigma "
                     "changes the threshold)")
    return IndexingStage(stage.raw, ix, outliers, sigma, stage.notes, notes)
