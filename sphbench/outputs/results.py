"""The results of an analysis as the documented JSON keys (docs/analysis.md): the one home
of the output schema, which the summary text, the report and the dashboard read."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sphbench.analysis.pipeline import Analysis


# the top-level keys of the JSON in the order they are written (docs/analysis.md lists them)
KEY_ORDER = ("file", "events", "fitted", "missed", "rejected", "pieces", "resets", "long_gaps",
             "duration_s", "headline", "period_s", "period_stderr_s", "period_stderr_white_s",
             "period_stderr_unseen_fm_s", "frequency_hz", "period_counter_s", "timebase",
             "positions", "error_s_per_day", "periods_s", "rate_trend_s_per_day_per_day",
             "rate_trend_stderr", "rate_trend_stderr_white", "outliers", "noise",
             "rate_definition", "in_progress", "status", "temperature", "isochronism", "adev",
             "stability", "events_log", "notes")


def to_json(a: Analysis) -> dict:
    """The analysis as the documented JSON keys: each stage's own part, in KEY_ORDER."""
    parts: dict = {}
    parts.update(a.notes_stage.json(a.run))
    parts.update(a.indexing.json(a.run))
    parts.update(a.timebase_stage.json(a.period_u))
    parts.update(a.chronometry_stage.json())
    parts.update(a.segments_stage.json())
    parts.update(a.uncertainty_stage.json(a.chrono))
    parts.update(a.thermal_stage.json(a.run, a.segments_stage.stepped))
    parts.update(a.points_stage.json())
    missing = set(KEY_ORDER) ^ set(parts)
    if missing:
        raise AssertionError(f"the stages' JSON keys differ from KEY_ORDER: {sorted(missing)}")
    return {k: parts[k] for k in KEY_ORDER}


def clean_json(obj):
    """JSON-safe: NaN and infinities become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    return obj

