"""The results of an analysis as the documented JSON keys (docs/analysis.md): the one home
of the output schema, which the summary text, the report and the dashboard read."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np

from sphbench.analysis.noise import NOISE_NAMES
from sphbench.analysis.stability import Stability
from sphbench.sim.model.thermal import ThermalParams

if TYPE_CHECKING:
    from sphbench.analysis.pipeline import Analysis


def _positions_json(a: Analysis) -> dict | None:
    """A position program's table: each position's T* and rate against the reference, the
    differences of every pair, the largest, and the model's beside each."""
    pa = a.positions
    if pa is None:
        return None
    big = pa.largest
    return {
        "reference": pa.reference,
        "points": [{"position": q.name, "class": q.position_class, "segments": q.segments,
                    "period_s": q.period_s, "period_stderr_s": q.period_stderr_s,
                    "events": q.events, "rate_s_per_day": q.rate_s_per_day,
                    "rate_stderr_s_per_day": q.rate_stderr_s_per_day,
                    "model_rate_s_per_day": q.model_rate_s_per_day} for q in pa.points],
        "differences": [{"a": d.a, "b": d.b, "difference_s_per_day": d.difference_s_per_day,
                         "stderr_s_per_day": d.stderr_s_per_day,
                         "model_s_per_day": d.model_s_per_day} for d in pa.differences],
        "largest": None if big is None else {"a": big.a, "b": big.b,
                                              "difference_s_per_day": big.difference_s_per_day,
                                              "stderr_s_per_day": big.stderr_s_per_day},
    }


def _timebase_json(a: Analysis) -> dict | None:
    """The time base the fits are in: the counter against the 1 PPS reference
    (``gps-pps``), or the DS3231 alone (``ds3231``) with its datasheet systematic."""
    tb = a.timebase
    if tb is None:
        return None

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
                                    else tb.systematic_ppm * 1e-6 * 86400.0),
           "period_reference_stderr_s": (math.sqrt(a.period_u.parts.get("reference", 0.0))
                                         if a.period_u else None)}
    if tb.referenced:
        m = max(tb.maps.values(), key=lambda q: q.span_s)
        t0 = m.origin_tick / tb.frequency_hz
        mid, y = m.windowed_offset()
        out["frequency_ppm"] = [{"time_s": float(t0 + t), "offset_ppm": float(1e6 * v)}
                                for t, v in zip(mid, y)]
    return out


def to_json(a: Analysis) -> dict:
    ch, ix = a.chrono, a.indexed
    out = {
        "file": str(a.run.path),
        "events": int(a.run.ticks.size),
        "fitted": int(ch.n),
        "missed": int(ix.missed),
        "rejected": int(ix.rejected),
        "pieces": len(ix.pieces),
        "resets": int(ix.resets),
        "long_gaps": int(ix.long_gaps),
        "duration_s": ch.duration,
        "period_s": ch.period,
        "period_stderr_s": a.period_u.stderr if a.period_u else ch.period_stderr,
        "period_stderr_white_s": ch.period_stderr,
        "period_stderr_unseen_fm_s": (a.period_unseen_fm if math.isfinite(a.period_unseen_fm)
                                      else None),
        "frequency_hz": 1.0 / ch.period,
        "period_counter_s": a.period_counter if math.isfinite(a.period_counter) else ch.period,
        "timebase": _timebase_json(a),
        "positions": _positions_json(a),
        "error_s_per_day": {"min": float(min(e.min() for e in ch.errors_s_per_day)),
                            "max": float(max(e.max() for e in ch.errors_s_per_day))},
        "periods_s": _stats(ch.periods),
        "rate_trend_s_per_day_per_day": (a.trend or ch).rate_trend,
        "rate_trend_stderr": a.trend_u.stderr if a.trend_u else (a.trend or ch).rate_trend_stderr,
        "rate_trend_stderr_white": (a.trend or ch).rate_trend_stderr,
        "outliers": _outliers_json(a),
        "noise": _noise_json(a),
        "rate_definition": "rho = 86400 (T - T0) / T, s/day, positive when T is longer",
        "in_progress": bool(a.run.in_progress),
        "status": a.run.attrs.get("status"),
        "temperature": _temperature_json(a),
        "isochronism": None,
        "adev": None,
        "stability": None,
        "events_log": _event_counts(a.run.events),
        "notes": a.notes,
    }
    if a.iso is not None:
        out["isochronism"] = {
            "slope_s_per_day_per_percent": a.iso.paper.slope,
            "slope_stderr": a.iso.paper.slope_stderr,
            "residual_rms_s_per_day": a.iso.paper.residual_rms,
            "slope_e0_s_per_day_per_percent": a.iso.e0.slope,
            "slope_e0_stderr": a.iso.e0.slope_stderr,
            "residual_e0_rms_s_per_day": a.iso.e0.residual_rms,
            "headline": "slope_e0_s_per_day_per_percent",
            "chi2_dof": a.iso.paper.chi2_dof,
            "chi2_dof_e0": a.iso.e0.chi2_dof,
            "slope_stderr_scaled": a.iso.paper.scaled,
            "slope_e0_stderr_scaled": a.iso.e0.scaled,
            "intercept_e0_s_per_day": a.iso.e0.intercept,
            "intercept_s_per_day": a.iso.paper.intercept,
            "between_point_e0_s_per_day": a.iso.e0.between,
            "between_point_s_per_day": a.iso.paper.between,
            "between_point_factor_e0": a.iso.e0.point_factor,
            "coverage_95_e0": a.iso.e0.coverage_95,
            "coverage_95": a.iso.paper.coverage_95,
            "dof_e0": a.iso.e0.dof,
            "dof": a.iso.paper.dof,
            "fitted": "off_nominal" if a.iso.off_nominal else "all",
            "points": [{"current_a": s.current_a, "set_current_a": s.set_current_a,
                        "energy_percent": s.energy_percent,
                        "energy_percent_e0": s.energy_percent_e0,
                        "rate_s_per_day": s.rate_s_per_day,
                        "rate_stderr_s_per_day": float(err),
                        "period_s": s.period_s, "period_stderr_s": s.period_stderr_s,
                        "period_stderr_white_s": s.period_stderr_white_s,
                        "events": s.events, "nominal": bool(s.nominal),
                        "temperature_c": s.temperature_c,
                        "period_uncorrected_s": s.period_uncorrected_s,
                        "compliance": bool(s.compliance)}
                       for s, err in zip(a.iso.segments, a.iso.rate_stderr)],
            "model": a.prediction,
        }
    if a.stability is not None:
        st = a.stability
        ad, md = st.adev, st.mdev
        keep = np.isfinite(ad.value)  # the `adev` key keeps its taus: where ADEV exists
        out["adev"] = {"tau_s": st.tau[keep].tolist(), "adev": ad.value[keep].tolist(),
                       "adev_lo": ad.lo[keep].tolist(), "adev_hi": ad.hi[keep].tolist(),
                       "mdev": md.value[keep].tolist(), "mdev_lo": md.lo[keep].tolist(),
                       "mdev_hi": md.hi[keep].tolist(), "filled": a.filled}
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
            "filled": a.filled,
        }
    return out


def _temperature_json(a: Analysis) -> dict | None:
    """The ``temperature`` key: null for a run without readings."""
    env = a.run.environment
    if env is None:
        return None
    values = np.asarray(env["temperature_c"], dtype=float)
    good = values[np.isfinite(values)]
    if not good.size:
        return {"readings": 0, "bad_readings": int(values.size), "mean_c": None,
                "min_c": None, "max_c": None, "coefficient_s_per_day_per_k": None,
                "coefficient_stderr": None, "corrected_error_s_per_day": None}
    out = {"readings": int(good.size), "bad_readings": int(values.size - good.size),
           "mean_c": float(good.mean()), "min_c": float(good.min()), "max_c": float(good.max()),
           "coefficient_s_per_day_per_k": None, "coefficient_stderr": None,
           "coefficient_stderr_white": None, "coefficient_basis": None, "reference_c": None,
           "corrected_period_s": None, "corrected_period_stderr_s": None,
           "corrected_error_s_per_day": None,
           "describes": ("the longest constant-drive segment after settling"
                         if a.segments else "the whole run")}
    flat = a.run.attrs.get("sim_params")
    if flat:
        c = json.loads(flat).get("thermal.coefficient_per_k")
        if c is not None:
            out["model_coefficient_s_per_day_per_k"] = ThermalParams(
                coefficient_per_k=float(c)).rate_coefficient()
    t = a.thermal
    if t is not None:
        out.update({
            "coefficient_s_per_day_per_k": t.coefficient,
            "coefficient_stderr": t.coefficient_u.stderr,
            "coefficient_stderr_white": t.coefficient_u.white_stderr,
            "coefficient_basis": t.coefficient_u.basis,
            "reference_c": t.reference_c,
            "sensor_lag_s": t.lag_s,
            "lag_bias_percent_per_100_s": (100.0 * 100.0 * t.lag_bias_per_s
                                           if np.isfinite(t.lag_bias_per_s) else None),
            "corrected_rate_trend_s_per_day_per_day": t.trend[0] if t.trend else None,
            "corrected_rate_trend_stderr": t.trend[1] if t.trend else None,
            "corrected_period_s": t.period_s,
            "corrected_period_stderr_s": t.period_u.stderr,
            "corrected_error_s_per_day": {
                "min": float(min(e.min() for e in t.errors_s_per_day)),
                "max": float(max(e.max() for e in t.errors_s_per_day))},
        })
    return out


OUTLIERS_LISTED = 100


def _outliers_json(a: Analysis) -> dict:
    """The ``outliers`` key: the passages left out of the fits as displaced (the first
    OUTLIERS_LISTED of them listed)."""
    found = a.outliers or []
    return {"count": len(found), "sigma": a.outlier_sigma,
            "statistic": "displacement from the line through the two neighbours, in robust "
                         "standard deviations (1.4826 MAD)",
            "list": [{"piece": o.piece, "cycle": o.cycle, "time_s": o.time_s,
                      "displacement_s": o.displacement_s} for o in found[:OUTLIERS_LISTED]]}


def _noise_json(a: Analysis) -> dict | None:
    if a.noise is None:
        return None
    n = a.noise
    st = a.stability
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
        "dominant_at_longest_tau": _dominant(st),
        "period": {"dominant": a.period_u.dominant, "basis": a.period_u.basis,
                   "variance_parts_s2": a.period_u.parts},
        "rate_trend": {"dominant": a.trend_u.dominant, "basis": a.trend_u.basis,
                       "variance_parts": a.trend_u.parts},
    }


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


def _stats(x: np.ndarray) -> dict | None:
    from sphbench.analysis._chronometry import moments

    if x.size == 0:
        return None
    mean, std, lo, hi = moments(x)
    return {"mean": mean, "std": std, "min": lo, "max": hi, "count": int(x.size)}


def _event_counts(events) -> dict:
    out: dict[str, int] = {}
    for _, _, kind, _ in events:
        out[kind] = out.get(kind, 0) + 1
    return out


def clean_json(obj):
    """JSON-safe: NaN and infinities become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    return obj

