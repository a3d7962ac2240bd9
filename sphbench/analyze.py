"""``sphbench analyze``: the whole pipeline on one run file, and its outputs."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphbench.analysis.chronometry import Chronometry, chronometry
from sphbench.analysis.indexing import Indexed, Piece, index_cycles
from sphbench.analysis.isochronism import Isochronism, isochronism, segment_fits
from sphbench.analysis.noise import NOISE_NAMES, NoiseModel, Uncertainty
from sphbench.analysis.stability import Stability, regular_phase, stability
from sphbench.analysis.temperature import (
    Readings,
    ThermalFit,
    fit_thermal,
    mean_temperature,
    readings_for_pieces,
)
from sphbench.analysis.uncertainty import (
    noise_model,
    period_uncertainty,
    pieces_uncertainty,
    trend_uncertainty,
)
from sphbench.errors import AnalysisError, RunFileError
from sphbench.runfile import RunData, read_run
from sphbench.sim.model.quantities import SECONDS_PER_DAY, daily_rate
from sphbench.sim.model.thermal import ThermalParams


@dataclass
class Analysis:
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
        trend_ch, trend_note, trend_sessions = _steady_part(ix, run, segs, settle)
        notes.append(trend_note)
        for s in segs:
            if s.compliance:
                notes.append(f"segment {s.index + 1} ({s.set_current_a * 1e3:g} mA) was in "
                             "compliance: the current was limited by the voltage limit")
        if predict and run.attrs.get("sim_params"):
            pred = predict_segments(json.loads(run.attrs["sim_params"]),
                                    [s.current_a for s in segs])
    readings, thermal = None, None
    if run.environment is not None:
        env = run.environment
        readings = readings_for_pieces(trend_ch.pieces, trend_sessions, env["ticks"],
                                       env["temperature_c"], env.get("session"),
                                       run.frequency_hz)
        thermal = fit_thermal(trend_ch.pieces, readings, trend_ch.duration, _noise_of_residual)
        if thermal is None:
            notes.append("temperature: the readings do not determine a thermal coefficient "
                         "(fewer than 3, or the temperature stayed within one 0.25 C step)")
    if segments is not None and len(segments) > 1 and is_sweep(segments["current_a"]):
        if thermal is not None:
            _correct_segments(segs, run, thermal)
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


def _correct_segments(segs, run: RunData, thermal: ThermalFit) -> None:
    """Each segment's T* referred to the thermal fit's reference temperature: the period
    at the segment's mean temperature theta_s, divided by 1 + kappa (theta_s - theta_ref)."""
    env = run.environment
    table = run.segments
    kappa = thermal.coefficient / SECONDS_PER_DAY
    for sg in segs:
        sess = None if table.get("session") is None else int(table["session"][sg.index])
        rd = readings_for_pieces(sg.pieces, [sess] * len(sg.pieces), env["ticks"],
                                 env["temperature_c"], env.get("session"), run.frequency_hz)
        theta = mean_temperature(sg.pieces, rd)
        sg.temperature_c = theta
        if np.isfinite(theta):
            sg.period_uncorrected_s = sg.period_s
            sg.period_s = sg.period_s / (1.0 + kappa * (theta - thermal.reference_c))


def _steady_part(ix: Indexed, run: RunData, segs, settle
                 ) -> tuple[Chronometry, str, list[int | None]]:
    """The chronometry of the longest constant-drive segment after settling: a trend or a
    stability across drive steps would measure the steps, not the oscillator."""
    best = max(segs, key=lambda s: s.events)
    k = best.index
    table = run.segments
    start = int(settle[k]) if settle is not None else int(table["settle_tick"][k])
    end = int(table["end_tick"][k]) if int(table["end_tick"][k]) >= 0 else np.iinfo(np.int64).max
    sess = None if table.get("session") is None else int(table["session"][k])
    pieces, sessions = [], []
    for p in ix.pieces:
        ps = None if run.session is None else int(run.session[p.first_event])
        if sess is not None and ps is not None and ps != sess:
            continue
        sel = (p.ticks >= start) & (p.ticks <= end)
        if np.count_nonzero(sel) >= 3:
            pieces.append(Piece(p.ticks[sel], p.index[sel], p.first_event))
            sessions.append(ps)
    sub = Indexed(pieces, ix.period_ticks, 0, 0, np.zeros(0, dtype=np.int64), 0, 0)
    note = (f"sweep: the rate trend and the stability are those of segment {k + 1} "
            f"({best.set_current_a * 1e3:g} mA) after settling, the longest at one drive; "
            "across the drive steps they would measure the steps")
    return chronometry(sub, run.frequency_hz), note, sessions


def is_sweep(currents: np.ndarray, rtol: float = 1e-6) -> bool:
    """True when the segments' set currents (A) differ: an isochronism sweep, not a run at
    one drive that was resumed or cut into pieces."""
    c = np.asarray(currents, dtype=float)
    return bool(c.size > 1 and np.ptp(c) > rtol * max(float(np.max(np.abs(c))), 1e-12))


def predict_segments(flat: dict, currents: list[float]) -> list[dict]:
    """The model's steady-state period and rate for each segment's current (simulated runs),
    from the run file's ``sim_params`` (dotted names, SI units)."""
    from sphbench.sim.model.dynamics import steady_period
    from sphbench.sim.model.params import model_from_flat

    law, body, motor, theta0 = model_from_flat(flat)
    periods = [steady_period(law, body, motor, c, theta_guess=theta0) for c in currents]
    nominal = [p for p, c in zip(periods, currents) if np.isclose(c, currents[0], rtol=0.02)]
    t0 = float(np.mean(nominal)) if nominal else periods[0]
    return [{"current_a": c, "period_s": p, "rate_s_per_day": float(daily_rate(p, t0))}
            for c, p in zip(currents, periods)]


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
        "frequency_hz": 1.0 / ch.period,
        "error_s_per_day": {"min": float(min(e.min() for e in ch.errors_s_per_day)),
                            "max": float(max(e.max() for e in ch.errors_s_per_day))},
        "periods_s": _stats(ch.periods),
        "rate_trend_s_per_day_per_day": (a.trend or ch).rate_trend,
        "rate_trend_stderr": a.trend_u.stderr if a.trend_u else (a.trend or ch).rate_trend_stderr,
        "rate_trend_stderr_white": (a.trend or ch).rate_trend_stderr,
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
            "slope_s_per_day_per_percent": a.iso.slope,
            "slope_stderr": a.iso.slope_stderr,
            "residual_rms_s_per_day": a.iso.residual_rms,
            "slope_e0_s_per_day_per_percent": a.iso.slope_e0,
            "slope_e0_stderr": a.iso.slope_e0_stderr,
            "residual_e0_rms_s_per_day": a.iso.residual_e0_rms,
            "points": [{"current_a": s.current_a, "set_current_a": s.set_current_a,
                        "energy_percent": s.energy_percent,
                        "energy_percent_e0": s.energy_percent_e0,
                        "rate_s_per_day": s.rate_s_per_day,
                        "period_s": s.period_s, "period_stderr_s": s.period_stderr_s,
                        "period_stderr_white_s": s.period_stderr_white_s,
                        "events": s.events, "nominal": bool(s.nominal),
                        "temperature_c": s.temperature_c,
                        "period_uncorrected_s": s.period_uncorrected_s,
                        "compliance": bool(s.compliance)}
                       for s in a.iso.segments],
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
                         if a.iso is not None else "the whole run")}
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
            "corrected_period_s": t.period_s,
            "corrected_period_stderr_s": t.period_u.stderr,
            "corrected_error_s_per_day": {
                "min": float(min(e.min() for e in t.errors_s_per_day)),
                "max": float(max(e.max() for e in t.errors_s_per_day))},
        })
    return out


def _noise_json(a: Analysis) -> dict | None:
    if a.noise is None:
        return None
    n = a.noise
    st = a.stability
    return {
        "model": {"white_pm": n.wpm, "white_fm": n.wfm, "flicker_fm": n.ffm,
                  "random_walk_fm": n.rwfm, "tau0_s": n.tau0,
                  "form": "sigma_y^2(m tau0) = white_pm/m^2 + white_fm/m + flicker_fm "
                          "+ random_walk_fm m"},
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
    return NOISE_NAMES.get(int(st.alpha[ok][-1])) if np.any(ok) else None


def _stats(x: np.ndarray) -> dict | None:
    from sphbench.analysis._kernels import moments

    if x.size == 0:
        return None
    mean, std, lo, hi = moments(x)
    return {"mean": mean, "std": std, "min": lo, "max": hi, "count": int(x.size)}


def _event_counts(events) -> dict:
    out: dict[str, int] = {}
    for _, _, kind, _ in events:
        out[kind] = out.get(kind, 0) + 1
    return out


def _num(value, fmt: str, scale: float = 1.0) -> str:
    """A number for the summary, or n/a where the analysis has none (null in the JSON)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value * scale, fmt)


def format_summary(j: dict) -> str:
    status = j.get("status") or "unknown"
    if j.get("in_progress"):
        status += " (still being recorded: as of the last flush)"
    lines = [
        f"run            {j['file']}",
        f"status         {status}",
        f"passages       {j['events']} ({j['fitted']} fitted, {j['missed']} missed, "
        f"{j['rejected']} rejected, {j['pieces']} piece(s): {j['resets']} reset(s), "
        f"{j['long_gaps']} long gap(s))",
        f"duration       {_num(j['duration_s'], '.4f', 1 / 3600)} h of fitted counter time",
        f"period T*      {_num(j['period_s'], '.7f', 1e3)} ms +- "
        f"{_num(j['period_stderr_s'], '.2f', 1e9)} ns   ({_num(j['frequency_hz'], '.7f')} Hz; "
        f"white residuals would give +- {_num(j.get('period_stderr_white_s'), '.2f', 1e9)} ns)",
        f"time error e_i {_num(j['error_s_per_day']['min'], '+.3f')} to "
        f"{_num(j['error_s_per_day']['max'], '+.3f')} s/day",
        f"rate trend     {_num(j['rate_trend_s_per_day_per_day'], '+.4f')} +- "
        f"{_num(j['rate_trend_stderr'], '.4f')} s/day per day (white residuals: +- "
        f"{_num(j.get('rate_trend_stderr_white'), '.4f')})",
    ]
    nz = j.get("noise")
    if nz:
        lines.append(f"uncertainty    {nz['period']['basis']}")
        lines.append(f"               {nz['rate_trend']['basis']}")
        if nz.get("dominant_at_longest_tau"):
            lines.append(f"               noise at the longest tau: {nz['dominant_at_longest_tau']}")
    else:
        lines.append("uncertainty    white residuals assumed (too few passages for a noise model)")
    if j["periods_s"]:
        p = j["periods_s"]
        lines.append(f"periods T_i    mean {_num(p['mean'], '.5f', 1e3)} ms, std "
                     f"{_num(p['std'], '.2f', 1e6)} us, {_num(p['min'], '.5f', 1e3)} to "
                     f"{_num(p['max'], '.5f', 1e3)} ms")
    tp = j.get("temperature")
    if tp and tp.get("readings"):
        lines.append(f"temperature    {_num(tp['mean_c'], '.2f')} C mean, {_num(tp['min_c'], '.2f')}"
                     f" to {_num(tp['max_c'], '.2f')} C ({tp['readings']} readings"
                     + (f", {tp['bad_readings']} unreadable" if tp["bad_readings"] else "") + ")")
        if tp.get("coefficient_s_per_day_per_k") is not None:
            model = tp.get("model_coefficient_s_per_day_per_k")
            lines.append(f"               thermal coefficient "
                         f"{_num(tp['coefficient_s_per_day_per_k'], '+.3f')} +- "
                         f"{_num(tp['coefficient_stderr'], '.3f')} s/day per K"
                         + (f" (model {model:+.3f})" if model is not None else "")
                         + f", of {tp['describes']}")
            ce = tp["corrected_error_s_per_day"]
            lines.append(f"               corrected to {_num(tp['reference_c'], '.2f')} C: T* "
                         f"{_num(tp['corrected_period_s'], '.7f', 1e3)} ms +- "
                         f"{_num(tp['corrected_period_stderr_s'], '.2f', 1e9)} ns, e_i "
                         f"{_num(ce['min'], '+.3f')} to {_num(ce['max'], '+.3f')} s/day")
            lines.append(f"               {tp['coefficient_basis']}")
    elif tp:
        lines.append(f"temperature    no usable reading ({tp['bad_readings']} unreadable)")
    iso = j["isochronism"]
    if iso:
        lines.append(f"isochronism    slope {_num(iso['slope_s_per_day_per_percent'], '+.4f')} +- "
                     f"{_num(iso['slope_stderr'], '.4f')} s/day per % energy (E% = 100 dE/E, "
                     f"rms residual {_num(iso.get('residual_rms_s_per_day'), '.3f')} s/day)")
        lines.append(f"               slope {_num(iso.get('slope_e0_s_per_day_per_percent'), '+.4f')}"
                     f" +- {_num(iso.get('slope_e0_stderr'), '.4f')} against 100 dE/E0 (rms "
                     f"residual {_num(iso.get('residual_e0_rms_s_per_day'), '.3f')} s/day)")
        model = iso.get("model") or [None] * len(iso["points"])
        for pt, m in zip(iso["points"], model):
            extra = f"   model {_num(m['rate_s_per_day'], '+8.3f')} s/day" if m else ""
            flag = " (nominal)" if pt["nominal"] else ""
            flag += " COMPLIANCE" if pt["compliance"] else ""
            lines.append(f"  {_num(pt['current_a'], '7.2f', 1e3)} mA  E% "
                         f"{_num(pt['energy_percent'], '+7.2f')}  rate "
                         f"{_num(pt['rate_s_per_day'], '+8.3f')} s/day{extra}{flag}")
    st = j.get("stability")
    if st:
        lines.append("stability      tau (s)     noise           ADEV       MDEV       HDEV       "
                     "TOTDEV     TDEV (s)")
        for k, t in enumerate(st["tau_s"]):
            a = st["alpha"][k]
            name = NOISE_NAMES.get(a, "n/a") if a is not None else "n/a"
            cells = "  ".join(f"{_num(st[key]['value'][k], '.3e'):>9}"
                              for key in ("adev", "mdev", "hdev", "totdev", "tdev"))
            lines.append(f"               {_num(t, '10.3f')}  {name:<14}  {cells}")
        lines.append("               (68.3 % intervals in --json, from Greenhall's edf for the "
                     "noise identified at each tau)")
    if j["events_log"]:
        lines.append("event log      " + ", ".join(f"{k} {v}" for k, v in
                                                   sorted(j["events_log"].items())))
    for n in j["notes"]:
        lines.append(f"note           {n}")
    lines.append("rates: rho = 86400 (T - T0)/T, positive when the period is longer (slow)")
    return "\n".join(lines)


def clean_json(obj):
    """JSON-safe: NaN and infinities become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    return obj


__all__ = ["AnalysisError", "analyze_run", "to_json", "format_summary", "clean_json"]
