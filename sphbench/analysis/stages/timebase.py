"""Stage 2: the time base every fit is in: the counter against the 1 PPS reference
(``gps-pps``), or the DS3231 alone (``ds3231``) with its datasheet systematic."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sphbench.analysis.estimates import Uncertainty
from sphbench.analysis.timebase import Timebase, fit_timebase
from sphbench.ground.quantities import SECONDS_PER_DAY
from sphbench.ground.text import num
from sphbench.runfile import RunData


@dataclass
class TimebaseStage:
    timebase: Timebase

    @property
    def notes(self) -> list[str]:
        return list(self.timebase.notes)

    def json(self, period_u: Uncertainty | None) -> dict:
        """The ``timebase`` key; ``period_u`` (T*'s uncertainty) for the part of it that is
        the time base's own."""
        tb = self.timebase

        def fin(v):
            return float(v) if v is not None and math.isfinite(v) else None

        out = {"source": tb.source, "offset_ppm": fin(tb.offset_ppm),
               "offset_stderr_ppm": fin(tb.offset_u_ppm),
               "drift_ppm_per_day": fin(tb.drift_ppm_per_day),
               "drift_stderr_ppm_per_day": fin(tb.drift_u_ppm_per_day),
               "edges": tb.edges, "missing_edges": tb.missing_edges,
               "largest_gap_s": tb.largest_gap_s, "glitches": tb.glitches,
               "glitch_ticks": tb.glitch_ticks[:100], "residual_rms_s": fin(tb.rms_s),
               "adev": [{"tau_s": t, "adev": d} for t, d in tb.adev],
               "systematic_ppm": tb.systematic_ppm,
               "systematic_s_per_day": (None if tb.systematic_ppm is None
                                        else tb.systematic_ppm * 1e-6 * SECONDS_PER_DAY),
               "period_reference_stderr_s": (math.sqrt(period_u.parts.get("reference", 0.0))
                                             if period_u else None)}
        if tb.referenced:
            m = max(tb.maps.values(), key=lambda q: q.span_s)
            t0 = m.origin_tick / tb.frequency_hz
            mid, y = m.windowed_offset()
            out["frequency_ppm"] = [{"time_s": float(t0 + t), "offset_ppm": float(1e6 * v)}
                                    for t, v in zip(mid, y)]
        return {"timebase": out}

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        """What the seconds of every figure are: the PPS's (SI) or the DS3231's."""
        tb = j.get("timebase")
        if not tb:
            return []
        if tb["source"] != "gps-pps":
            return [f"time base      the DS3231 alone (no 1 PPS reference): every rate is "
                    f"relative to it, within its datasheet's +-{num(tb['systematic_ppm'], 'g')} "
                    f"ppm (+-{num(tb['systematic_s_per_day'], '.2f')} s/day), a systematic not "
                    "in the uncertainties"]
        drift = ("" if tb.get("drift_ppm_per_day") is None else
                 f" (drift {num(tb['drift_ppm_per_day'], '+.4f')} +- "
                 f"{num(tb['drift_stderr_ppm_per_day'], '.4f')} ppm/day)")
        return [f"time base      GPS 1 PPS: the counter {num(tb['offset_ppm'], '+.4f')} +- "
                f"{num(tb['offset_stderr_ppm'], '.4f')} ppm{drift}, {tb['edges']} edges, "
                f"{tb['missing_edges']} missing (largest gap {num(tb['largest_gap_s'], '.0f')} "
                f"s), {tb['glitches']} glitch(es)",
                f"               times in reference seconds; in counter seconds T* would be "
                f"{num(j.get('period_counter_s'), '.7f', 1e3)} ms"]


def timebase_stage(run: RunData) -> TimebaseStage:
    """The run's time base, from its /reference edges (the DS3231 alone without them)."""
    return TimebaseStage(fit_timebase(run.reference, run.session, run.frequency_hz,
                                      passage_ticks=run.ticks))
