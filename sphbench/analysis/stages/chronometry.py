"""Stage 3: the whole run's fit: T* (in the time base's seconds), e_i, the periods of one
cycle, and T* in the counter's own seconds beside."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sphbench.analysis._chronometry import moments
from sphbench.analysis.chronometry import (
    Chronometry,
    chronometry,
    fit_shared_period,
    piece_coordinates,
)
from sphbench.analysis.indexing import Indexed
from sphbench.analysis.timebase import Timebase
from sphbench.ground.text import num


@dataclass
class ChronometryStage:
    chrono: Chronometry
    period_counter: float  # T* in counter seconds (s), before the time base

    def json(self) -> dict:
        ch = self.chrono
        return {
            "fitted": int(ch.n), "duration_s": ch.duration, "period_s": ch.period,
            "period_stderr_white_s": ch.period_stderr, "frequency_hz": 1.0 / ch.period,
            "period_counter_s": (self.period_counter if math.isfinite(self.period_counter)
                                 else ch.period),
            "error_s_per_day": dict(zip(("min", "max"), ch.error_range())),
            "periods_s": _stats(ch.periods),
        }

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        head = j.get("headline")
        if head:  # a sweep or a program: its steady step first, the fit across steps said so
            return [
                f"duration       {num(j['duration_s'], '.4f', 1 / 3600)} h of fitted time",
                f"period T*      {num(head['period_s'], '.7f', 1e3)} ms +- "
                f"{num(head['period_stderr_s'], '.2f', 1e9)} ns   "
                f"({num(head['frequency_hz'], '.7f')} Hz) of {head['scope']}; each step's "
                "in the table below",
                f"time error e_i {num(head['error_s_per_day']['min'], '+.3f')} to "
                f"{num(head['error_s_per_day']['max'], '+.3f')} s/day, "
                f"{head['scope'].split(' (')[0]}",
                f"across steps   one fit across every step (not one period): T* "
                f"{num(j['period_s'], '.7f', 1e3)} ms +- {num(j['period_stderr_s'], '.2f', 1e9)} ns, "
                f"e_i {num(j['error_s_per_day']['min'], '+.3f')} to "
                f"{num(j['error_s_per_day']['max'], '+.3f')} s/day",
            ]
        return [
            f"duration       {num(j['duration_s'], '.4f', 1 / 3600)} h of fitted time",
            f"period T*      {num(j['period_s'], '.7f', 1e3)} ms +- "
            f"{num(j['period_stderr_s'], '.2f', 1e9)} ns   ({num(j['frequency_hz'], '.7f')} Hz; "
            f"white residuals would give +- {num(j.get('period_stderr_white_s'), '.2f', 1e9)} ns)",
            f"time error e_i {num(j['error_s_per_day']['min'], '+.3f')} to "
            f"{num(j['error_s_per_day']['max'], '+.3f')} s/day",
        ]

    @staticmethod
    def periods_lines(j: dict) -> list[str]:
        p = j["periods_s"]
        if not p:
            return []
        return [f"periods T_i    mean {num(p['mean'], '.5f', 1e3)} ms, std "
                f"{num(p['std'], '.2f', 1e6)} us, {num(p['min'], '.5f', 1e3)} to "
                f"{num(p['max'], '.5f', 1e3)} ms"]


def chronometry_stage(ix: Indexed, frequency_hz: float, tb: Timebase) -> ChronometryStage:
    """The whole fit of the pieces, in reference seconds where the time base has them."""
    ch = chronometry(ix, frequency_hz, tb)
    period_counter = ch.period
    if tb.referenced:  # the same fit in the counter's own seconds, kept beside
        period_counter = fit_shared_period(piece_coordinates(ix, frequency_hz))[0]
    return ChronometryStage(ch, float(period_counter))


def _stats(x) -> dict | None:
    if x.size == 0:
        return None
    mean, std, lo, hi = moments(x)
    return {"mean": mean, "std": std, "min": lo, "max": hi, "count": int(x.size)}
