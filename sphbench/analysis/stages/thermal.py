"""Stage 6: the rate against the lab's temperature (the DS3231's readings), the thermal
coefficient, and T*, e_i and the rate trend corrected to the run's mean temperature."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import Chronometry
from sphbench.analysis.estimates import Uncertainty
from sphbench.analysis.noise import NoiseModel
from sphbench.analysis.noise_choice import noise_model
from sphbench.analysis.stability import regular_phase, stability
from sphbench.analysis.temperature import (
    Readings,
    ThermalFit,
    corrected_trend,
    fit_thermal,
    readings_of,
)
from sphbench.ground.text import num
from sphbench.runfile import RunData
from sphbench.sim.model.thermal import ThermalParams

SENSOR_LAG_NOTE_S = 100.0  # the lag (s) for which the note says what it does to kappa


@dataclass
class ThermalStage:
    """``readings`` the temperatures of the pieces the fit uses (None without readings),
    ``thermal`` the fit (None where the readings do not determine one), ``pieces`` the
    pieces it describes."""

    readings: Readings | None
    thermal: ThermalFit | None
    pieces: list
    notes: list[str]

    def json(self, run: RunData, stepped: bool) -> dict:
        """The ``temperature`` key: null for a run without readings."""
        env = run.environment
        if env is None:
            return {"temperature": None}
        values = np.asarray(env["temperature_c"], dtype=float)
        good = values[np.isfinite(values)]
        if not good.size:
            return {"temperature": {
                "readings": 0, "bad_readings": int(values.size), "mean_c": None,
                "min_c": None, "max_c": None, "coefficient_s_per_day_per_k": None,
                "coefficient_stderr": None, "corrected_error_s_per_day": None}}
        out = {"readings": int(good.size), "bad_readings": int(values.size - good.size),
               "mean_c": float(good.mean()), "min_c": float(good.min()),
               "max_c": float(good.max()),
               "coefficient_s_per_day_per_k": None, "coefficient_stderr": None,
               "coefficient_stderr_white": None, "coefficient_basis": None, "reference_c": None,
               "corrected_period_s": None, "corrected_period_stderr_s": None,
               "corrected_error_s_per_day": None,
               "describes": ("the longest constant-drive segment after settling"
                             if stepped else "the whole run")}
        flat = run.attrs.get("sim_params")
        if flat:
            c = json.loads(flat).get("thermal.coefficient_per_k")
            if c is not None:
                out["model_coefficient_s_per_day_per_k"] = ThermalParams(
                    coefficient_per_k=float(c)).rate_coefficient()
        t = self.thermal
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
        return {"temperature": out}

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        tp = j.get("temperature")
        if not tp:
            return []
        if not tp.get("readings"):
            return [f"temperature    no usable reading ({tp['bad_readings']} unreadable)"]
        lines = [f"temperature    {num(tp['mean_c'], '.2f')} C mean, {num(tp['min_c'], '.2f')}"
                 f" to {num(tp['max_c'], '.2f')} C ({tp['readings']} readings"
                 + (f", {tp['bad_readings']} unreadable" if tp["bad_readings"] else "") + ")"]
        if tp.get("coefficient_s_per_day_per_k") is not None:
            model = tp.get("model_coefficient_s_per_day_per_k")
            lines.append(f"               thermal coefficient "
                         f"{num(tp['coefficient_s_per_day_per_k'], '+.3f')} +- "
                         f"{num(tp['coefficient_stderr'], '.3f')} s/day per K"
                         + (f" (model {model:+.3f})" if model is not None else "")
                         + f", of {tp['describes']}")
            ce = tp["corrected_error_s_per_day"]
            lines.append(f"               corrected to {num(tp['reference_c'], '.2f')} C: T* "
                         f"{num(tp['corrected_period_s'], '.7f', 1e3)} ms +- "
                         f"{num(tp['corrected_period_stderr_s'], '.2f', 1e9)} ns, e_i "
                         f"{num(ce['min'], '+.3f')} to {num(ce['max'], '+.3f')} s/day")
            if tp.get("corrected_rate_trend_s_per_day_per_day") is not None:
                lines.append(f"               rate trend corrected for temperature "
                             f"{num(tp['corrected_rate_trend_s_per_day_per_day'], '+.4f')} +- "
                             f"{num(tp['corrected_rate_trend_stderr'], '.4f')} s/day per day "
                             f"(uncorrected {num(j['rate_trend_s_per_day_per_day'], '+.4f')})")
            lines.append(f"               {tp['coefficient_basis']}")
        return lines


def thermal_stage(run: RunData, trend_ch: Chronometry, trend_sessions: list,
                  model: NoiseModel | None, trend_u: Uncertainty | None,
                  sensor_lag_s: float | None) -> ThermalStage:
    """The thermal fit of the steady part ``trend_ch``, with the run's noise ``model`` (else
    one from its own residual) and a sensor lag measured apart (``sensor_lag_s``, s)."""
    notes: list[str] = []
    if run.environment is None:
        return ThermalStage(None, None, trend_ch.pieces, notes)
    readings = readings_of(run, trend_ch.pieces, trend_sessions)
    # one noise model for the coefficient and the corrected T* too: the run's
    noise: Callable = (lambda *_: model) if model is not None else noise_of_residual
    thermal = fit_thermal(trend_ch.pieces, readings, trend_ch.duration, noise, sensor_lag_s)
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
    if thermal is not None and trend_u is not None:
        thermal.trend = corrected_trend(trend_ch.pieces, trend_ch.period, thermal,
                                        trend_ch.rate_trend, trend_u.stderr)
    return ThermalStage(readings, thermal, trend_ch.pieces, notes)


def noise_of_residual(residuals, pieces, period) -> NoiseModel | None:
    """The noise model of a fit's residual: the stability of its longest piece."""
    j = max(range(len(pieces)), key=lambda k: pieces[k].t.size)
    if pieces[j].t.size < 16:
        return None
    x, _ = regular_phase(residuals[j], pieces[j].i)
    return noise_model(stability(x, period))
